"""The fill stage of the ``paper`` mesher: holes of the triangulation no wider than the gaps
the scan leaves are closed; real openings (a doorway, the open top of a wall) stay open.

A hole is a closed loop of boundary edges (edges with one face). It is filled when its
diameter (the largest distance between two of its vertices) is at most ``gap`` times the
local point spacing of its vertices (the spacing that bounds the triangle edges, see
:mod:`flexdrake.environment.triangulate`) and it has at most ``MAX_LOOP_EDGES`` edges. A hole
of three edges becomes one face, of four edges two faces split along the shorter diagonal,
larger ones are ear-clipped (mapbox_earcut) in the plane of the loop (Newell's normal).
Filled faces are oriented like their neighbours, and a fill that would give an edge a third
face, or whose ear clipping folds (projected area not that of the loop), is left out; the
mesh stays edge-manifold.
"""

from __future__ import annotations

import numpy as np

from flexdrake.environment.keys import (
    edge_keys,
    face_edges,
    half_edge_keys,
    index_bound,
    sort_with_order,
    unique,
)
from flexdrake.environment.planes import plane_axes
from flexdrake.environment.triangulate import _edge_keys, _triple_keys, orient

#: Holes with more boundary edges are never filled.
MAX_LOOP_EDGES = 40


def boundary_loops(
    directed: np.ndarray, max_edges: int | None = None
) -> tuple[list[np.ndarray], bool]:
    """(closed loops, every chain closed): the loops (vertex index arrays) of directed boundary
    edges (e, 2). A chain that does not close (an orientation flip nearby), or runs past
    ``max_edges``, is left out and makes the flag False. At a pinch vertex (two edges leave
    it) the loops share that vertex."""
    out: dict[int, list[int]] = {}
    for a, b in directed.tolist():
        out.setdefault(a, []).append(b)
    loops, closed = [], True
    for v0 in list(out):
        while out.get(v0):
            loop, v = [v0], out[v0].pop()
            while v != v0 and out.get(v) and (max_edges is None or len(loop) <= max_edges):
                loop.append(v)
                v = out[v].pop()
            if v == v0:
                loops.append(np.asarray(loop, dtype=np.int64))
            else:
                closed = False
    return loops, closed


def _earclip(vertices: np.ndarray, loop: np.ndarray) -> np.ndarray | None:
    """Faces (k, 3) filling one loop (oriented against the loop, so they match the faces that
    own its edges), or None when the loop is not a simple polygon in its plane."""
    import mapbox_earcut

    p = vertices[loop]
    q = np.concatenate([p[1:], p[:1]])  # np.roll(p, -1, axis=0)
    newell = np.cross(p, q).sum(axis=0)
    norm = np.linalg.norm(newell)
    if norm == 0.0:
        return None
    u, v = plane_axes(newell / norm)
    xy = np.stack([p @ u, p @ v], axis=1)
    x, y = xy[:, 0], xy[:, 1]
    # The loop runs counter-clockwise about its Newell normal: positive area.
    area = 0.5 * np.sum(x * np.concatenate([y[1:], y[:1]]) - np.concatenate([x[1:], x[:1]]) * y)
    tri = mapbox_earcut.triangulate_float64(xy, np.array([len(loop)], dtype=np.uint32))
    tri = tri.reshape(-1, 3)
    if len(tri) != len(loop) - 2:
        return None
    a, b, c = xy[tri[:, 0]], xy[tri[:, 1]], xy[tri[:, 2]]
    ta = 0.5 * (
        (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    )
    if abs(np.abs(ta).sum() - area) > 1e-6 * max(area, 1e-12):
        return None  # folds: the projected loop crosses itself
    faces = loop[tri]
    up = ta > 0  # same turn as the loop: flip to oppose it
    faces[up] = faces[up][:, [0, 2, 1]]
    return faces


def fill_holes(
    vertices, faces, spacing, gap: float, on_boundary=None, max_m: float = np.inf
) -> tuple[np.ndarray, dict]:
    """Faces closing the holes of ``faces`` narrower than the scan's gaps.

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (f, 3) int, edge-manifold, consistently oriented
    on_boundary : (n,) bool or None; when given, ``faces`` is a band (:func:`boundary_band`)
        and this its mask of boundary vertices
    spacing : (n,) float, metres, local point spacing at each vertex
    gap : a hole is filled when its diameter <= ``gap`` x the mean spacing of its vertices
        (0 disables) and <= ``max_m`` metres

    Returns
    -------
    new_faces : (g, 3) int64, to be appended to ``faces``
    stats : ``holes`` (closed boundary loops of at most MAX_LOOP_EDGES edges),
        ``holes_filled``, ``fill_faces``,
        ``fill_diameter_max_m`` (the widest hole filled)
    """
    faces = np.asarray(faces, dtype=np.int64)
    stats = {"holes": 0, "holes_filled": 0, "fill_faces": 0, "fill_diameter_max_m": 0.0}
    empty = np.empty((0, 3), dtype=np.int64)
    if gap <= 0 or len(faces) == 0:
        return empty, stats
    if on_boundary is None:
        faces, on_b0 = boundary_band(faces, len(vertices))
    else:
        on_b0 = on_boundary
    boundary = boundary_edges(faces)
    boundary = boundary[on_b0[boundary].any(axis=1)]
    loops, _ = boundary_loops(boundary, MAX_LOOP_EDGES)
    stats["holes"] = len(loops)
    lens = np.array([len(lp) for lp in loops], dtype=np.int64)
    cand = np.flatnonzero((lens >= 3) & (lens <= MAX_LOOP_EDGES))
    if len(cand) == 0:
        return empty, stats
    # Diameter and spacing of each candidate loop, by padded (c, L) arrays.
    width = int(lens[cand].max())
    ring = np.full((len(cand), width), -1, dtype=np.int64)
    for row, i in enumerate(cand):
        ring[row, : lens[i]] = loops[i]
    mask = ring >= 0
    pts = vertices[np.where(mask, ring, 0)]
    diam = np.zeros(len(cand))
    for j in range(1, width):  # each pair once: vertex j against those before it
        d = np.linalg.norm(pts[:, :j] - pts[:, j : j + 1], axis=2)
        d = np.where(mask[:, :j] & mask[:, j : j + 1], d, 0.0)
        diam = np.maximum(diam, d.max(axis=1))
    sp = np.where(mask, spacing[np.where(mask, ring, 0)], 0.0).sum(axis=1) / mask.sum(axis=1)
    ok = diam <= np.minimum(gap * sp, max_m)
    cand, diam, ring = cand[ok], diam[ok], ring[ok]
    if len(cand) == 0:
        return empty, stats

    pieces, owner = [], []
    n3 = lens[cand] == 3
    if n3.any():
        pieces.append(ring[n3][:, [0, 2, 1]])  # reversed: against the loop
        owner.append(np.flatnonzero(n3))
    n4 = lens[cand] == 4
    if n4.any():
        r = ring[n4][:, :4]
        d02 = np.linalg.norm(vertices[r[:, 0]] - vertices[r[:, 2]], axis=1)
        d13 = np.linalg.norm(vertices[r[:, 1]] - vertices[r[:, 3]], axis=1)
        use02 = d02 <= d13
        # Loop a b c d -> faces against it: (a, c, b), (a, d, c) or (b, d, c), (b, a, d).
        t1 = np.where(use02[:, None], r[:, [0, 2, 1]], r[:, [1, 3, 2]])
        t2 = np.where(use02[:, None], r[:, [0, 3, 2]], r[:, [1, 0, 3]])
        rows = np.flatnonzero(n4)
        pieces += [t1, t2]
        owner += [rows, rows]
    for row in np.flatnonzero(lens[cand] > 4):
        f = _earclip(vertices, ring[row, : lens[cand[row]]])
        if f is not None:
            pieces.append(f)
            owner.append(np.full(len(f), row))
    if not pieces:
        return empty, stats
    new = np.concatenate(pieces)
    owner = np.concatenate(owner)
    # Drop fills that would give an edge more than two faces (a diagonal that already exists).
    # Only the faces with two vertices of the fills can share an edge with one.
    mark = np.zeros(index_bound(faces, new), dtype=bool)
    mark[new.ravel()] = True
    faces = faces[np.count_nonzero(mark[faces], axis=1) >= 2]
    for _ in range(3):
        keys, face_of = _edge_keys(np.concatenate([faces, new]))
        _, inverse, counts = unique(keys, return_inverse=True, return_counts=True)
        over = counts[inverse] > 2
        bad_new = face_of[over & (face_of >= len(faces))] - len(faces)
        if len(bad_new) == 0:
            break
        drop = np.isin(owner, owner[bad_new])
        new, owner = new[~drop], owner[~drop]
    filled = unique(owner) if len(owner) else owner
    stats["holes_filled"] = len(filled)
    stats["fill_faces"] = len(new)
    stats["fill_diameter_max_m"] = float(diam[filled].max()) if len(filled) else 0.0
    return new, stats


def boundary_edges(faces: np.ndarray) -> np.ndarray:
    """Directed edges (e, 2) that only one face has (as that face runs them): the boundary
    of an edge-manifold mesh. One sort of the edge keys."""
    return _boundary(faces)[0]


def _boundary(faces: np.ndarray) -> tuple[np.ndarray, bool]:
    """(:func:`boundary_edges` of ``faces``, whether no edge has more than two faces)."""
    a, b = face_edges(faces)
    order, k = sort_with_order(edge_keys(a, b, index_bound(a)))
    single = np.ones(len(k), dtype=bool)
    manifold = True
    if len(k) > 1:
        # A pair of faces matches when they run the edge in opposite directions; two faces
        # running it the same way (an orientation flip) leave both half-edges open, which
        # keeps every vertex balanced (as many boundary edges in as out).
        same = k[1:] == k[:-1]
        manifold = not (same[1:] & same[:-1]).any()
        src = a[order]
        same &= src[1:] != src[:-1]
        single[1:] &= ~same
        single[:-1] &= ~same
    sel = order[single]
    return np.stack([a[sel], b[sel]], axis=1), manifold


def boundary_band(faces: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The faces (k, 3) touching a boundary vertex of ``faces``, and the (n,) bool mask of
    the boundary vertices. Every boundary edge of the band that has an end on the mask is a
    boundary edge of the whole mesh (the band's own cut edges touch no boundary vertex), and
    faces added between boundary vertices can only conflict with faces of the band."""
    on_b = np.zeros(n, dtype=bool)
    on_b[boundary_edges(faces).ravel()] = True
    return faces[on_b[faces].any(axis=1)], on_b


def _half_edge_keys(faces: np.ndarray, n: int) -> np.ndarray:
    """(3f,) directed edge keys a -> b of the faces (:func:`keys.half_edge_keys`, vertices
    below ``n``)."""
    return half_edge_keys(*face_edges(faces), n)


def stitch(
    points,
    normals,
    faces,
    idx,
    radius,
    cos_min,
    cos_max,
    rounds: int = 3,
    on_boundary=None,
):
    """Faces bridging the gaps along creases (a wall meeting the floor, a corner), where the
    triangulation leaves a strip because it joins only points of similar normals.

    Each boundary edge a -> b gets the best third vertex c among the boundary vertices near
    a and b: every edge of (b, a, c) no longer than ``radius`` (n,) metres at a and b (the
    triangulation's own bound), every angle within the bounds (cosines ``cos_min`` ..
    ``cos_max``), and the face's normal agreeing with the normals of its three vertices
    (so c lies on the open side of a -> b, and two surfaces facing each other across a thin
    gap are never joined). The best (largest smallest angle) face per edge is kept unless a
    better one takes an edge, or it would give an edge a third face or repeat a half-edge.
    Returns the new faces (g, 3) int64 and their count per round."""
    faces = np.asarray(faces, dtype=np.int64)
    added = []
    counts = []
    if on_boundary is None:
        faces, on_b0 = boundary_band(faces, len(points))
    else:
        on_b0 = on_boundary
    for _ in range(rounds):
        allf = np.concatenate([faces, *added]) if added else faces
        b_edges, manifold = _boundary(allf)
        b_edges = b_edges[on_b0[b_edges].any(axis=1)]
        if len(b_edges) == 0:
            break
        on_b = np.zeros(len(points), dtype=bool)
        on_b[b_edges.ravel()] = True
        a, b = b_edges[:, 0], b_edges[:, 1]
        cand = np.concatenate([idx[a], idx[b]], axis=1).astype(np.int64)  # (e, 2m)
        ok = on_b[cand] & (cand != a[:, None]) & (cand != b[:, None])
        # Work on the (edge, candidate) pairs left: a few per edge.
        r, k = np.nonzero(ok)
        ea, eb, c = a[r], b[r], cand[r, k]
        rad = np.minimum(radius[ea], radius[eb])
        pa, pb, pc = points[ea], points[eb], points[c]
        e_ab, e_bc, e_ca = pb - pa, pc - pb, pa - pc
        l_ab = np.sqrt(np.einsum("ij,ij->i", e_ab, e_ab))
        l_bc = np.sqrt(np.einsum("ij,ij->i", e_bc, e_bc))
        l_ca = np.sqrt(np.einsum("ij,ij->i", e_ca, e_ca))
        good = (l_bc <= rad) & (l_ca <= rad) & (l_ab <= rad) & (l_bc > 0) & (l_ca > 0)
        good &= l_ab > 0
        with np.errstate(invalid="ignore", divide="ignore"):
            c_a = -np.einsum("ij,ij->i", e_ca, e_ab) / (l_ca * l_ab)
            c_b = -np.einsum("ij,ij->i", e_ab, e_bc) / (l_ab * l_bc)
            c_c = -np.einsum("ij,ij->i", e_bc, e_ca) / (l_bc * l_ca)
        cmax = np.maximum(np.maximum(c_a, c_b), c_c)
        cmin = np.minimum(np.minimum(c_a, c_b), c_c)
        good &= (cmax <= cos_min) & (cmin >= cos_max)
        # Face (b, a, c): normal (a - b) x (c - b) must agree with the vertex normals.
        fn = np.cross(-e_ab, e_bc)
        good &= np.einsum("ij,ij->i", fn, normals[ea]) > 0
        good &= np.einsum("ij,ij->i", fn, normals[eb]) > 0
        good &= np.einsum("ij,ij->i", fn, normals[c]) > 0
        if not good.any():
            break
        r, ea, eb, c, score = r[good], ea[good], eb[good], c[good], -cmax[good]
        # The best candidate per edge (larger smallest angle first).
        order = np.lexsort((-score, r))
        first = np.r_[True, r[order][1:] != r[order][:-1]]
        pick = order[first]
        new = np.stack([eb[pick], ea[pick], c[pick]], axis=1)
        prio = score[pick]
        # One face per vertex triple (two boundary edges may propose the same face).
        key = _triple_keys(new, len(points))
        order = np.lexsort((-prio, key))
        first = np.r_[True, key[order][1:] != key[order][:-1]]
        pick = order[first]
        new, prio = new[pick], prio[pick]
        new, prio = _accept(allf, new, prio, manifold)
        if len(new) == 0:
            break
        added.append(new)
        counts.append(len(new))
    out = np.concatenate(added) if added else np.empty((0, 3), dtype=np.int64)
    return out, counts


def _accept(faces, new, prio, manifold: bool = False):
    """The new faces that keep the mesh edge-manifold and consistently oriented: greedy by
    ``prio`` (higher first) over faces whose half-edges are not used yet (existing faces
    first), in a few vectorised rounds. ``manifold``: no edge of ``faces`` has more than
    two faces; then only the faces with two vertices of the new ones take part (the same
    result: every face on an edge of a new face is among them, the others are accepted at
    once and change no count on those edges; 5 times fewer)."""
    from flexdrake.environment.triangulate import manifold_select

    if manifold and len(new):
        mark = np.zeros(index_bound(faces, new), dtype=bool)
        mark[new.ravel()] = True
        faces = faces[np.count_nonzero(mark[faces], axis=1) >= 2]
    n_old = len(faces)
    both = np.concatenate([faces, new])
    n_vertices = index_bound(both)
    pr = np.concatenate([np.full(n_old, np.inf), prio])
    keep = manifold_select(both, pr)
    keep[:n_old] = True
    # Repeated half-edges (two faces running the same way along an edge): drop the worse.
    for _ in range(4):
        sel = np.flatnonzero(keep)
        hk = _half_edge_keys(both[sel], n_vertices)
        face_of = np.tile(sel, 3)
        _, inverse, counts = unique(hk, return_inverse=True, return_counts=True)
        dup = counts[inverse] > 1
        if not dup.any():
            break
        # In each duplicated half-edge, the lowest priority face goes (never an old one).
        grp = inverse[dup]
        fo = face_of[dup]
        order = np.lexsort((pr[fo], grp))
        starts = np.r_[True, grp[order][1:] != grp[order][:-1]]
        worst = fo[order][starts]
        worst = worst[worst >= n_old]
        if len(worst) == 0:
            break
        keep[worst] = False
    keep = keep[n_old:]
    return new[keep], prio[keep]


def relax_vote(faces, spare, priority, on_boundary, rounds: int = 2):
    """Proposals that lacked votes (or lost an edge, or broke the angle bounds) and close a
    boundary edge: each spare face (k, 3) that runs a boundary edge of ``faces`` the other
    way is a candidate; greedy by ``priority`` under the manifold and orientation rules.
    Returns the faces to add."""
    added = []
    for _ in range(rounds):
        cur = np.concatenate([faces, *added]) if added else faces
        b, manifold = _boundary(cur)
        b = b[on_boundary[b].any(axis=1)]
        if len(b) == 0 or len(spare) == 0:
            break
        nv = index_bound(cur, spare)
        want = np.sort(half_edge_keys(b[:, 1], b[:, 0], nv))  # the opposite half-edges
        hk = _half_edge_keys(spare, nv).reshape(3, -1)
        pos = np.minimum(np.searchsorted(want, hk), len(want) - 1)
        closes = (want[pos] == hk).any(axis=0)
        if not closes.any():
            break
        new, _ = _accept(cur, spare[closes], priority[closes], manifold)
        if len(new) == 0:
            break
        added.append(new)
        spare, priority = spare[~closes], priority[~closes]
    return np.concatenate(added) if added else np.empty((0, 3), dtype=np.int64)


#: A face longer than the fill's cap is still added when it lies in the tangent planes of
#: its three vertices within this angle (degrees): one surface sampled sparsely (a grazing
#: strip 4 x 12 cm between points), not a bridge between two (a face between a pipe and the
#: wall behind stands across both their tangent planes) ...
TANGENT_DEG = 20.0
#: ... and its centroid lies at least this many times its inradius from the faces already
#: there (a face over a hole is at least about its inradius from the faces around it; one
#: that overlaps them is within the noise).
CLEAR_INRADII = 0.5


def sparse_faces(points: np.ndarray, normals: np.ndarray, faces: np.ndarray, around):
    """(k,) bool: which ``faces`` (k, 3) may close a gap wider than the fill's cap: their
    normal within ``TANGENT_DEG`` of each of their vertices' ``normals`` (n, 3), all on one
    side, and their centroid ``CLEAR_INRADII`` inradii or more from the faces ``around``
    (m, 3) (the mesh near the boundary)."""
    if len(faces) == 0 or len(around) == 0:
        return np.zeros(len(faces), dtype=bool)
    p = points[faces]
    fn = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    area2 = np.linalg.norm(fn, axis=1)
    fn /= np.maximum(area2, 1e-30)[:, None]
    c = np.einsum("kj,kij->ki", fn, normals[faces])
    cos_t = np.cos(np.radians(TANGENT_DEG))
    ok = (c >= cos_t).all(axis=1) | (c <= -cos_t).all(axis=1)
    if ok.any():
        ok[ok] = clear_of(points, faces[ok], around)
    return ok


def clear_of(points: np.ndarray, faces: np.ndarray, around: np.ndarray) -> np.ndarray:
    """(k,) bool: which ``faces`` (k, 3) have their centroid ``CLEAR_INRADII`` inradii or
    more from the faces ``around`` (m, 3): over a hole, not over the surface."""
    from flexdrake.environment.quality import _scene, distance

    if len(faces) == 0 or len(around) == 0:
        return np.ones(len(faces), dtype=bool)
    p = points[faces]
    area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    perimeter = sum(np.linalg.norm(p[:, i] - p[:, (i + 1) % 3], axis=1) for i in range(3))
    inradius = area2 / np.maximum(perimeter, 1e-30)
    return distance(_scene(points, around), p.mean(axis=1)) >= CLEAR_INRADII * inradius


def close_gaps(
    points, normals, faces, idx, spacing, cfg, spare=None, spare_priority=None
) -> tuple[np.ndarray, dict]:
    """The fill stage: :func:`relax_vote` with the triangulation's ``spare`` proposals, then
    :func:`stitch` along creases, then :func:`fill_holes`, on the band of faces around the
    boundary. ``spacing`` (n,) metres is the local spacing the triangle edges are bounded by
    (``cfg.mu`` times it). Returns the faces to add and stats (``relaxed_faces``,
    ``stitch_faces``, ``holes``, ``holes_filled``, ``fill_faces``, ``fill_diameter_max_m``)."""
    stats: dict = {}
    faces = np.asarray(faces, dtype=np.int64)
    band, on_b = boundary_band(faces, len(points))
    parts = []
    cap = cfg.fill_max_m if cfg.fill_max_m > 0 else np.inf
    if spare is not None and len(spare):
        # Only spares between boundary vertices can close a boundary edge; none longer
        # than the cap.
        near = np.flatnonzero(on_b[spare].sum(axis=1) >= 2)
        p = points[spare[near]]
        longest = np.max(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=2), axis=1, initial=0.0)
        beyond = np.flatnonzero(longest > cap)
        short = longest <= cap
        short[beyond] = sparse_faces(points, normals, spare[near[beyond]], band)
        near = near[short]
        cand = orient(points, normals, spare[near])
        relaxed = relax_vote(band, cand, spare_priority[near], on_b)
        parts.append(relaxed)
        band = np.concatenate([band, relaxed])
        stats["relaxed_faces"] = len(relaxed)
    cos_min = np.cos(np.radians(cfg.theta_t_min_deg))
    cos_max = np.cos(np.radians(cfg.theta_t_max_deg))
    radius = np.minimum(cfg.mu * spacing, cap)
    bridge, _ = stitch(points, normals, band, idx, radius, cos_min, cos_max, on_boundary=on_b)
    stats["stitch_faces"] = len(bridge)
    parts.append(bridge)
    band = np.concatenate([band, bridge])
    holes, fill_stats = fill_holes(points, band, spacing, cfg.fill_gap, on_boundary=on_b, max_m=cap)
    parts.append(holes)
    stats.update(fill_stats)
    return np.concatenate(parts), stats
