"""The fast paths of the environment mesher give what the plain computations give.

Each fast path is checked against an independent computation: the two-pass fans against
one pass over every candidate, the closed-form eigenvectors against ``np.linalg.eigh``, the
Open3D neighbour search against scipy's cKDTree, the per-distinct-triangle shape against
the shape of every proposal.
"""

from __future__ import annotations

import numpy as np
import pytest

from flexdrake.environment import prepare
from flexdrake.environment import triangulate as T


@pytest.fixture(scope="module")
def prepared(wavy_prepared):
    return wavy_prepared(30_000)


def sorted_rows(faces):
    return faces[np.lexsort((faces[:, 2], faces[:, 1], faces[:, 0]))]


def test_two_pass_fans_are_the_one_pass_fans(prepared, monkeypatch):
    points, normals, hood, valid, cfg = prepared
    two = T.fans(points, normals, hood.idx, hood.dist, valid, cfg)
    monkeypatch.setattr(T, "FIRST_CANDIDATES", cfg.fan_candidates)
    one = T.fans(points, normals, hood.idx, hood.dist, valid, cfg)
    assert len(one) > 5 * len(points)  # about six fan triangles per point
    np.testing.assert_array_equal(sorted_rows(two), sorted_rows(one))
    # Fewer candidates in the first pass: still the same fans (more rows go to the second).
    monkeypatch.setattr(T, "FIRST_CANDIDATES", 8)
    eight = T.fans(points, normals, hood.idx, hood.dist, valid, cfg)
    np.testing.assert_array_equal(sorted_rows(eight), sorted_rows(one))


def test_triangle_shape_once_per_distinct_face_is_the_shape_of_each(prepared):
    points, normals, hood, valid, cfg = prepared
    tri, quality, inb, culprit = T.propose(points, normals, hood.idx, hood.dist, valid, cfg)
    # Each proposal on its own, by a plain angle computation.
    v = points[tri]
    ang = []
    for i in range(3):
        a, b, c = v[:, i], v[:, (i + 1) % 3], v[:, (i + 2) % 3]
        e1, e2 = b - a, c - a
        cos = np.einsum("ij,ij->i", e1, e2) / (
            np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
        )
        ang.append(np.arccos(np.clip(cos, -1, 1)))
    ang = np.stack(ang, axis=1)
    np.testing.assert_allclose(quality, ang.min(axis=1), atol=1e-6)
    lo, hi = np.radians(cfg.theta_t_min_deg), np.radians(cfg.theta_t_max_deg)
    margin = 1e-6
    clear = ((ang > lo + margin) & (ang < hi - margin)).all(axis=1)
    clear_out = ((ang < lo - margin) | (ang > hi + margin)).any(axis=1)
    assert inb[clear].all() and not inb[clear_out].any()
    assert np.isin(culprit, tri.ravel()).all()
    assert (culprit[:, None] == tri).any(axis=1).all()  # a vertex of its own triangle


def test_closed_form_smallest_eigenvector_matches_eigh():
    rng = np.random.default_rng(3)
    n = 20_000
    R = np.linalg.qr(rng.standard_normal((n, 3, 3)))[0]
    # Planes (one tiny eigenvalue), lines (two tiny), blobs, and exact repeats.
    ev = rng.uniform(1e-5, 1e-3, (n, 3))
    ev[: n // 4, 0] = rng.uniform(0, 1e-8, n // 4)
    ev[n // 4 : n // 2, :2] = rng.uniform(0, 1e-9, (n // 4, 2))
    A = np.einsum("nij,nj,nkj->nik", R, ev, R)
    w, V = np.linalg.eigh(A)
    v, planarity = prepare.smallest_eigenvector(
        A[:, 0, 0], A[:, 0, 1], A[:, 0, 2], A[:, 1, 1], A[:, 1, 2], A[:, 2, 2]
    )
    # The bounds follow from the rounding of the closed form, not from one LAPACK's output
    # (the inputs themselves come from LAPACK's QR and differ between BLAS kernels).
    # ||A|| = w2 (A is positive semidefinite); gap = w1 - w0 (0 for an exact double root).
    # - The eigenvalue: det(B)/2 = cos(3 phi) is rounded by about k = 8 eps ||A|| / p; the
    #   arccos amplifies that by 1/sin(3 phi) ~ p / gap, so |lam - w0| <= k eps ||A||^2 / gap,
    #   and never more than about sqrt(k eps) ||A|| (the square-root behaviour of arccos at 1).
    # - The residual ||(A - w0) v||: the cross of two rows of A - lam I leaves the third row's
    #   product at most sqrt(3) |lam - w0|; the cross's own rounding (2 eps ||A||^2 per entry,
    #   against a cross of at least gap ||A|| / (2 sqrt 3)) tilts v by 7 eps ||A|| / gap.
    #   So residual <= ((1 + sqrt 3) k + 7) eps ||A||^2 / gap + eps ||A|| (eigh's own w0),
    #   i.e. C = 32 with some headroom. Measured, the worst of 400,000 matrices (20 seeds)
    #   under each of OpenBLAS's Haswell, SkylakeX and Prescott kernels reached 0.06 of it.
    # A wrong root or a wrong cross still fails: it leaves a residual of order gap or ||A||.
    eps = np.finfo(float).eps
    norm, gap = w[:, 2], w[:, 1] - w[:, 0]
    C = 32.0
    amplify = 1.0 + norm / np.maximum(gap, norm * eps**2)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=8 * eps)
    Av = np.einsum("nij,nj->ni", A, v)
    residual = np.linalg.norm(Av - w[:, :1] * v, axis=1)
    np.testing.assert_array_less(residual, C * eps * norm * amplify)
    # Where the smallest eigenvalue is distinct, the eigenvector is eigh's up to sign: by
    # Davis-Kahan, sin(angle) <= (residual of v + residual of eigh's vector) / gap.
    distinct = gap > 1e-3 * norm
    assert distinct.sum() > n // 2
    sign = np.sign(np.einsum("ij,ij->i", v, V[:, :, 0]))[:, None]
    apart = np.linalg.norm(v - sign * V[:, :, 0], axis=1)
    bound = 2 * C * eps * norm * amplify / np.maximum(gap, norm * eps**2)
    np.testing.assert_array_less(apart[distinct], bound[distinct])
    assert bound[distinct].max() < 1e-7  # the comparison says something
    # The planarity is lam / trace, with lam's error bound above (and eigh's eps ||A||).
    trace = w.sum(axis=1)
    lam_error = C * eps * norm * np.minimum(amplify, eps**-0.5) + eps * norm
    np.testing.assert_array_less(np.abs(planarity - w[:, 0] / trace), lam_error / trace)
    # Isotropic: any unit vector.
    iso, _ = prepare.smallest_eigenvector(*(np.array([x]) for x in (2.0, 0, 0, 2.0, 0, 2.0)))
    assert np.linalg.norm(iso) == pytest.approx(1.0)


def test_neighbour_search_matches_scipy(prepared):
    from scipy.spatial import cKDTree

    points, _, hood, _, cfg = prepared
    d, i = cKDTree(points).query(points, k=hood.idx.shape[1] + 1)
    np.testing.assert_allclose(hood.dist, d[:, 1:], atol=2e-6)
    # Indices agree except between neighbours at the same distance (float32 ties).
    same = hood.idx == i[:, 1:]
    assert same.mean() > 0.999
    gaps = np.abs(hood.dist[~same] - d[:, 1:][~same])
    assert (gaps < 2e-6).all()
    # The normals are those of a plain eigh PCA over the same weighted neighbourhood.
    k = min(cfg.ks, len(points) - 1)
    d, i = cKDTree(points).query(points[:500], k=k + 1)
    ref = []
    for row in range(500):
        q = points[i[row]] - points[row]
        sigma = d[row].mean()
        w = np.exp(-0.5 * (d[row] / sigma) ** 2)
        w /= w.sum()
        mean = w @ q
        cov = (q * w[:, None]).T @ q - np.outer(mean, mean)
        ref.append(np.linalg.eigh(cov)[1][:, 0])
    dot = np.abs(np.einsum("ij,ij->i", np.array(ref), hood.normals[:500]))
    assert np.quantile(dot, 0.01) > 0.9999 and dot.min() > 0.999


def test_manifold_select_keeps_every_edge_to_two_faces_and_prefers_priority():
    rng = np.random.default_rng(7)
    # Random triangles on few vertices: many edges with 3+ faces.
    faces = np.sort(rng.choice(40, size=(600, 3)), axis=1)
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])]
    faces = np.unique(faces, axis=0)
    prio = rng.random(len(faces))
    keep = T.manifold_select(faces, prio)
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    face_of = np.tile(np.arange(len(faces)), 3)
    _, inv, cnt = np.unique(e, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    per_edge = np.bincount(inv, weights=keep[face_of])
    assert per_edge.max() <= 2 and keep.sum() > 0
    lone = np.bincount(face_of, weights=cnt[inv] > 2, minlength=len(faces)) == 0
    assert keep[lone].all()  # no conflict, always kept
    # Three faces on one edge, nothing else shared: the two of highest priority win.
    fan = np.array([[0, 1, 2], [0, 1, 3], [0, 1, 4]])
    np.testing.assert_array_equal(
        T.manifold_select(fan, np.array([0.5, 0.9, 0.7])), [False, True, True]
    )
