"""The compiled kernels of the neighbour stage against the numpy they replace
(environment/agreement.py, compiled_pca.py)."""

from __future__ import annotations

import numpy as np

from flexdrake.environment.agreement import agreeing, agreeing_count
from flexdrake.environment.pca import pca_normals, smallest_eigenvector


def _unit_normals(rng, n):
    v = rng.standard_normal((n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    # Pairs at exactly 45 degrees, square to each other and equal (ties at the cosine,
    # |dot| = 0 and 1): the first rows.
    v[0], v[1] = [1.0, 0.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5), 0.0]
    v[2], v[3], v[4] = [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]
    return v


def test_agreement_is_the_numpy_einsum_test():
    rng = np.random.default_rng(0)
    n, k = 5000, 24
    normals = _unit_normals(rng, n)
    nb = rng.integers(0, n, (n, k)).astype(np.int32)
    nb[:5, :5] = np.arange(5)  # the tied pairs among the first rows' neighbours
    for cos_min in (np.cos(np.radians(45.0)), np.cos(np.pi / 4), 0.0, 1.0):
        for rows in (np.arange(n), rng.permutation(n)[: n // 2]):
            sub = nb[: len(rows)]
            ref = np.abs(np.einsum("cj,ckj->ck", normals[rows], normals[sub])) >= cos_min
            got = agreeing(normals, rows, sub, cos_min)
            assert got.dtype == bool and np.array_equal(got, ref)
            assert np.array_equal(agreeing_count(normals, rows, sub, cos_min), ref.sum(axis=1))
    # A non-contiguous block of columns and int64 indices, as outlier_mask passes them.
    rows = np.arange(n)
    ref = np.abs(np.einsum("cj,ckj->ck", normals, normals[nb[:, :10]])) >= 0.5
    assert np.array_equal(agreeing(normals, rows, nb[:, :10], 0.5), ref)
    assert np.array_equal(
        agreeing(normals, rows, nb.astype(np.int64), 0.5).sum(1),
        (np.abs(np.einsum("cj,ckj->ck", normals, normals[nb])) >= 0.5).sum(1),
    )
    # Known geometry: a normal agrees with itself and its opposite, not with a square one.
    nrm = _unit_normals(rng, 5)
    got = agreeing(nrm, np.array([2]), np.array([[2, 4, 3, 0]]), np.cos(np.radians(45.0)))
    assert got.tolist() == [[True, True, False, False]]
    # Empty inputs.
    assert agreeing(normals, rows[:0], nb[:0], 0.5).shape == (0, k)
    assert agreeing_count(normals, rows[:0], nb[:0], 0.5).shape == (0,)


def _numpy_pca_normals(cols, rows, nb, d, drop=None):
    """pca.pca_normals as it was in numpy (before compiled_pca), the reference."""
    d = d.astype(np.float32, copy=False)
    if drop is None:
        sigma = np.maximum(d.mean(axis=1, keepdims=True), np.float32(1e-12))
        w = np.exp(np.float32(-0.5) * (d / sigma) ** 2)
    else:
        keep = ~drop
        cnt = np.maximum(keep.sum(axis=1, keepdims=True), 1).astype(np.float32)
        sigma = np.maximum((d * keep).sum(axis=1, keepdims=True) / cnt, np.float32(1e-12))
        w = np.exp(np.float32(-0.5) * (d / sigma) ** 2) * keep
    with np.errstate(invalid="ignore"):
        w /= w.sum(axis=1, keepdims=True)
    comps = [col[nb] - col[rows][:, None] for col in cols]
    wc = [w * q for q in comps]
    mean = [x.sum(axis=1) for x in wc]
    c = {}
    for a in range(3):
        for b in range(a, 3):
            c[a, b] = np.einsum("ck,ck->c", wc[a], comps[b]).astype(np.float64) - (
                mean[a].astype(np.float64) * mean[b]
            )
    return smallest_eigenvector(c[0, 0], c[0, 1], c[0, 2], c[1, 1], c[1, 2], c[2, 2])


def _cloud_and_neighbours(rng, n, k):
    """A noisy plane with a crease, collinear points (a line) and exact duplicates; the k
    nearest of each point (itself first) by brute force per row."""
    from scipy.spatial import cKDTree

    p = rng.uniform(-1, 1, (n, 3)) * [1.0, 1.0, 0.01]
    p[: n // 4, 2] = np.abs(p[: n // 4, 0])  # a crease
    p[n // 4 : n // 4 + 60] = np.c_[np.linspace(2, 3, 60), np.full(60, 2.0), np.full(60, 2.0)]
    p[-40:] = p[-80:-40]  # duplicates
    cols = [np.ascontiguousarray(p[:, a] - p[:, a].mean(), dtype=np.float32) for a in range(3)]
    d, nb = cKDTree(p).query(p, k)
    nb[:, 0] = np.arange(n)  # (a duplicate may come first)
    d[:, 0] = 0.0
    return cols, nb, d.astype(np.float32)


def _assert_within_rounding(vec, pl, ref_vec, ref_pl, cols, nb, d, drop):
    """Both PCAs' normals are the smallest eigenvector of a covariance summed in float32, in
    different orders: each entry differs by at most about k float32 roundings of the sum of
    its terms' sizes, |E| <= k eps32 trace. By Davis-Kahan, the eigenvectors then differ by
    an angle with sin <= |E| / gap, gap = lambda_1 - lambda_0 (eigenvalues of the float64
    covariance from numpy's eigh, an independent computation); rows with no gap to speak of
    (fewer than three points kept, a line) have no defined normal and are not compared."""
    k = nb.shape[1]
    eps32 = float(np.finfo(np.float32).eps)
    p = np.stack([c.astype(np.float64) for c in cols], axis=1)
    off = p[nb] - p[np.arange(len(nb))][:, None]
    dd = d.astype(np.float64)
    keep = np.ones(nb.shape, bool) if drop is None else ~drop
    cnt = np.maximum(keep.sum(axis=1, keepdims=True), 1)
    sigma = np.maximum((dd * keep).sum(axis=1, keepdims=True) / cnt, 1e-12)
    w = np.exp(-0.5 * (dd / sigma) ** 2) * keep
    with np.errstate(invalid="ignore"):
        w /= w.sum(axis=1, keepdims=True)
    mean = np.einsum("ck,ckj->cj", w, off)
    cov = np.einsum("ck,cki,ckj->cij", w, off, off) - mean[:, :, None] * mean[:, None, :]
    ok = np.isfinite(cov).all(axis=(1, 2))
    lam = np.full((len(nb), 3), np.nan)
    lam[ok] = np.linalg.eigvalsh(cov[ok])
    trace = lam.sum(axis=1)
    gap = lam[:, 1] - lam[:, 0]
    err = 4.0 * k * eps32 * trace  # a factor 4 over the bound's k roundings
    defined = ok & (gap > 100.0 * err)
    assert defined.mean() > 0.5  # most rows are compared
    cos = np.abs(np.einsum("ij,ij->i", vec[defined], ref_vec[defined]))
    sin = np.sqrt(np.clip(1.0 - cos * cos, 0.0, None))
    assert (sin <= err[defined] / gap[defined] + 4 * eps32).all()
    # Planarity lambda_0 / trace: within |E| / trace, where it is defined.
    fin = ok & np.isfinite(ref_pl)
    assert np.array_equal(np.isfinite(pl), np.isfinite(ref_pl))
    assert (np.abs(pl[fin] - ref_pl[fin]) <= 4.0 * k * eps32 + 1e-12).all()


def test_compiled_pca_is_the_numpy_pca():
    import platform

    rng = np.random.default_rng(3)
    n = 3000
    # x86-64 without AVX-512 (measured also with numpy's dispatch held to X86_V2): numpy's
    # sums and einsum (baseline SIMD, no fused multiply-add) to the bit.
    from numpy._core._multiarray_umath import __cpu_features__

    exact = platform.machine().lower() in ("x86_64", "amd64") and not __cpu_features__.get(
        "AVX512F", False
    )
    for k in (51, 7, 13, 201):  # one block, below 8, a tail of 4, above 128 (two halves)
        cols, nb, d = _cloud_and_neighbours(rng, n, k)
        rows = np.arange(n)
        drop = rng.random(nb.shape) < 0.4
        drop[:, 0] = False
        drop[:20] = True  # all dropped: no weight at all
        drop[20:40, 1:] = True  # only the point itself
        for nbi in (nb, nb.astype(np.int32)):
            for dr in (None, drop):
                vec, pl = pca_normals(cols, rows, nbi, d, dr)
                ref_vec, ref_pl = _numpy_pca_normals(cols, rows, nb, d, dr)
                assert vec.shape == (n, 3) and pl.shape == (n,)
                if exact:
                    assert np.array_equal(vec, ref_vec, equal_nan=True)
                    assert np.array_equal(pl, ref_pl, equal_nan=True)
                else:  # float32 sums in another order (AVX-512, fused multiply-add)
                    _assert_within_rounding(vec, pl, ref_vec, ref_pl, cols, nb, d, dr)
            # No weight: NaN planarity (as numpy's); a single point: a unit vector, 0.
            assert np.isnan(pca_normals(cols, rows, nbi, d, drop)[1][:20]).all()
            v1, p1 = pca_normals(cols, rows[20:40], nbi[20:40], d[20:40], drop[20:40])
            assert np.allclose(np.linalg.norm(v1, axis=1), 1.0) and (p1 == 0).all()
    # Known geometry: points on the plane z = 0.3 x give its normal, planarity 0 up to the
    # float32 offsets' rounding (relative 6e-8).
    g = np.random.default_rng(4).uniform(-1, 1, (400, 2))
    plane = np.c_[g, 0.3 * g[:, 0]]
    cols, nb, d = _neighbours_of(plane, 30)
    vec, pl = pca_normals(cols, np.arange(400), nb, d)
    want = np.array([-0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0)
    assert (np.abs(vec @ want) > 1 - 1e-6).all() and (pl < 1e-6).all()


def _neighbours_of(p, k):
    from scipy.spatial import cKDTree

    cols = [np.ascontiguousarray(p[:, a] - p[:, a].mean(), dtype=np.float32) for a in range(3)]
    d, nb = cKDTree(p).query(p, k)
    return cols, nb, d.astype(np.float32)


def _numpy_off_plane(coords, normals, rows, nb, trusted, ratio, off_m):
    """prepare._off_plane & trusted as it was in numpy (the reference)."""
    rel = [coords[a][rows][:, None] - coords[a][nb] for a in range(3)]
    d2 = rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2]
    z = sum(rel[a] * normals[nb, a].astype(np.float32) for a in range(3))
    off = z * z > np.float32(ratio**2) * d2
    if off_m > 0:
        off |= z * z > np.float32(off_m**2)
    return off & trusted[nb]


def test_off_plane_is_the_numpy_test(monkeypatch):
    from flexdrake.environment import prepare

    rng = np.random.default_rng(6)
    n, k = 4000, 24
    cols, nb, _ = _cloud_and_neighbours(rng, n, k)
    normals = _unit_normals(rng, n)
    trusted = rng.random(n) < 0.7
    rows = rng.permutation(n)[:3000]
    for off_m in (prepare.OFF_PLANE_M, 0.0, 0.002):
        monkeypatch.setattr(prepare, "OFF_PLANE_M", off_m)
        for nbi in (nb[rows], nb[rows].astype(np.int32), nb[rows, :5]):
            got = prepare._off_plane(cols, normals, rows, nbi, trusted)
            ref = _numpy_off_plane(cols, normals, rows, nbi, trusted, prepare.OFF_PLANE, off_m)
            assert got.dtype == bool and np.array_equal(got, ref)
    # Known geometry: q at the origin with normal z; p 1 cm above at 1 cm away is off
    # (90 degrees), 1 mm above at 10 cm away it is not; an untrusted q never is.
    pts = np.array([[0, 0, 0], [0, 0, 0.01], [0.1, 0, 0.001]], dtype=np.float32)
    c = [np.ascontiguousarray(pts[:, a]) for a in range(3)]
    nrm = np.array([[0.0, 0.0, 1.0]] * 3)
    monkeypatch.setattr(prepare, "OFF_PLANE_M", 0.01)
    got = prepare._off_plane(c, nrm, np.array([1, 2]), np.array([[0], [0]]), np.ones(3, bool))
    assert got.ravel().tolist() == [True, False]
    got = prepare._off_plane(c, nrm, np.array([1]), np.array([[0]]), np.zeros(3, bool))
    assert got.ravel().tolist() == [False]


def test_compiled_eigenvectors_are_the_numpy_closed_form():
    from flexdrake.environment.compiled_pca import smallest_eigenvectors

    rng = np.random.default_rng(7)
    m = 20000
    a = rng.standard_normal((m, 3, 3)) * 10.0 ** rng.integers(-8, 2, (m, 1, 1))
    cov = a @ a.transpose(0, 2, 1)  # symmetric positive semi-definite
    cov[:100, 2] = cov[:100, :, 2] = 0.0  # rank 2
    cov[100:200] = np.eye(3) * 2.0  # isotropic
    cov[200:300] = 0.0  # nothing
    cov[300:400] = np.outer([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])  # a line
    cov[400:500, 0, 0] = np.nan  # no weights
    cov[500:600] = -cov[500:600]  # negative definite (not a covariance: the clamps)
    c = np.stack(
        [cov[:, 0, 0], cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 1], cov[:, 1, 2], cov[:, 2, 2]]
    )
    ref_vec, ref_pl = smallest_eigenvector(*c)
    vec, pl = np.empty((m, 3)), np.empty(m)
    smallest_eigenvectors(np.ascontiguousarray(c), vec, pl)
    # Where numpy's float64 acos, cos and pow are libm's (as on x86-64 without AVX-512),
    # the same to the bit; else alike within their rounding on well-conditioned rows.
    import math

    x = rng.uniform(-1.0, 1.0, 1000)
    libm = (
        np.array_equal(np.arccos(x), [math.acos(v) for v in x])
        and np.array_equal(np.cos(3 * x), [math.cos(3 * v) for v in x])
        and np.array_equal((x + 2) ** 3, [math.pow(v + 2, 3.0) for v in x])
    )
    if libm:
        assert np.array_equal(vec, ref_vec, equal_nan=True)
        assert np.array_equal(pl, ref_pl, equal_nan=True)
    else:
        w = np.linalg.eigvalsh(cov[600:])
        good = 600 + np.flatnonzero(w[:, 1] - w[:, 0] > 1e-6 * w[:, 2])
        assert (np.abs(np.einsum("ij,ij->i", vec[good], ref_vec[good])) > 1 - 1e-9).all()
        np.testing.assert_allclose(pl[600:], ref_pl[600:], atol=1e-12)
    # Known: the isotropic and empty ones any unit vector, a line's planarity 0.
    assert np.allclose(np.linalg.norm(vec[100:400], axis=1), 1.0)
    assert (np.abs(pl[300:400]) < 1e-12).all() and np.isnan(pl[400:500]).all()


def _numpy_outlier_reference(mean, idx, normals):
    """outlier_mask's median of the agreeing neighbours' means as it was in numpy (the
    reference): masked gathers, one sort, nanmedian for rows with a gap."""
    import warnings

    n = len(idx)
    r = mean[idx]
    if normals is not None:
        c = np.abs(np.einsum("cj,ckj->ck", normals, normals[idx]))
        agree = c >= np.cos(np.pi / 4)
        r = np.where(agree | ~agree.any(axis=1, keepdims=True), r, np.nan)
    finite = np.isfinite(r)
    srt = np.sort(np.where(finite, r, 0.0), axis=1)
    w = srt.shape[1]
    local = 0.5 * (srt[:, (w - 1) // 2] + srt[:, w // 2])
    some = ~finite.all(axis=1)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        local[some] = np.nanmedian(np.where(finite[some], r[some], np.nan), axis=1)
    assert len(local) == n
    return local


def test_outlier_median_is_the_numpy_median():
    from flexdrake.environment import prepare
    from flexdrake.environment.agreement import agreeing_median

    rng = np.random.default_rng(8)
    n = 20000
    normals = _unit_normals(rng, n)
    # Means of neighbour distances, some without any (inf) and duplicates (ties).
    mean = rng.uniform(0.005, 0.05, n).round(4)
    mean[rng.random(n) < 0.05] = np.inf
    for k in (10, 7, 1):
        idx = rng.integers(0, n, (n, k)).astype(np.int32)
        idx[:50] = np.flatnonzero(~np.isfinite(mean))[:k]  # no finite value at all
        for nrm in (normals, None):
            ref = _numpy_outlier_reference(mean, idx, nrm)
            got = np.empty(n)
            use = nrm is not None
            agreeing_median(mean, normals, np.arange(n), idx, np.cos(np.pi / 4), use, got)
            assert np.array_equal(got, ref, equal_nan=True) and np.isnan(got[:50]).all()
    # The rows' means of their k nearest distances, as the numpy did them.
    from flexdrake.environment.agreement import neighbour_means

    for dt, k in ((np.float32, 10), (np.float32, 5), (np.float32, 200), (np.float64, 10)):
        dist = rng.uniform(0.005, 0.05, (3000, max(k, 12))).astype(dt)
        dist[rng.random(dist.shape) < 0.1] = np.inf
        dist[:5, :k] = np.nan
        d = dist[:, :k]
        fin = np.isfinite(d)
        count = fin.sum(axis=1)
        want = np.where(count > 0, np.where(fin, d, 0.0).sum(axis=1) / np.maximum(count, 1), np.inf)
        got = np.empty(len(dist))
        neighbour_means(dist, k, got)
        assert np.array_equal(got, want) and np.isinf(got[:5]).all()
    # outlier_mask end to end (dist rows in ascending order, as the search gives them).
    dist = np.sort(rng.uniform(0.005, 0.05, (n, 12)), axis=1).astype(np.float32)
    dist[:3] = np.inf
    idx = rng.integers(0, n, (n, 12)).astype(np.int32)
    d = dist[:, :10]
    fin = np.isfinite(d)
    count = fin.sum(axis=1)
    m = np.where(count > 0, np.where(fin, d, 0.0).sum(axis=1) / np.maximum(count, 1), np.inf)
    for nrm in (normals, None):
        got = prepare.outlier_mask(dist, idx, 10, 1.3, nrm)
        local = _numpy_outlier_reference(m, idx[:, :10], nrm)
        ok = np.isfinite(local) & (local > 0)
        want = ~np.isfinite(m) | (ok & (m > 1.3 * np.where(ok, local, 1.0)))
        assert np.array_equal(got, want) and got[:3].all() and 0 < want.sum() < n


def test_orient_normals_is_the_numpy_orientation():
    from flexdrake.environment import prepare

    def reference(points, normals, viewpoints):  # as it was in numpy
        vp = viewpoints.copy()
        unknown = ~np.isfinite(vp).all(axis=1)
        if unknown.any():
            vp[unknown] = 0.5 * (points.min(axis=0) + points.max(axis=0))
        flip = np.einsum("ij,ij->i", normals, vp - points) < 0
        return np.where(flip[:, None], -normals, normals), int(unknown.sum())

    rng = np.random.default_rng(9)
    n = 20000
    pts = rng.uniform(-5, 5, (n, 3))
    nrm = _unit_normals(rng, n)
    stations = rng.uniform(-5, 5, (n, 3))
    gaps = stations.copy()
    gaps[rng.random(n) < 0.3] = np.nan
    gaps[:10, 1] = np.inf  # one bad coordinate is enough
    for vp in (stations, gaps, np.full((n, 3), np.nan)):
        got, used = prepare.orient_normals(pts, nrm, vp)
        want, want_used = reference(pts, nrm, vp)
        assert np.array_equal(got, want) and used == want_used
    # Known geometry: a floor point seen from above faces up, from below down; with no
    # station, the box's centre (a room seen from inside).
    p = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]])
    up = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    got, used = prepare.orient_normals(p, up, np.array([[0, 0, 1.5], [0, 0, 3.0]]))
    assert got.tolist() == up.tolist() and used == 0
    got, used = prepare.orient_normals(p, up, np.full((2, 3), np.nan))
    assert got[:, 2].tolist() == [1.0, -1.0] and used == 2
