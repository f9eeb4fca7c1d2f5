"""The compiled loops of the merge stage (flexdrake.environment.merge_kernels) against the numpy
and scipy steps they replace: scipy's connected components (the same labels), the unmatched
half-edges, the pinch rounds and the re-triangulation of a tile (the numpy code of main at
6a8cf4b, kept here: the same faces), fill.boundary_loops (the same loops), and the normal
agreements and projected areas against float64 sums (within their rounding)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from flexdrake.environment import merge as M
from flexdrake.environment import merge_kernels as K
from flexdrake.environment.fill import boundary_loops
from flexdrake.environment.keys import edge_keys, face_edges, index_bound, unique

# ---- the numpy reference (main 6a8cf4b, flexdrake/environment/merge.py) ----


def boundary_half_edges_numpy(faces: np.ndarray) -> np.ndarray:
    """Directed edges (e, 2) of the faces left unmatched by an opposite half-edge. At every
    vertex they are balanced (as many in as out), so they always split into closed loops."""
    s, t = face_edges(faces)
    fwd = s < t
    lo, hi = np.minimum(s, t), np.maximum(s, t)
    keys = edge_keys(lo, hi, index_bound(hi))
    uniq, first, inverse = unique(keys, return_index=True, return_inverse=True)
    net = np.bincount(inverse, weights=np.where(fwd, 1.0, -1.0), minlength=len(uniq))
    net = np.rint(net).astype(np.int64)
    reps = np.abs(net)
    a, b = lo[first], hi[first]
    src = np.repeat(np.where(net > 0, a, b), reps)
    dst = np.repeat(np.where(net > 0, b, a), reps)
    return np.stack([src, dst], axis=1)


def pinch_rounds_numpy(faces, rounds):
    """The numpy pinch rounds of _retriangulate: (stay (f,) bool, the boundary half-edges of
    the faces left, settled: no pinch was left within ``rounds``)."""
    stay = np.zeros(len(faces), dtype=bool)
    for _ in range(rounds):
        boundary = boundary_half_edges_numpy(faces[~stay])
        starts_v, counts_v = unique(boundary[:, 0], return_counts=True)
        pinch = starts_v[counts_v > 1]
        if len(pinch) == 0:
            return stay, boundary, True
        stay |= np.isin(faces, pinch).any(axis=1)
    return stay, boundary, False


def retriangulate_numpy(vertices, faces_r, normal, is_open=None) -> np.ndarray | None:
    """New faces for one planar region from its boundary loops, or None to keep the old ones.

    ``is_open(edges (e, 2)) -> (e,) bool`` tells which edges have no face at all on their other
    side in the whole mesh; small holes (at most ``M.FILL_HOLE_EDGES`` edges) that are open all
    round are filled (a missing triangle or two inside a plane)."""
    import mapbox_earcut

    # Where the region touches itself at a vertex (a pinch: two boundary edges leave it), ear
    # clipping may overlap; faces at pinch vertices leave the region (they are kept as they are).
    stay, boundary, settled = pinch_rounds_numpy(faces_r, M.PINCH_ROUNDS)
    if not settled:
        return None
    kept_faces = faces_r[stay]
    faces_r = faces_r[~stay]
    if len(faces_r) < M.MIN_REGION_FACES:
        return None
    n_region_vertices = len(unique(faces_r))
    if len(unique(boundary)) >= n_region_vertices:
        return None  # no interior vertex: nothing to gain.
    loops, closed = boundary_loops(boundary)
    if not closed or not loops:
        return None
    u = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    lens = np.array([len(lp) for lp in loops])
    ring_all = np.concatenate(loops)
    starts = np.r_[0, np.cumsum(lens)[:-1]]
    seg = np.repeat(np.arange(len(loops)), lens)
    nxt = np.arange(len(ring_all)) + 1
    nxt[starts + lens - 1] = starts
    xy = np.c_[vertices[ring_all] @ u, vertices[ring_all] @ v]
    cross = xy[:, 0] * xy[nxt, 1] - xy[nxt, 0] * xy[:, 1]
    areas = 0.5 * np.bincount(seg, weights=cross, minlength=len(loops))
    outers = np.flatnonzero(areas > 0)
    if len(outers) == 0:
        return None
    outers = outers[np.argsort(areas[outers])]  # smallest first
    holes = np.flatnonzero(areas <= 0)
    fill = np.zeros(len(loops), dtype=bool)
    if is_open is not None and len(holes):
        small = holes[lens[holes] <= M.FILL_HOLE_EDGES]
        if len(small):
            idx = np.concatenate([np.arange(starts[h], starts[h] + lens[h]) for h in small])
            open_e = is_open(np.c_[ring_all[idx], ring_all[nxt[idx]]])
            all_open = np.bincount(seg[idx], weights=~open_e, minlength=len(loops)) == 0
            fill[small[all_open[small]]] = True
    holes = holes[~fill[holes]]
    owner = np.full(len(loops), outers[-1])
    if len(outers) > 1 and len(holes):
        # Assign each hole to the smallest outer loop holding the mean of its vertices.
        probes = np.c_[
            np.bincount(seg, weights=xy[:, 0], minlength=len(loops)) / lens,
            np.bincount(seg, weights=xy[:, 1], minlength=len(loops)) / lens,
        ][holes]
        todo = np.ones(len(holes), dtype=bool)
        for o in outers[:-1]:
            if not todo.any():
                break
            sel = np.flatnonzero(todo)
            poly = xy[starts[o] : starts[o] + lens[o]]
            hit = sel[M._inside(probes[sel], poly)]
            owner[holes[hit]] = o
            todo[hit] = False
    pieces = []
    for o in outers:
        order = [o, *holes[owner[holes] == o]]
        ring = np.concatenate([loops[i] for i in order])
        ends = np.cumsum(lens[order]).astype(np.uint32)
        tri = mapbox_earcut.triangulate_float64(
            np.c_[vertices[ring] @ u, vertices[ring] @ v], ends
        ).reshape(-1, 3)
        pieces.append(ring[tri])
    tri_count = sum(len(p) for p in pieces)
    if tri_count == 0 or tri_count + len(kept_faces) >= len(faces_r) + len(kept_faces):
        return None
    new = np.concatenate(pieces)

    # The new faces must cover the old projected area plus the filled holes (no folds).
    def proj_area(fc):
        a, b, c = (vertices[fc[:, i]] for i in range(3))
        return np.einsum("ij,j->i", np.cross(b - a, c - a), normal) * 0.5

    expected = proj_area(faces_r).sum() - areas[fill].sum()
    pa = proj_area(new)
    flip = pa < 0
    new[flip] = new[flip][:, [0, 2, 1]]
    # Ear clipping of loops that touch at pinch vertices may overlap slightly: allow 0.1 %.
    if abs(np.abs(pa).sum() - expected) > 1e-3 * max(expected, 1e-12) + 1e-12:
        return None
    return np.concatenate([kept_faces, new])


# ---- the tests ----


def _patch(rng, n=30, drop=0.15, shuffle=True):
    """A jittered planar grid of n x n vertices (z = 0.01 x noise) triangulated two faces a
    square, with a fraction ``drop`` of faces removed (holes, pinch vertices), the vertex
    numbers shuffled into a larger index range as in a whole mesh. Returns (vertices (N, 3),
    faces (f, 3))."""
    g = np.arange(n)
    x, y = np.meshgrid(g, g)
    xy = np.c_[x.ravel(), y.ravel()] + 0.2 * rng.uniform(-1, 1, (n * n, 2))
    v = np.c_[xy * 0.01, 1e-4 * rng.standard_normal(n * n)]
    i = (g[:-1, None] * n + g[None, :-1]).ravel()
    faces = np.r_[np.c_[i, i + 1, i + n + 1], np.c_[i, i + n + 1, i + n]]
    faces = faces[rng.random(len(faces)) >= drop]
    if not shuffle:
        return v, faces
    big = 3 * n * n
    perm = rng.permutation(big)[: n * n]
    vertices = np.zeros((big, 3))
    vertices[perm] = v
    return vertices, perm[faces]


def test_components_are_scipys():
    rng = np.random.default_rng(0)
    for n, e in ((1, 0), (10, 0), (50, 30), (2000, 1500), (5000, 9000)):
        a = rng.integers(0, n, e)
        b = np.where(rng.random(e) < 0.1, a, rng.integers(0, n, e))  # self loops too
        a, b = np.r_[a, a[: e // 4]], np.r_[b, b[: e // 4]]  # repeated edges
        g = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
        want = connected_components(g, directed=False)[1]
        np.testing.assert_array_equal(K.components(a, b, n), want)


def test_normal_agreements_within_rounding():
    rng = np.random.default_rng(1)
    f = 5000
    fn = rng.standard_normal((f, 3))
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    geo = fn + 0.05 * rng.standard_normal((f, 3))
    geo /= np.linalg.norm(geo, axis=1, keepdims=True)
    a, b = rng.integers(0, f, 20000), rng.integers(0, f, 20000)
    cos_n = float(np.cos(np.radians(60.0)))
    got = K.close_pairs(a, b, fn, geo, cos_n)
    d_fn = (fn[a] * fn[b]).sum(axis=1)
    d_geo = (geo[a] * geo[b]).sum(axis=1)
    # Three products of unit vectors: the sums agree within a few 1e-16 whatever the order.
    sure = (np.abs(d_fn - cos_n) > 1e-14) & (np.abs(d_geo - cos_n) > 1e-14)
    np.testing.assert_array_equal(got[sure], ((d_fn >= cos_n) | (d_geo >= cos_n))[sure])
    assert got.any() and not got.all()
    labels = rng.integers(0, 40, f)
    mean = rng.standard_normal((40, 3))
    mean /= np.linalg.norm(mean, axis=1, keepdims=True)
    got = K.inside_mean(fn, geo, mean, labels, cos_n)
    d_fn = (fn * mean[labels]).sum(axis=1)
    d_geo = (geo * mean[labels]).sum(axis=1)
    sure = (np.abs(d_fn - cos_n) > 1e-14) & (np.abs(d_geo - cos_n) > 1e-14)
    np.testing.assert_array_equal(got[sure], ((d_fn >= cos_n) | (d_geo >= cos_n))[sure])


def test_projected_areas_of_known_triangles():
    rng = np.random.default_rng(2)
    vertices, faces = _patch(rng, 12, 0.0, shuffle=False)
    normal = np.array([0.0, 0.0, 1.0])
    got = K.projected_areas(vertices, faces, normal)
    p = vertices[faces][:, :, :2]
    shoelace = 0.5 * (
        (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1])
        - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    )
    np.testing.assert_allclose(got, shoelace, rtol=1e-12, atol=1e-18)
    assert (got > 0).all()  # the grid's faces turn counter-clockwise
    # A tilted normal: the same areas times its z component, against np.cross and a dot.
    tilt = np.array([0.3, -0.2, 0.9])
    tilt /= np.linalg.norm(tilt)
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    want = 0.5 * (np.cross(b - a, c - a) * tilt).sum(axis=1)
    np.testing.assert_allclose(K.projected_areas(vertices, faces, tilt), want, rtol=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_boundary_and_pinches_are_the_numpy_ones(seed):
    rng = np.random.default_rng(seed)
    _, faces = _patch(rng, 25, 0.05 + 0.05 * seed)
    if seed % 2:
        faces = np.r_[faces, faces[:7], faces[7:12][:, ::-1]]  # repeated and flipped faces
    skip = np.zeros(len(faces), dtype=bool)
    np.testing.assert_array_equal(
        K.boundary_half_edges(faces, skip), boundary_half_edges_numpy(faces)
    )
    skip = rng.random(len(faces)) < 0.3
    np.testing.assert_array_equal(
        K.boundary_half_edges(faces, skip), boundary_half_edges_numpy(faces[~skip])
    )
    # The pinch rounds of the numpy _retriangulate (fewer rounds: pinches may be left).
    unsettled = 0
    for rounds in (1, 2, M.PINCH_ROUNDS):
        stay, boundary, want_settled = pinch_rounds_numpy(faces, rounds)
        got_stay, got_boundary, settled = K.pinch_rounds(faces, rounds)
        assert settled == want_settled
        unsettled += not settled
        if settled:
            np.testing.assert_array_equal(got_stay, stay)
            np.testing.assert_array_equal(got_boundary, boundary)
    assert unsettled >= 1
    assert K.count_distinct(faces) == len(np.unique(faces))
    assert K.count_distinct(faces[:0]) == 0


@pytest.mark.parametrize("seed", range(6))
def test_loops_are_fills_loops(seed):
    rng = np.random.default_rng(seed)
    _, faces = _patch(rng, 20, 0.1 + 0.04 * seed)
    directed = boundary_half_edges_numpy(faces)
    if seed >= 3:  # open chains: some edges gone, the rest in another order
        directed = directed[rng.random(len(directed)) < 0.9]
        directed = directed[rng.permutation(len(directed))]
    want, want_closed = boundary_loops(directed)
    verts, lens, closed = K.boundary_loops(directed)
    assert closed == want_closed
    assert len(lens) == len(want) > 0
    cuts = np.cumsum(lens)[:-1]
    for got, w in zip(np.split(verts, cuts), want, strict=True):
        np.testing.assert_array_equal(got, w)
    if seed < 3:
        assert closed and lens.sum() == len(directed)  # balanced half-edges always close


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("open_all", [False, True])
def test_retriangulated_tile_is_the_numpy_one(seed, open_all):
    rng = np.random.default_rng(seed)
    vertices, faces = _patch(rng, 10 + 4 * seed, 0.02 * seed)
    normal = np.array([0.0, 0.0, 1.0])

    def is_open(edges):
        return np.ones(len(edges), dtype=bool)

    io = is_open if open_all else None
    want = retriangulate_numpy(vertices, faces, normal, io)
    got = M._retriangulate(vertices, faces, normal, io)
    if want is None:
        assert got is None
    else:
        assert len(want) < len(faces)  # fewer faces: the merge did something
        np.testing.assert_array_equal(got, want)


def face_normals_numpy(vertices, faces):
    """merge.face_normals of main 6a8cf4b."""
    cols = [np.ascontiguousarray(vertices[:, a]) for a in range(3)]
    (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = [[c[faces[:, i]] for c in cols] for i in range(3)]
    ux, uy, uz = x1 - x0, y1 - y0, z1 - z0
    vx, vy, vz = x2 - x0, y2 - y0, z2 - z0
    c = np.empty((len(faces), 3))
    c[:, 0] = uy * vz - uz * vy
    c[:, 1] = uz * vx - ux * vz
    c[:, 2] = ux * vy - uy * vx
    norm = np.sqrt(c[:, 0] ** 2 + c[:, 1] ** 2 + c[:, 2] ** 2)
    c /= np.maximum(norm, 1e-300)[:, None]
    return c, 0.5 * norm


def smooth_numpy(faces, vertex_normals, geometric):
    """merge.smooth_face_normals of main 6a8cf4b."""
    n = np.empty((len(faces), 3))
    for a in range(3):
        col = vertex_normals[:, a]
        n[:, a] = col[faces[:, 0]] + col[faces[:, 1]] + col[faces[:, 2]]
    size = np.sqrt(n[:, 0] ** 2 + n[:, 1] ** 2 + n[:, 2] ** 2)
    dot = n[:, 0] * geometric[:, 0] + n[:, 1] * geometric[:, 1] + n[:, 2] * geometric[:, 2]
    n *= (np.where(dot < 0, -1.0, 1.0) / np.maximum(size, 1e-300))[:, None]
    return n


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_face_normals_centroids_and_means_are_the_numpy_ones(dtype):
    """Per-face normals, areas, centroids and smoothed normals against the numpy code they
    replace (elementwise arithmetic, the same operations: equal), on random faces with
    degenerate ones (a vertex twice: normal 0, area 0); and against known geometry."""
    rng = np.random.default_rng(4)
    vertices = rng.standard_normal((500, 3)).astype(dtype)
    faces = rng.integers(0, 500, (4000, 3))
    faces[:3] = [[1, 1, 2], [3, 4, 3], [5, 5, 5]]
    c, area = M.face_normals(vertices, faces)
    c_ref, area_ref = face_normals_numpy(vertices, faces)
    np.testing.assert_array_equal(c, c_ref)
    np.testing.assert_array_equal(area, area_ref)
    assert (area[:3] == 0).all() and (c[:3] == 0).all()
    vn = rng.standard_normal((500, 3)).astype(dtype)
    np.testing.assert_array_equal(
        M.smooth_face_normals(faces, vn, c), smooth_numpy(faces, vn, c_ref)
    )
    cen = M.centroids_of(vertices, faces)
    np.testing.assert_allclose(
        cen, vertices[faces].astype(float).mean(axis=1), rtol=1e-6, atol=1e-6
    )
    # A right triangle of legs 2 and 3 in the plane z = 1: area 3, normal +z.
    v = np.array([[0.0, 0, 1], [2, 0, 1], [0, 3, 1]])
    c, area = M.face_normals(v, np.array([[0, 1, 2]]))
    np.testing.assert_allclose(c, [[0, 0, 1]])
    np.testing.assert_allclose(area, [3.0])
    np.testing.assert_allclose(M.centroids_of(v, np.array([[0, 1, 2]])), [[2 / 3, 1, 1]])


def test_region_sums_are_bincounts():
    rng = np.random.default_rng(5)
    labels = rng.integers(0, 30, 5000)
    fn = rng.standard_normal((5000, 3))
    area = rng.random(5000)
    want = np.stack(
        [np.bincount(labels, weights=fn[:, i] * area, minlength=31) for i in range(3)], 1
    )
    np.testing.assert_allclose(K.region_sums(labels, fn, area, 31), want, rtol=1e-12, atol=1e-12)
    assert (K.region_sums(labels, fn, area, 31)[30] == 0).all()
