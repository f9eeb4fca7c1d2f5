"""Local projection triangulation with consensus (the ``paper`` mesher's core).

For each point p (in chunks of points, one compiled loop per point:
:mod:`flexdrake.environment.fan_kernels`):

1. candidates: its nearest neighbours within ``mu`` times the local spacing whose normals agree
   with p's within ``theta_s_max``;
2. project them to p's tangent plane and sort them by angle around p;
3. keep the *visible* ones: the 2D Delaunay neighbours of p among the candidates. They are the
   vertices of the convex hull of the candidates inverted about p (q -> q / |q|^2, polar duality
   of p's Voronoi cell), found by repeatedly dropping reflex vertices of the angle-sorted ring;
4. fan triangles (p, n_i, n_i+1) between consecutive visible neighbours, kept when every angle
   lies in [theta_t_min, theta_t_max] and every edge is shorter than the radius.

A triangle {a, b, c} is proposed by each of its vertices whose fan holds it; it is kept when at
least ``consensus`` of them agree (a sorted-triple hash and counts). Last, faces are accepted
greedily so that no edge has more than two faces (more votes first, then better angles).

Optionally (``mend_rounds``), triangles out of the angle bounds that the neighbours agree on are
mended by dropping the point that forces them and triangulating its neighbours again.
Work runs in chunks of points on a thread per core, in two passes that give the same fans
as one: the nearest ``FIRST_CANDIDATES`` (12) candidates first; a point is settled when its
ring is closed and every further candidate lies outside the circumcircles of its fan
triangles (they all pass through the point, so a distance over twice the largest
circumradius suffices); the few points left (4 % on the test field) get all of them.
"""

from __future__ import annotations

import itertools

import numpy as np

from flexdrake.environment.keys import edge_keys, face_edges, index_bound, unique

#: Points per chunk of the fans (a thread each; small chunks keep the temporaries small).
CHUNK = 20_000
#: Candidates of the first pass of :func:`propose` (rows it cannot settle get them all).
FIRST_CANDIDATES = 12


def parallel_map(fn, items):
    """``map`` over a thread pool with one thread per core (numpy releases the GIL in the
    heavy array operations, so chunks of points run side by side); results in order."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    workers = min(os.cpu_count() or 1, len(items))
    if workers <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(workers) as pool:
        return list(pool.map(fn, items))


#: Fewest rows worth splitting over threads in :func:`split_map`.
SPLIT_MIN = 100_000


def split_map(fn, n: int):
    """``fn(s)`` for contiguous slices ``s`` of ``range(n)``, one per core, computed side by
    side (:func:`parallel_map`) and joined: for a function of each row alone (element-wise
    numpy on faces), the same as ``fn(slice(0, n))``. ``fn`` returns an array or a tuple of
    arrays (or None entries), each with one entry per row of its slice."""
    import os

    parts = min(os.cpu_count() or 1, max(1, n // SPLIT_MIN))
    if parts <= 1:
        return fn(slice(0, n))
    cuts = np.linspace(0, n, parts + 1).astype(int)
    outs = parallel_map(fn, [slice(a, b) for a, b in itertools.pairwise(cuts.tolist())])
    if not isinstance(outs[0], tuple):
        return np.concatenate(outs)
    return tuple(
        None if outs[0][i] is None else np.concatenate([o[i] for o in outs])
        for i in range(len(outs[0]))
    )


def _tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (n, 3) spanning each tangent plane."""
    a = np.zeros_like(normals)
    use_x = np.abs(normals[:, 0]) < 0.9
    a[use_x, 0] = 1.0
    a[~use_x, 1] = 1.0
    u = np.cross(normals, a)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(normals, u)
    return u, v


def fans(points, normals, idx, dist, valid, cfg, centres=None):
    """The fan triangles (f, 3) int64 proposed by every valid point (or by ``centres``),
    counter-clockwise about the centre's normal, every edge within the centre's radius.

    Parameters
    ----------
    points, normals : (n, 3) float (metres; unit)
    idx, dist : (n, m) neighbour indices and distances (metres), sorted by distance
    valid : (n,) bool, points that take part (outliers excluded)
    cfg : MeshConfig
    """
    from flexdrake.environment import fan_kernels as K

    m = min(cfg.fan_candidates, idx.shape[1])
    cos_s = float(np.cos(np.radians(cfg.theta_s_max_deg)))
    centres_all = np.flatnonzero(valid) if centres is None else np.asarray(centres)
    # One float32 row per point (relative to the centre of the cloud) for the gathers.
    pts = K.point_rows(points, normals, valid, points.mean(axis=0))
    no_order = np.empty((0, m), dtype=np.intp)
    idx = np.ascontiguousarray(idx)
    dist = np.ascontiguousarray(dist)
    centres_all = centres_all.astype(np.int64, copy=False)

    def chunk(ci, m=m, check=False):
        # The compiled rows (fan_kernels: the arithmetic of the former numpy chunk).
        radius = cfg.mu * dist[ci, min(5, m - 1)]
        u, v = _tangent_frames(normals[ci])
        u, v = u.astype(np.float32), v.astype(np.float32)
        args = (idx, dist, pts, u, v, radius, cos_s, m)
        tri, per_row, certain, tied = K.fan_rows(ci, *args, m_full, check, no_order)
        if tied.any():
            # Rows with two candidates at one angle: numpy's sort order (ties unstable).
            t = np.flatnonzero(tied)
            sub = (idx, dist, pts, u[t], v[t], radius[t], cos_s, m)
            order = np.argsort(K.angles(ci[t], *sub), axis=1)
            tri_t, per_t, certain[t], _ = K.fan_rows(ci[t], *sub, m_full, check, order)
            per_row[t] = per_t
            rows = np.concatenate([np.flatnonzero(~tied), t])
            row_of = np.repeat(rows, np.concatenate([per_row[~tied], per_t]))
            tri = np.concatenate([tri, tri_t])[np.argsort(row_of, kind="stable")]
        return tri, (ci[~certain] if check else None)

    chunks = [centres_all[s : s + CHUNK] for s in range(0, len(centres_all), CHUNK)]
    m_full = m
    m_first = min(m, FIRST_CANDIDATES)
    if m_first < m:
        # Two passes, same faces: the nearest FIRST_CANDIDATES first; the rows whose fan
        # further candidates could change (see ``chunk``) again with all of them.
        first = parallel_map(lambda ci: chunk(ci, m_first, True), chunks)
        again = np.concatenate([f[1] for f in first])
        redo = [again[s : s + CHUNK] for s in range(0, len(again), CHUNK)]
        outs = [f[0] for f in first] + [f[0] for f in parallel_map(chunk, redo)]
    else:
        outs = [f[0] for f in parallel_map(chunk, chunks)]
    if not outs:
        return np.empty((0, 3), dtype=np.int64)
    return np.concatenate(outs)


def shape(points, faces, cfg, culprits: bool = True):
    """The angle bounds of triangles ``faces`` (f, 3): ``quality`` (f,) the smallest angle,
    radians; ``in_bounds`` (f,) bool, every angle within [theta_t_min, theta_t_max];
    ``culprit`` (f,) int64, the vertex to drop to mend a triangle out of bounds: the vertex
    of the largest angle when that is too large (a cap), else the later end of the shortest
    edge (a needle: two points too close); None without ``culprits``."""
    cos_min = np.cos(np.radians(cfg.theta_t_min_deg))
    cos_max = np.cos(np.radians(cfg.theta_t_max_deg))
    if not culprits:
        from flexdrake.environment import fan_kernels as K

        faces = np.ascontiguousarray(faces, dtype=np.int64)
        quality, inb = K.face_shape(np.ascontiguousarray(points), faces, cos_min, cos_max)
        return quality, inb, None
    # Per-coordinate columns (numpy is slow over a trailing axis of 3).
    cols = [np.ascontiguousarray(points[:, a]) for a in range(3)]
    v = [[c[faces[:, i]] for c in cols] for i in range(3)]
    e01 = [v[1][a] - v[0][a] for a in range(3)]
    e12 = [v[2][a] - v[1][a] for a in range(3)]
    e20 = [v[0][a] - v[2][a] for a in range(3)]

    def dot(p, q):
        return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]

    l01, l12, l20 = np.sqrt(dot(e01, e01)), np.sqrt(dot(e12, e12)), np.sqrt(dot(e20, e20))
    with np.errstate(invalid="ignore", divide="ignore"):
        c0 = -dot(e20, e01) / (l20 * l01)
        c1 = -dot(e01, e12) / (l01 * l12)
        c2 = -dot(e12, e20) / (l12 * l20)
    cmax = np.maximum(np.maximum(c0, c1), c2)
    cmin = np.minimum(np.minimum(c0, c1), c2)
    inb = (cmax <= cos_min) & (cmin >= cos_max)
    quality = np.arccos(np.clip(cmax, -1.0, 1.0))
    if not culprits:
        return quality, inb, None
    cosines = np.stack([c0, c1, c2], axis=1)
    rows3 = np.arange(len(faces))
    cap = faces[rows3, np.argmin(cosines, axis=1)]
    # Edge i of (e01, e12, e20) joins vertices (i, i+1); the shortest edge's later index.
    k = np.argmin(np.stack([l01, l12, l20], axis=1), axis=1)
    ends = np.maximum(faces[rows3, k], faces[rows3, (k + 1) % 3])
    culprit = np.where(cmin < cos_max, cap, ends)
    return quality, inb, culprit


def propose(points, normals, idx, dist, valid, cfg, centres=None):
    """The fan triangles proposed by every valid point (or by ``centres``), with their
    :func:`shape` (computed once per distinct triangle).

    Parameters
    ----------
    points, normals : (n, 3) float (metres; unit)
    idx, dist : (n, m) neighbour indices and distances (metres), sorted by distance
    valid : (n,) bool, points that take part (outliers excluded)
    cfg : MeshConfig

    Returns
    -------
    faces : (f, 3) int64, vertex indices, counter-clockwise about the centre's normal
    quality, in_bounds, culprit : (f,) each, see :func:`shape`
    """
    tri = fans(points, normals, idx, dist, valid, cfg, centres)
    if len(tri) == 0:
        e = np.empty(0, dtype=np.int64)
        return tri, np.empty(0), np.empty(0, dtype=bool), e
    _, first, inverse = unique(_triple_keys(tri, len(points)), True, True)
    quality, inb, culprit = shape(points, tri[first], cfg)
    return tri, quality[inverse], inb[inverse], culprit[inverse]


#: Bits per vertex index in a packed triple key (below ``2**TRIPLE_BITS`` vertices).
TRIPLE_BITS = 21


def _sorted_columns(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The smallest, middle and largest vertex index of each face (f,) each, int64 (by
    minimum and maximum: a row sort of (f, 3) is 5 times slower)."""
    a, b, c = (np.asarray(faces[:, i], dtype=np.int64) for i in range(3))
    lo = np.minimum(np.minimum(a, b), c)
    hi = np.maximum(np.maximum(a, b), c)
    return lo, a + b + c - lo - hi, hi


def _triple_keys(faces: np.ndarray, n: int) -> np.ndarray:
    """A (f,) key identifying each face as an unordered vertex triple; below
    ``2**TRIPLE_BITS`` vertices the sorted triple packed into bits (:func:`_key_faces`
    unpacks it)."""
    if n < 2**TRIPLE_BITS:
        from flexdrake.environment.key_kernels import triple_keys

        return triple_keys(np.ascontiguousarray(faces), TRIPLE_BITS)
    lo, mid, hi = _sorted_columns(faces)
    # Larger meshes: rank the triples with a lexsort instead of bit packing.
    s = np.stack([lo, mid, hi], axis=1)
    order = np.lexsort((hi, mid, lo))
    ss = s[order]
    new = np.ones(len(s), dtype=bool)
    new[1:] = (ss[1:] != ss[:-1]).any(axis=1)
    rank = np.cumsum(new) - 1
    keys = np.empty(len(s), dtype=np.int64)
    keys[order] = rank
    return keys


def _key_faces(keys: np.ndarray) -> np.ndarray:
    """(k, 3) int64 faces (vertex indices ascending) of packed triple keys."""
    mask = (1 << TRIPLE_BITS) - 1
    return np.stack([keys >> (2 * TRIPLE_BITS), (keys >> TRIPLE_BITS) & mask, keys & mask], axis=1)


def consensus(faces, quality, n_points, min_votes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unique faces with their number of proposing vertices; keeps those with at least
    ``min_votes`` votes. Returns faces (k, 3), votes (k,), quality (k,) (None when
    ``quality`` is None). With ``quality`` given each face is as one of its proposers gave it;
    without, and below ``2**TRIPLE_BITS`` vertices, it is unpacked from its key (ascending
    vertex indices: orient it), which needs one sort of the keys and no argsort."""
    if len(faces) == 0:
        return faces, np.empty(0, dtype=np.int64), quality
    keys = _triple_keys(faces, n_points)
    if quality is None and n_points < 2**TRIPLE_BITS:
        uniq, votes = unique(keys, return_counts=True)
        keep = votes >= min_votes
        return _key_faces(uniq[keep]), votes[keep], None
    _, first, votes = unique(keys, return_index=True, return_counts=True)
    keep = votes >= min_votes
    q = None if quality is None else quality[first[keep]]
    return faces[first[keep]], votes[keep], q


def _edge_keys(faces: np.ndarray, n: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(3f,) undirected edge keys (:func:`keys.edge_keys` with ``n`` vertices; by default
    one more than the largest index) and the face of each."""
    a, b = face_edges(faces)
    keys = edge_keys(a, b, index_bound(a) if n is None else n)
    return keys, np.tile(np.arange(len(faces)), 3)


def manifold_select(faces, priority, rounds: int = 8) -> np.ndarray:
    """(f,) bool: faces accepted so that no edge has more than two faces.

    Greedy by ``priority`` (higher first), in rounds: a pending face is accepted when, on each
    of its edges, it ranks among the free slots left by the faces already accepted."""
    f = len(faces)
    accepted = np.zeros(f, dtype=bool)
    pending = np.ones(f, dtype=bool)
    if f == 0:
        return accepted
    from flexdrake.environment.key_kernels import faces_over

    keys, face_of = _edge_keys(faces)
    uniq, inverse, counts = unique(keys, return_inverse=True, return_counts=True)
    # Faces whose edges all have at most two faces are accepted at once; only the others
    # (usually well under 1 %) compete in the greedy rounds.
    conflicted = faces_over(inverse, counts, f, 2)
    accepted[~conflicted] = True
    pending[~conflicted] = False
    if not conflicted.any():
        return accepted
    # The rounds work on the entries (face, edge) of the conflicted faces only, with the
    # slots their edges have left after the faces accepted at once.
    used = np.bincount(inverse[accepted[face_of]], minlength=len(uniq))
    sub = np.flatnonzero(conflicted[face_of])
    cf = np.flatnonzero(conflicted)
    local = np.full(f, -1, dtype=np.int64)
    local[cf] = np.arange(len(cf))
    s_face, s_edge, s_pr = local[face_of[sub]], inverse[sub], priority[face_of[sub]]
    c_pending = np.ones(len(cf), dtype=bool)
    c_accepted = np.zeros(len(cf), dtype=bool)
    for _ in range(rounds):
        live = c_pending[s_face]
        # Rank pending faces on each edge by priority (0 = best).
        sel = np.flatnonzero(live)
        order = sel[np.lexsort((-s_pr[sel], s_edge[sel]))]
        grp = s_edge[order]
        start = np.r_[0, np.flatnonzero(grp[1:] != grp[:-1]) + 1]
        rank = np.arange(len(order)) - np.repeat(start, np.diff(np.r_[start, len(order)]))
        fits = np.zeros(len(sub), dtype=bool)
        fits[order] = rank < (2 - used[grp])
        ok_face = np.bincount(s_face, weights=~(fits | ~live), minlength=len(cf)) == 0
        new = c_pending & ok_face
        if not new.any():
            break
        c_accepted |= new
        c_pending &= ~new
        used += np.bincount(s_edge[new[s_face]], minlength=len(uniq))
        # Faces that can never fit any more (an edge already full) leave the pending set.
        full = used[s_edge] >= 2
        blocked = np.bincount(s_face, weights=full & c_pending[s_face], minlength=len(cf)) > 0
        c_pending &= ~blocked
        if not c_pending.any():
            break
    accepted[cf[c_accepted]] = True
    return accepted


def _mended(points, normals, idx, dist, valid, cfg):
    """The proposals after ``cfg.mend_rounds`` rounds of mending (see :func:`triangulate`):
    distinct faces, their votes, their quality (-1 when out of bounds), the number of
    proposals first made and the number of points dropped. ``valid`` is updated."""
    n = len(points)
    tri, quality, inb, culprit = propose(points, normals, idx, dist, valid, cfg)
    proposed = len(tri)
    dropped = 0
    m = min(cfg.fan_candidates, idx.shape[1])
    for _ in range(cfg.mend_rounds):
        bad = ~inb
        if not bad.any():
            break
        keys = _triple_keys(tri, n)
        _, inverse, votes = unique(keys, return_inverse=True, return_counts=True)
        agreed_bad = bad & (votes[inverse] >= cfg.consensus)
        drop = unique(culprit[agreed_bad])
        drop = drop[valid[drop]]
        if len(drop) == 0:
            break
        dropped += len(drop)
        gone = np.zeros(n, dtype=bool)
        gone[drop] = True
        valid &= ~gone
        affected = valid & gone[idx[:, :m]].any(axis=1)
        keep = ~affected[tri[:, 0]] & ~gone[tri].any(axis=1)
        t2, q2, i2, c2 = propose(points, normals, idx, dist, valid, cfg, np.flatnonzero(affected))
        tri = np.concatenate([tri[keep], t2])
        quality = np.concatenate([quality[keep], q2])
        inb = np.concatenate([inb[keep], i2])
        culprit = np.concatenate([culprit[keep], c2])
    every, votes_all, q_all = consensus(tri, np.where(inb, quality, -1.0), n, 1)
    return every, votes_all, q_all, proposed, dropped


def triangulate(points, normals, idx, dist, valid, cfg, return_spare: bool = False):
    """Faces (f, 3) int64 of the local triangulation with consensus and manifold selection.

    Triangles out of the angle bounds that the neighbours agree on (the local Delaunay
    triangulation forces them: points too close, or one next to an edge) are mended by
    dropping their culprit vertex and triangulating again the points that had it as a
    candidate (``cfg.mend_rounds`` times). Returns the faces (oriented to agree with the point
    normals) and counts per step; with ``return_spare`` also the proposals left out (too few
    votes, out of the angle bounds, or beaten to an edge; not oriented: :func:`orient`) and
    their priorities
    (votes x 10 + smallest angle in radians; -1 for the angle when out of bounds)."""
    n = len(points)
    valid = valid.copy()
    dropped = 0
    if cfg.mend_rounds == 0:
        # The shape of each distinct proposal once (each is proposed by up to 3 vertices).
        tri = fans(points, normals, idx, dist, valid, cfg)
        proposed = len(tri)
        every, votes_all, _ = consensus(tri, None, n, 1)
        q_all, inb_all, _ = split_map(
            lambda s: shape(points, every[s], cfg, culprits=False), len(every)
        )
        q_all = np.where(inb_all, q_all, -1.0)
    else:
        every, votes_all, q_all, proposed, dropped = _mended(points, normals, idx, dist, valid, cfg)
    # Every distinct proposal with its votes; the agreed, in-bound ones compete for the
    # manifold; the others are kept as spares for the fill stage.
    agreed = (votes_all >= cfg.consensus) & (q_all >= 0)
    faces, votes, quality = every[agreed], votes_all[agreed], q_all[agreed]
    keep = manifold_select(faces, votes * 10.0 + quality)
    spare = np.concatenate([faces[~keep], every[~agreed]])
    spare_priority = np.concatenate(
        [(votes * 10.0 + quality)[~keep], (votes_all * 10.0 + q_all)[~agreed]]
    )
    faces = faces[keep]
    faces = split_map(lambda s: orient(points, normals, faces[s]), len(faces))
    stats = {
        "proposed": proposed,
        "points_dropped_to_mend": dropped,
        "agreed": len(votes),
        "manifold": len(faces),
    }
    if return_spare:
        return faces, stats, spare, spare_priority
    return faces, stats


def orient(points, normals, faces):
    """Faces turned to agree with the mean normal of their vertices (in place when ``faces``
    is a C-contiguous int64 array)."""
    from flexdrake.environment import fan_kernels as K

    faces = np.ascontiguousarray(faces, dtype=np.int64)
    return K.orient_faces(np.ascontiguousarray(points), np.ascontiguousarray(normals), faces)
