"""Patches on faces sampled too sparsely to triangulate (after the shadow stage).

A flat face seen only at grazing incidence (a partition's face along a station's line of
sight) is sampled in scan lines far apart: 2-4 cm along a line, 10-30 cm between lines
(the columns' spacing over the cosine of the incidence). The triangulation joins points
about their local spacing and the fill stage closes gaps up to its cap, so such a face
stays a set of loose points with no face between them, and no loop of the mesh runs
round it (the shadow stage closes holes by their rims). Yet the points say where the
surface is: they lie on one plane, with normals square to it.

:func:`sparse_patches` takes the points no face uses that lie farther than ``COVERED_M``
from the mesh, takes their normals from one another where they spread over a plane (a
point of a lone scan line has neighbours on its own line only: its own normal is any
direction square to the line; :func:`_set_normals`), links those within ``LINK_M`` of one
another whose normals agree (within
``NORMAL_DEG``) and which lie on each other's tangent planes (within ``LINK_TOL_M`` plus
what normals ``NORMAL_DEG`` / 2 off allow over the distance), and, for each linked set that
is flat (at least half of it, and ``MIN_POINTS``, within ``FLAT_TOL_M`` of their
least-squares plane), spread over its plane (``MIN_WIDTH_M`` across: not one scan line)
and whose normals agree with the plane's, lays the grid cells of its plane that hold its
points, or the mesh's vertices on that plane (within ``FLAT_TOL_M``) within ``BESIDE_M``
of them (an outer line meshed with the surface beside it is across a gap too),
closed over gaps up to ``CLOSE_M`` (morphological closings with a disc of that diameter
and with segments of that length in ``DIRECTIONS`` directions, joined: the gaps between
points this far apart are filled, the outline is kept to within a cell). A gap wider than
``CLOSE_M`` (a doorway) is not filled, and nothing is laid beyond the points. ``CLOSE_M``
is wider than ``LINK_M``: the lines' spacing grows as 1 / cos(incidence) along the face
(20 cm at 82 degrees, 35 cm at 85 degrees, 5 m from a station stepping 6 mrad), and two
lines of one set are linked where they come nearest; linking further apart would join
sets across surfaces (the linked set must stay flat).

At 80-87 degrees most returns are lost (the virtual scanner keeps a quarter to a tenth),
so farther along such a face its lines, 30-40 cm apart, break into sets too small and too
narrow to be flat sets of their own, and two neighbouring lines seldom hold points abreast.
A flat set therefore takes in the loose points on its plane reached from it in steps of
``GROW_M`` (:func:`_grown`); where its own points lie on several scan lines
(:func:`_line_angle`), its gaps along them (the lost returns) are bridged as far as the
gaps across (``CLOSE_M``) before the closings, and the holes the closings leave inside it
(both neighbouring lines lost theirs) are filled up to ``HOLE_M`` wide (:func:`_filled`).
A doorway (0.8 m and more) is wider than either, and the rays still decide.

A few lines of such a face that the triangulation did join among themselves (lines 11-13
cm apart at 83 degrees) make a small piece of the mesh apart from the surfaces beside it,
across gaps as wide: each connected piece of ``ISLAND_MIN`` to ``ISLAND_MAX`` vertices,
sampled no more densely than one vertex per ``LINK_VOXEL_M`` square (a planar region the
merge left with few, long faces, not a fragment of a densely seen surface), is a set too
(:func:`_islands`: its vertices and points spread over its faces, with their normals),
when flat (every face within ``ISLAND_DEG`` of its plane: not a strip of a pipe) and not
going on beside it bending off its plane (most points within ``BESIDE_M`` off the plane
but facing its way: a sphere's or a large tank's side).

The rays decide, as for the shadow stage's fillings: a cell crossed by a ray that ends
beyond the plane (its return more than ``LINK_TOL_M`` off it, before its last
``margin_m``) is dropped, and a patch crossed on more than ``CROSSED`` of its cells is
dropped whole. A ray whose return lies on the plane is one of the grazing returns from
that very face: that it meets the plane a little before its end says only how noisy the
return is.
"""

from __future__ import annotations

import numpy as np

from flexdrake.environment import planes

#: Points farther than this from the mesh are not covered, metres.
COVERED_M = 0.01
#: Points of one surface within this of one another are linked, metres.
LINK_M = 0.3
#: Gaps up to this wide between a set's points (scan lines) are closed, metres.
CLOSE_M = 0.4
#: The mesh's vertices on a set's plane within this of one of its points join it, metres.
BESIDE_M = CLOSE_M
#: Linked points lie on each other's tangent planes within this, metres.
LINK_TOL_M = 0.02
#: Linked points' normals, and a set's normals with its plane's, agree within this, degrees.
NORMAL_DEG = 20.0
#: A set is flat when at least half of it lies within this of its plane, metres.
FLAT_TOL_M = 0.01
#: The fewest points of a set.
MIN_POINTS = 30
#: A set spreads at least this across its plane's second axis, metres (not one scan line).
MIN_WIDTH_M = 0.1
#: Voxel of the coverage test's first pass, metres.
COVER_VOXEL_M = 0.02
#: Voxel of the linking step (one point per voxel links), metres.
LINK_VOXEL_M = 0.04
#: A patch is dropped when rays cross more than this fraction of its cells.
CROSSED = 0.05
#: Directions of the closing (module docstring), over half a turn.
DIRECTIONS = 8
#: The loose points' own PCA (:func:`_set_normals`) is a plane when its smallest eigenvalue
#: is at most this of the trace (over a disc of radius ``LINK_M``, trace about LINK_M^2 / 2:
#: a depth deviation of at most 7 mm, within ``FLAT_TOL_M``; three lines of a 0.3 m
#: cylinder 12 cm apart give 0.02), and spread over it (not one line) when its middle one
#: is at least ``SPREAD`` of it.
PLANAR = 0.001
SPREAD = 0.02
#: Most cells of one patch.
MAX_CELLS = 400_000
#: Most vertices of an island (a connected piece of the mesh taken as a set: a few scan
#: lines of a grazing face meshed among themselves, 60-100 points each over 2 m, fewer
#: after the planar merge) ...
ISLAND_MAX = 2000
#: ... and the fewest (two runs of a loop, ``planes.MIN_RUN`` each: not a lone face).
ISLAND_MIN = 2 * planes.MIN_RUN
#: Every face of a piece taken as a set lies within this of its plane, degrees (a strip
#: of a pipe of 14 cm radius 12 cm wide turns by 50 degrees, of a tank's side of 0.48 m
#: 28 cm wide by 34; a scan line's faces deviate by its noise over the lines' spacing).
ISLAND_DEG = 0.5 * NORMAL_DEG
#: A flat set takes in the loose points on its plane reached from it in steps of this,
#: metres (:func:`_grown`).
GROW_M = CLOSE_M
#: Holes of a patch's closed cells (enclosed by them) up to this wide are filled, metres.
HOLE_M = 1.5 * CLOSE_M
#: A set's points lie on scan lines when the steps to their nearest neighbours run this
#: many times more along one direction than across it (second moments).
LINES = 3.0


def _voxel_reps(p: np.ndarray, size: float) -> tuple[np.ndarray, np.ndarray]:
    """(rep, inv): the index of the first of the points ``p`` (m, 3) in each occupied voxel
    of the grid of edge ``size`` metres through the origin (voxels in x, y, z order), and
    each point's voxel (m,) (``keys.unique``: numpy's ``np.unique`` is slow on integers)."""
    from flexdrake.environment.keys import unique

    key = np.floor(p / size).astype(np.int64)
    key -= key.min(axis=0)
    span = key.max(axis=0) + 1
    flat = (key[:, 0] * span[1] + key[:, 1]) * span[2] + key[:, 2]
    _, rep, inv = unique(flat, return_index=True, return_inverse=True)
    return rep, inv


def _components(p: np.ndarray, n: np.ndarray, reps=None) -> np.ndarray:
    """(m,) int component of each of the points ``p`` (m, 3) with unit normals ``n``
    (module docstring), by one representative per ``LINK_VOXEL_M`` voxel (``reps``: their
    :func:`_voxel_reps`, when already made)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    rep, inv = _voxel_reps(p, LINK_VOXEL_M) if reps is None else reps
    q, nq = p[rep], n[rep]
    pairs = cKDTree(q).query_pairs(LINK_M, output_type="ndarray")
    if len(pairs):
        a, b = pairs[:, 0], pairs[:, 1]
        d = q[b] - q[a]
        agree = np.abs(np.einsum("ij,ij->i", nq[a], nq[b])) >= np.cos(np.radians(NORMAL_DEG))
        # On each other's tangent planes, as far as normals NORMAL_DEG / 2 off allow.
        tol = LINK_TOL_M + np.linalg.norm(d, axis=1) * np.sin(np.radians(0.5 * NORMAL_DEG))
        on = (np.abs(np.einsum("ij,ij->i", d, nq[a])) <= tol) & (
            np.abs(np.einsum("ij,ij->i", d, nq[b])) <= tol
        )
        a, b = a[agree & on], b[agree & on]
    else:
        a = b = np.empty(0, dtype=np.int64)
    g = coo_matrix((np.ones(len(a)), (a, b)), shape=(len(q), len(q)))
    _, label = connected_components(g, directed=False)
    return label[inv]


def _set_normals(p: np.ndarray, n: np.ndarray, reps=None) -> np.ndarray:
    """(m, 3) unit normals of the loose points ``p`` (m, 3) from one another: the PCA of
    the ``LINK_VOXEL_M`` voxels' representatives within ``LINK_M`` of each point's (those of
    the neighbouring scan lines too), where they spread over a plane (the smallest
    eigenvalue at most ``PLANAR`` of the trace, the middle one at least ``SPREAD`` of it:
    not one line) and turned to the side of ``n``; elsewhere ``n`` (m, 3) unchanged.

    A point of a scan line 10-30 cm from the next has neighbours (of the Ks nearest) on
    its own line only, or on the surface behind: its own normal is any direction square
    to the line."""
    from scipy.spatial import cKDTree

    rep, inv = _voxel_reps(p, LINK_VOXEL_M) if reps is None else reps
    q = p[rep]
    tree = cKDTree(q)
    rep_n = np.full((len(q), 3), np.nan)
    # In blocks (a dense plane holds about 180 representatives within LINK_M of each).
    for s in range(0, len(q), 4096):
        nbrs = tree.query_ball_point(q[s : s + 4096], LINK_M)
        cnt = np.array([len(x) for x in nbrs])
        row = np.repeat(np.arange(len(nbrs)), cnt)
        dq = q[np.concatenate(nbrs).astype(np.int64)] - q[s + row]
        mom = np.zeros((len(nbrs), 3, 3))
        for i in range(3):
            for j in range(i, 3):
                mom[:, i, j] = mom[:, j, i] = np.bincount(
                    row, dq[:, i] * dq[:, j], minlength=len(nbrs)
                )
        mean = (
            np.stack([np.bincount(row, dq[:, i], minlength=len(nbrs)) for i in range(3)], axis=1)
            / np.maximum(cnt, 1)[:, None]
        )
        cov = mom / np.maximum(cnt, 1)[:, None, None] - mean[:, :, None] * mean[:, None, :]
        lam, vec = np.linalg.eigh(cov)
        tr = np.maximum(lam.sum(axis=1), 1e-30)
        ok = (lam[:, 0] <= PLANAR * tr) & (lam[:, 1] >= SPREAD * tr)
        ok &= cnt >= MIN_POINTS // 3
        rep_n[s + np.flatnonzero(ok)] = vec[ok, :, 0]
    out = n.copy()
    m = rep_n[inv.ravel()]
    use = np.isfinite(m[:, 0])
    sign = np.where(np.einsum("ij,ij->i", m[use], n[use]) < 0.0, -1.0, 1.0)
    out[use] = m[use] * sign[:, None]
    return out


def _grown(c, normal, pts, cand_p, cand_n, free):
    """The indices of the candidates ``cand_p`` (k, 3) (loose points with unit normals
    ``cand_n`` (k, 3), ``free`` (k,) bool those not yet taken) on the plane (``c``,
    ``normal``) of a flat set with points ``pts`` (m, 3) that are reached from it in steps
    of at most ``GROW_M`` over points on the plane: within ``FLAT_TOL_M`` of it, their
    normals within ``NORMAL_DEG`` of its.

    The linking (``LINK_M``) joins a grazing face's scan lines where they come within it;
    farther along the face the lines are farther apart (the spacing grows as
    1 / cos(incidence)) and, at 80-87 degrees, broken by the lost returns, so their points
    fall into sets too small and too narrow to be flat sets of their own. On the plane a
    set has found they are its own further lines."""
    from scipy.spatial import cKDTree

    on = free & (np.abs((cand_p - c) @ normal) <= FLAT_TOL_M)
    on &= np.abs(cand_n @ normal) >= np.cos(np.radians(NORMAL_DEG))
    cand = np.flatnonzero(on)
    if len(cand) == 0:
        return cand
    tree = cKDTree(cand_p[cand])
    reached = np.zeros(len(cand), dtype=bool)
    front = pts
    while len(front):
        hit = np.unique(np.concatenate(tree.query_ball_point(front, GROW_M)).astype(np.int64))
        hit = hit[~reached[hit]]
        reached[hit] = True
        front = cand_p[cand[hit]]
    return cand[reached]


def _plane(p: np.ndarray, n: np.ndarray):
    """(centre (3,), unit normal (3,), inliers (m,) bool) of the points ``p`` (m, 3): the
    least-squares plane of those within ``FLAT_TOL_M`` of it (twice refitted), when they
    are at least half of ``p`` and ``MIN_POINTS``, spread over it (``MIN_WIDTH_M`` across
    its second axis: not one scan line) and their normals ``n`` agree with it (module
    docstring); else None. The normal points the way most of ``n`` do."""
    inl = np.ones(len(p), dtype=bool)
    for _ in range(3):
        c = p[inl].mean(axis=0)
        axes = np.linalg.svd(p[inl] - c, full_matrices=False)[2]
        normal = axes[2]
        inl = np.abs((p - c) @ normal) <= FLAT_TOL_M
        if inl.sum() < max(MIN_POINTS, 0.5 * len(p)):
            return None
    if np.ptp((p[inl] - c) @ axes[1]) < MIN_WIDTH_M:
        return None
    cos = n[inl] @ normal
    if np.median(np.abs(cos)) < np.cos(np.radians(NORMAL_DEG)):
        return None
    return c, (normal if cos.sum() >= 0 else -normal), inl


def _close_disc(grid: np.ndarray, k: int) -> np.ndarray:
    """The morphological closing of ``grid`` (a, b) bool with the disc of radius ``k``
    cells (i^2 + j^2 <= k^2), by distance transforms (exact; ``grid`` empty within ``k``
    + 1 cells of its border, as outside it)."""
    from scipy import ndimage

    grown = ndimage.distance_transform_edt(~grid) <= k
    return ndimage.distance_transform_edt(grown) > k


def _shifted(g: np.ndarray, a: int, b: int) -> np.ndarray:
    """``g`` (m, n) moved by (a, b) cells, empty where it comes from outside."""
    out = np.zeros_like(g)
    m, n = g.shape
    out[max(0, a) : m + min(0, a), max(0, b) : n + min(0, b)] = g[
        max(0, -a) : m + min(0, -a), max(0, -b) : n + min(0, -b)
    ]
    return out


def _close_along(grid: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """The closing of ``grid`` (m, n) bool with the symmetric structure of the cell
    ``offsets`` (k, 2) int (a segment), outside the grid empty (as scipy's
    ``binary_closing``), by shifted copies."""
    grown = np.zeros_like(grid)
    for a, b in offsets:
        grown |= _shifted(grid, a, b)
    out = np.ones_like(grid)
    for a, b in offsets:
        out &= _shifted(grown, -a, -b)
    return out


def _filled(grid: np.ndarray, width: float) -> np.ndarray:
    """``grid`` (a, b) bool with its holes (empty regions it encloses) filled where the
    widest disc in them is at most ``width`` cells across."""
    from scipy import ndimage

    holes = ndimage.binary_fill_holes(grid) & ~grid
    if not holes.any():
        return grid
    label, k = ndimage.label(holes)
    across = 2.0 * ndimage.maximum(
        ndimage.distance_transform_edt(holes), label, np.arange(1, k + 1)
    )
    fill = np.r_[False, np.asarray(across) <= width]
    return grid | fill[label]


def _line_angle(xy: np.ndarray):
    """The angle (radians, in the plane's axes) of the scan lines the points ``xy`` (k, 2)
    lie on: the principal direction of the steps to each point's nearest neighbour, when
    they mostly run one way (eigenvalues ``LINES`` to 1 at least) and nine in ten of the
    points spread ``MIN_WIDTH_M`` across it (several lines); else None."""
    from scipy.spatial import cKDTree

    if len(xy) < MIN_POINTS:
        return None
    _, j = cKDTree(xy).query(xy, k=2)
    d = xy[j[:, 1]] - xy
    lam, vec = np.linalg.eigh(d.T @ d)
    if lam[1] < LINES * max(lam[0], 1e-30):
        return None
    # Several lines, not one with a stray point or two (a lone line's gaps are no lost
    # returns between lines).
    lo, hi = np.percentile(xy @ vec[:, 0], [5.0, 95.0])
    if hi - lo < MIN_WIDTH_M:
        return None
    return float(np.arctan2(vec[1, 1], vec[0, 1]))


def _patch(c, normal, pts, cell_m: float, own: int | None = None):
    """The :class:`planes.Patch` on the plane (``c``, ``normal``) of the cells holding the
    points ``pts`` (k, 3), closed over gaps up to ``CLOSE_M``, also along the scan lines
    the first ``own`` of them (the set's own; all when None) lie on, and its holes up to
    ``HOLE_M`` wide then filled (:func:`_filled`); None when empty or too big."""
    u, w = planes.plane_axes(normal)
    xy = np.c_[(pts - c) @ u, (pts - c) @ w]
    r = int(np.ceil(0.5 * CLOSE_M / cell_m))
    lo = xy.min(axis=0) - (r + 1) * cell_m
    ij = np.floor((xy - lo) / cell_m).astype(np.int64)
    shape = ij.max(axis=0) + r + 2
    if int(np.prod(shape)) > 4 * MAX_CELLS:
        return None
    grid = np.zeros(tuple(shape), dtype=bool)
    grid[ij[:, 0], ij[:, 1]] = True

    # Closed with a disc of radius CLOSE_M / 2 and along each of DIRECTIONS in turn (a
    # segment of 2 r + 1 cells), the results joined: a gap up to CLOSE_M across is filled
    # right up to the ends of the scan lines on either side of it (the disc alone leaves a
    # bay at each end). First the gaps along the lines (up to two linking voxels), then
    # across them.
    grid = _close_disc(grid, int(np.ceil(LINK_VOXEL_M / cell_m)))
    t = np.arange(-r, r + 1)

    def segment(ang):
        seg = np.c_[np.rint(r + t * np.cos(ang)), np.rint(r + t * np.sin(ang))].astype(int) - r
        return np.unique(seg, axis=0)

    own = len(xy) if own is None else own
    along = _line_angle(xy[:own])
    if along is not None:
        # The returns a grazing line lost (most of them at 80-87 degrees), bridged along
        # it as far as across: else two neighbouring lines seldom hold points abreast.
        # The set's own lines only (the points beside it on its plane may be another
        # surface's, crossing the plane there).
        mine = np.zeros_like(grid)
        mine[ij[:own, 0], ij[:own, 1]] = True
        mine = _close_disc(mine, int(np.ceil(LINK_VOXEL_M / cell_m)))
        grid |= _close_along(mine, segment(along))
    closed = _close_disc(grid, r)
    for ang in np.radians(np.arange(DIRECTIONS) * 180.0 / DIRECTIONS):
        closed |= _close_along(grid, segment(ang))
    grid = closed | grid
    if along is not None:
        # The holes left where neighbouring lines both lost theirs.
        grid = _filled(grid, HOLE_M / cell_m)
    cells = np.argwhere(grid)
    if len(cells) == 0 or len(cells) > MAX_CELLS:
        return None
    q = xy - xy.mean(axis=0)
    across = float(np.ptp(q @ np.linalg.svd(q, full_matrices=False)[2][1]))
    return planes.Patch(c, u, w, lo, cell_m, cells, across)


def _uncovered(mesh, p: np.ndarray) -> np.ndarray:
    """(m,) bool: each of ``p`` (m, 3) is farther than ``COVERED_M`` from ``mesh`` (an
    Open3D RaycastingScene). One point per ``COVER_VOXEL_M`` voxel is measured first; the
    points of a voxel whose measured one is covered are taken as covered (they are within
    the voxel's diagonal of a covered point: on a meshed surface, where the loose points
    are the ones the triangulation passed over); those of the other voxels are measured."""
    from flexdrake.environment.quality import distance

    def far(x, tol):
        return distance(mesh, x) > tol

    rep, inv = _voxel_reps(p, COVER_VOXEL_M)
    maybe = far(p[rep], COVERED_M)[inv]
    out = np.zeros(len(p), dtype=bool)
    out[maybe] = far(p[maybe], COVERED_M)
    return out


def _islands(vertices, faces) -> list[tuple[np.ndarray, np.ndarray]]:
    """The small pieces of the mesh ``vertices`` (n, 3), ``faces`` (f, 3), each as a set of
    points (k, 3) metres with unit normals (k, 3): of each connected piece of
    ``ISLAND_MIN`` to ``ISLAND_MAX`` vertices and at least one ``LINK_VOXEL_M`` square of
    area per vertex, its vertices and points spread over its faces (one per such square:
    the planar merge leaves a few scan lines' piece with few, long faces), with their
    faces' normals."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(vertices)
    a = np.r_[faces[:, 0], faces[:, 1]]
    b = np.r_[faces[:, 1], faces[:, 2]]
    _, label = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n)))
    used = np.zeros(n, dtype=bool)
    used[faces.ravel()] = True
    size = np.bincount(label[used], minlength=label.max() + 1)
    small = (size >= ISLAND_MIN) & (size <= ISLAND_MAX)
    own = faces[small[label[faces[:, 0]]]]
    if len(own) == 0:
        return []
    from flexdrake.environment.merge import face_normals

    p0, p1, p2 = (vertices[own[:, i]] for i in range(3))
    fn, area = face_normals(vertices, own)
    k = np.ceil(area / LINK_VOXEL_M**2).astype(np.int64)
    at = np.repeat(np.arange(len(own)), k)
    r = np.random.default_rng(0).random((len(at), 2))
    flip = r.sum(axis=1) > 1.0
    r[flip] = 1.0 - r[flip]
    spread = p0[at] + r[:, :1] * (p1 - p0)[at] + r[:, 1:] * (p2 - p0)[at]
    pos = np.concatenate([np.concatenate([p0, p1, p2]), spread])
    nrm = np.concatenate([np.tile(fn, (3, 1)), fn[at]])
    piece = label[np.r_[np.tile(own[:, 0], 3), own[at, 0]]]
    # Sampled no more densely than one vertex per linking voxel's square (scan lines far
    # apart, or one planar region of the merge): not a fragment of a densely seen surface.
    sparse = np.bincount(label[own[:, 0]], area, len(size)) >= size * LINK_VOXEL_M**2
    keep = sparse[piece]
    pos, nrm, piece = pos[keep], nrm[keep], piece[keep]
    if len(piece) == 0:
        return []
    order = np.argsort(piece, kind="stable")
    cut = np.flatnonzero(np.diff(piece[order])) + 1
    return [(pos[g], nrm[g]) for g in np.split(order, cut)]


def sparse_patches(vertices, faces, normals, origins, ends, margin_m, cell_m, first, stats):
    """The patches of the module docstring: (new vertices (q, 3) metres, faces (g, 3)
    numbered from ``first``). ``vertices`` (n, 3) metres and ``faces`` (f, 3): the mesh and
    every point (used by a face or not); ``normals`` (m, 3), m <= n: the points' unit
    normals (zero where unknown); rays ``origins`` -> ``ends`` (r, 3); ``cell_m`` the
    patches' grid cell, metres. Stats: ``sparse_sets`` (flat linked sets found),
    ``sparse_patches`` (kept), ``sparse_faces``."""
    from scipy.spatial import cKDTree

    from flexdrake.environment.crossing import cast_before_ends
    from flexdrake.environment.quality import _scene
    from flexdrake.environment.shadow import rectangles_of_cells

    empty = (np.empty((0, 3)), np.empty((0, 3), dtype=np.int64))
    stats.update(sparse_sets=0, sparse_patches=0, sparse_faces=0)
    m = len(normals)
    loose = np.ones(m, dtype=bool)
    loose[faces[faces < m]] = False
    loose &= np.linalg.norm(normals, axis=1) > 0.5
    idx = np.flatnonzero(loose)
    if len(faces) == 0 or len(origins) == 0:
        return empty
    # The small pieces of the mesh (a few lines of a grazing face meshed among themselves,
    # as far from the surfaces beside them as loose lines are) are sets too.
    # (points (k, 3), unit normals (k, 3), a piece of the mesh)
    sets = [(pos, nrm, True) for pos, nrm in _islands(vertices, faces)]
    if len(idx) >= MIN_POINTS:
        idx = idx[_uncovered(_scene(vertices, faces), vertices[idx])]
    if len(idx) >= MIN_POINTS:
        reps = _voxel_reps(vertices[idx], LINK_VOXEL_M)  # the same voxels for both
        nrm = _set_normals(vertices[idx], normals[idx], reps)
        label = _components(vertices[idx], nrm, reps)
        counts = np.bincount(label)
        for k in np.flatnonzero(counts >= MIN_POINTS):
            here = np.flatnonzero(label == k)
            sets.append((vertices[idx[here]], nrm[here], here))
    else:
        idx, nrm = idx[:0], np.empty((0, 3))
    free = np.ones(len(idx), dtype=bool)  # the loose points no flat set has taken
    found = []
    for pos, nrm_s, piece in sets:
        if piece is not True:
            piece = piece[free[piece]]  # less what a set before it took in
            if len(piece) < MIN_POINTS:
                continue
            pos, nrm_s = vertices[idx[piece]], nrm[piece]
        plane = _plane(pos, nrm_s)
        if plane is None:
            continue
        c, normal, inl = plane
        if piece is True and np.abs(nrm_s @ normal).min() < np.cos(np.radians(ISLAND_DEG)):
            continue  # a piece of a curved surface (a pipe's, a tank's side), not flat
        pts = pos[inl]
        if piece is not True:
            free[piece[inl]] = False
        more = _grown(c, normal, pts, vertices[idx], nrm, free)
        free[more] = False
        pts = np.concatenate([pts, vertices[idx[more]]])
        # The mesh's vertices on the plane beside the set (the outer lines, meshed with
        # the surfaces beside them): within BESIDE_M of one of its points, the widest gap
        # the closing fills (a gap to a meshed line is one too).
        lo, hi = pts.min(axis=0) - BESIDE_M, pts.max(axis=0) + BESIDE_M
        box = np.flatnonzero(np.all((vertices[:m] >= lo) & (vertices[:m] <= hi), axis=1))
        off = np.abs((vertices[box] - c) @ normal) > FLAT_TOL_M
        near = np.zeros(len(box), dtype=bool)
        if len(box):
            d, _ = cKDTree(pts).query(vertices[box], distance_upper_bound=BESIDE_M)
            near = np.isfinite(d)
        if piece is True and off.any():
            # A piece of a curved surface (a sphere's, a large tank's) goes on beside it
            # bending off its plane, its normals near the plane's; a flat face ends at the
            # surfaces it meets (at an angle to it). Most points beside it off its plane
            # yet facing its way: curved.
            facing = np.abs(normals[box] @ normal) >= np.cos(np.radians(NORMAL_DEG))
            if (near & off & facing).sum() > (near & ~off).sum():
                continue
        own = len(pts)  # the set's own points first (its scan lines), then those beside
        pts = np.concatenate([pts, vertices[box[near & ~off]]])
        pt = _patch(c, normal, pts, cell_m, own)
        if pt is not None:
            found.append(pt)
    stats["sparse_sets"] = len(found)
    if not found:
        return empty
    # One cast of every ray at every cell (two faces each).
    vs, fs, owner, count = [], [], [], 0
    for i, pt in enumerate(found):
        v, f = rectangles_of_cells(pt)
        vs.append(v)
        fs.append(f + count)
        owner.append(np.full(len(f), i))
        count += len(v)
    allv, allf, owner = np.concatenate(vs), np.concatenate(fs), np.concatenate(owner)
    rcs = _scene(allv, allf)
    _, _, pid, sel = cast_before_ends(rcs, origins, ends, margin_m)
    crossed = np.zeros(len(allf), dtype=bool)
    if len(sel):
        who = owner[pid[sel]]
        cs = np.array([pt.origin for pt in found])[who]
        ns = np.array([np.cross(pt.u, pt.w) for pt in found])[who]
        off = np.abs(np.einsum("ij,ij->i", ends[sel] - cs, ns))
        crossed[pid[sel[off > LINK_TOL_M]]] = True
    out_v, out_f, count = [], [], first
    at = 0
    for pt in found:
        k = len(pt.cells)
        h = crossed[at : at + 2 * k].reshape(k, 2).any(axis=1)
        at += 2 * k
        if h.mean() > CROSSED:
            continue
        v, f = planes.cell_faces(pt, ~h)
        out_v.append(v)
        out_f.append(f + count)
        count += len(v)
        stats["sparse_patches"] += 1
        stats["sparse_faces"] += len(f)
    if not out_v:
        return empty
    return np.concatenate(out_v), np.concatenate(out_f)
