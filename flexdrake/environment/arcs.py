"""The curved fillings of the shadow stage (:mod:`flexdrake.environment.shadow`, step 5):
a strip's two sides zipped, each diagonal across made a circular arc that goes on with the
surface on both sides (exact on a pipe), and ladders of faces between the arcs.
"""

from __future__ import annotations

import math

import numpy as np

#: The direction of a loop at a vertex: from the SMOOTH-th vertex before to the one after.
SMOOTH = 3
#: The ends of a curved diagonal must agree on its turn within this (degrees), else straight.
ARC_AGREE_DEG = 30.0
#: A diagonal whose direction makes less than acos(OBLIQUE_COS) with the strip stays straight.
OBLIQUE_COS = 0.5
#: Half the window of the running median of the arcs' turns along a strip.
ARC_SMOOTH = 3
#: The largest bulge of an arc from its chord, in chords.
BULGE_MAX = 1.2


def _sums(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """(n, 3): the rows of ``values`` (m, 3) summed by ``index`` (m,)."""
    return np.stack([np.bincount(index, values[:, a], minlength=n) for a in range(3)], axis=1)


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n, 3) area-weighted vertex normals of ``faces`` (unit; zero where no face)."""
    v = vertices
    fn = np.cross(v[faces[:, 1]] - v[faces[:, 0]], v[faces[:, 2]] - v[faces[:, 0]])
    idx = faces.T.ravel()
    # Summed over the vertices the faces use only (a ring round some holes: a few per cent
    # of the mesh), each in the same order.
    used = np.zeros(len(v), dtype=bool)
    used[idx] = True
    used = np.flatnonzero(used)
    local = np.empty(len(v), dtype=np.int64)
    local[used] = np.arange(len(used))
    n = _sums(local[idx], np.tile(fn, (3, 1)), len(used))
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    out = np.zeros((len(v), 3))
    out[used] = np.divide(n, norm, out=np.zeros_like(n), where=norm > 0)
    return out


def into_hole(vertices: np.ndarray, normals: np.ndarray, loop: np.ndarray) -> np.ndarray:
    """(L, 3) unit vectors at the vertices of a boundary ``loop`` (run as its faces run its
    edges: the faces lie to the left, about the normal) in the tangent plane there, across
    the loop, away from the faces: where the surface would go on into the hole."""
    p = vertices[loop]
    w = min(SMOOTH, (len(loop) - 1) // 2)
    e = np.roll(p, -w, axis=0) - np.roll(p, w, axis=0)
    t = np.cross(e, normals[loop])
    norm = np.linalg.norm(t, axis=1, keepdims=True)
    return np.divide(t, norm, out=np.zeros_like(t), where=norm > 0)


def _step_in(vertices, edges, src, outside):
    """For each vertex of ``src`` (n,) bool: the mean of the positions ``vertices`` (n, 3)
    of its neighbours along ``edges`` (e, 2, both ways) that are not ``outside``, and the
    mask of those neighbours."""
    e = edges[src[edges[:, 0]] & ~outside[edges[:, 1]]]
    acc = _sums(e[:, 0], vertices[e[:, 1]], len(src))
    cnt = np.bincount(e[:, 0], minlength=len(src)).astype(float)
    reached = np.zeros(len(src), dtype=bool)
    reached[e[:, 1]] = True
    with np.errstate(invalid="ignore", divide="ignore"):
        return acc / cnt[:, None], reached, e


def inner_points(vertices: np.ndarray, ring: np.ndarray, on_boundary: np.ndarray) -> np.ndarray:
    """(n, 3): for each boundary vertex, a point of the surface about two edges inside the
    hole's rim: the mean over its neighbours off the boundary (along the edges of ``ring``
    (f, 3), the faces around the rims and their neighbours) of the mean of their neighbours
    one step further in (NaN where there is none)."""
    # On the ring's own vertices (numbered in order; the sums run in the same order).
    used = np.zeros(len(vertices), dtype=bool)
    used[ring.ravel()] = True
    used = np.flatnonzero(used)
    local = np.empty(len(vertices), dtype=np.int64)
    local[used] = np.arange(len(used))
    ring = local[ring]
    v, on_b = vertices[used], on_boundary[used]
    e = np.concatenate([ring[:, [0, 1]], ring[:, [1, 2]], ring[:, [2, 0]]])
    e = np.concatenate([e, e[:, ::-1]])
    one, ring1, e1 = _step_in(v, e, on_b, on_b)
    two, _, _ = _step_in(v, e, ring1, on_b | ring1)
    # Mean of the second step over each boundary vertex's first-step neighbours.
    ok = np.isfinite(two[e1[:, 1]]).all(axis=1)
    acc = _sums(e1[ok, 0], two[e1[ok, 1]], len(v))
    cnt = np.bincount(e1[ok, 0], minlength=len(v)).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = acc / cnt[:, None]
    full = np.full((len(vertices), 3), np.nan)
    full[used] = np.where(np.isfinite(out), out, one)
    return full


def circle_tangents(pi: np.ndarray, pa: np.ndarray, pb: np.ndarray) -> np.ndarray:
    """(m, 3) unit tangents at ``pa`` of the circles through ``pi``, ``pa``, ``pb`` (m, 3),
    pointing on from ``pi`` past ``pa`` (the way to ``pb``); the direction ``pi`` -> ``pa``
    where the three are collinear; zero where ``pi`` is unknown (NaN)."""
    a = pi - pa
    b = pb - pa
    n = np.cross(a, b)
    nn = np.einsum("ij,ij->i", n, n)
    # Circumcentre relative to pa: (|a|^2 (b x n) + |b|^2 (n x a)) / (2 |n|^2).
    aa = np.einsum("ij,ij->i", a, a)
    bb = np.einsum("ij,ij->i", b, b)
    with np.errstate(invalid="ignore", divide="ignore"):
        o = (aa[:, None] * np.cross(b, n) + bb[:, None] * np.cross(n, a)) / (2 * nn[:, None])
        t = np.cross(n, -o)  # perpendicular to the radius, in the plane
        t /= np.linalg.norm(t, axis=1, keepdims=True)
        line = -a / np.sqrt(aa)[:, None]
    flat = ~(nn > 1e-12 * aa * bb)
    t = np.where(flat[:, None], line, t)
    # On from pi past pa: against the direction to pi.
    t = np.where((np.einsum("ij,ij->i", t, -a) < 0)[:, None], -t, t)
    bad = ~np.isfinite(t).all(axis=1)
    t[bad] = 0.0
    return t


def arc_curves(
    pa, ta, pb, tb, k: int, max_turn: float = 1.5 * np.pi, smooth: int = 0, curved_out=None
) -> np.ndarray:
    """(m, k + 1, 3) points of circular arcs from ``pa`` to ``pb`` (m, 3) that leave ``pa``
    along ``ta`` and reach ``pb`` against ``tb`` (unit (m, 3), each pointing into the hole).

    The arc turns by the sum of the angles the two tangents make with the chord (the same
    for a circle; with ``smooth`` > 0, the running median of that over ``2 smooth + 1``
    consecutive arcs; at most ``max_turn``) and bulges the way their
    components across the chord point. Straight where a tangent is unknown (zero) or the
    two ends disagree on the turn by more than ``ARC_AGREE_DEG``, or the arc would bulge
    more than ``BULGE_MAX`` chords from its chord. ``curved_out``: a list that receives the
    (m,) bool of the arcs that are curved (not straight)."""
    chord = pb - pa
    c = np.linalg.norm(chord, axis=1)
    u = chord / np.maximum(c, 1e-12)[:, None]
    ang_a = np.arccos(np.clip(np.einsum("ij,ij->i", ta, u), -1.0, 1.0))
    ang_b = np.arccos(np.clip(np.einsum("ij,ij->i", -tb, u), -1.0, 1.0))
    turn = ang_a + ang_b
    known = (np.linalg.norm(ta, axis=1) > 0.5) & (np.linalg.norm(tb, axis=1) > 0.5)
    known &= np.abs(ang_a - ang_b) <= np.radians(ARC_AGREE_DEG)
    if smooth > 0 and known.sum() > 2 * smooth:
        # Consecutive arcs across a strip (a pipe) turn alike: a running median over
        # 2 smooth + 1 of them.
        x = np.pad(turn[known], smooth, mode="edge")
        turn[known] = np.median(np.lib.stride_tricks.sliding_window_view(x, 2 * smooth + 1), 1)
    turn = np.minimum(turn, max_turn)
    w = (ta - np.einsum("ij,ij->i", ta, u)[:, None] * u) + (
        tb - np.einsum("ij,ij->i", tb, u)[:, None] * u
    )
    wn = np.linalg.norm(w, axis=1)
    known &= (wn > 1e-6) & (turn > 1e-3)
    w = w / np.maximum(wn, 1e-12)[:, None]
    half = np.where(known, turn / 2, 0.5)
    r = (c / 2) / np.sin(half)
    # No arc bulges further from its chord than BULGE_MAX chords (a pipe's back seen over
    # 105 degrees of it bulges one chord).
    known &= r * (1.0 - np.cos(half)) <= BULGE_MAX * c
    mid = 0.5 * (pa + pb)
    centre = mid - (r * np.cos(half))[:, None] * w
    phi = np.linspace(-1.0, 1.0, k + 1)[None, :] * half[:, None]  # (m, k + 1)
    arc = centre[:, None] + r[:, None, None] * (
        np.sin(phi)[..., None] * u[:, None] + np.cos(phi)[..., None] * w[:, None]
    )
    s = np.linspace(0.0, 1.0, k + 1)[None, :, None]
    line = pa[:, None] + s * chord[:, None]
    if curved_out is not None:
        curved_out.append(known)
    return np.where(known[:, None, None], arc, line)


def principal_axes(qs: list) -> list:
    """The right singular vectors (3, 3) (``np.linalg.svd(q, full_matrices=False)[2]``) of
    each of ``qs`` (a list of (L, 3) arrays, L >= 3): those of one length in one stacked
    call (the same LAPACK call on each matrix as alone: the same values; 4 times faster
    for a room's thousand loops)."""
    out: list = [None] * len(qs)
    by_len: dict = {}
    for i, q in enumerate(qs):
        by_len.setdefault(len(q), []).append(i)
    for ids in by_len.values():
        vt = np.linalg.svd(np.stack([qs[i] for i in ids]), full_matrices=False)[2]
        for i, x in zip(ids, vt, strict=True):
            out[i] = x
    return out


def zip_sides(vertices: np.ndarray, loop: np.ndarray, axis: np.ndarray | None = None):
    """A loop (L,) cut into its two sides at the ends of its principal axis and zipped: the
    diagonals across (m, 2) (vertex ids on side one, on side two; the first and the last are
    the ends themselves) and, for each step, 0 when it moved on side one, 1 on side two.
    Each step makes one face with two consecutive diagonals and one edge of the loop.
    ``axis``: the principal axis (3,) when known (:func:`principal_axes`)."""
    p = vertices[loop]
    c = p - p.mean(axis=0)
    if axis is None:
        axis = np.linalg.svd(c, full_matrices=False)[2][0]
    s = c @ axis
    i0, i1 = int(np.argmin(s)), int(np.argmax(s))
    n = len(loop)
    one = loop[(i0 + np.arange((i1 - i0) % n + 1)) % n]  # i0 -> i1, the loop's way
    two = loop[(i1 + np.arange((i0 - i1) % n + 1)) % n][::-1]  # i0 -> i1, against it
    return zip_pair(vertices, one, two)


def zip_pair(vertices: np.ndarray, one: np.ndarray, two: np.ndarray):
    """Two sides zipped (as :func:`zip_sides`): ``one`` (a,) in the loop's way and ``two``
    (b,) against it, from one end of a strip to the other; the first diagonal joins their
    first vertices, the last their last ones."""
    # On floats, not numpy scalars (8 times faster a step): the distance as the square
    # root of the three squares summed in order, which is what np.linalg.norm computes for
    # a 3-vector, so the steps are the same.
    p, q = vertices[one].tolist(), vertices[two].tolist()
    a, b = len(p), len(q)
    i = j = 0
    ii, jj, steps = [0], [0], []
    while i < a - 1 or j < b - 1:
        if j == b - 1:
            on_one = True
        elif i == a - 1:
            on_one = False
        else:
            (x0, x1, x2), (y0, y1, y2) = p[i + 1], q[j]
            da = math.sqrt((x0 - y0) * (x0 - y0) + (x1 - y1) * (x1 - y1) + (x2 - y2) * (x2 - y2))
            (x0, x1, x2), (y0, y1, y2) = p[i], q[j + 1]
            db = math.sqrt((x0 - y0) * (x0 - y0) + (x1 - y1) * (x1 - y1) + (x2 - y2) * (x2 - y2))
            on_one = da <= db
        if on_one:
            i += 1
        else:
            j += 1
        ii.append(i)
        jj.append(j)
        steps.append(0 if on_one else 1)
    diag = np.stack([one[ii], two[jj]], axis=1).astype(np.int64, copy=False)
    return diag, np.asarray(steps, dtype=np.int64)


def zip_faces(vertices: np.ndarray, loop: np.ndarray, axis=None) -> np.ndarray:
    """(g, 3) faces filling ``loop`` by :func:`zip_sides` (straight diagonals, ``axis`` as
    there), against the loop (as the faces around it)."""
    diag, steps = zip_sides(vertices, loop, axis)
    a, b = diag[:-1], diag[1:]
    one = steps == 0
    f = np.where(
        one[:, None],
        np.stack([b[:, 0], a[:, 0], a[:, 1]], axis=1),
        np.stack([a[:, 1], b[:, 1], a[:, 0]], axis=1),
    )
    return f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]


def curved_filling(
    vertices,
    normals,
    loop,
    edge_m: float,
    first_id: int,
    inner=None,
    only_curved=False,
    sides=None,
    axis=None,
):
    """A filling of ``loop`` (L,) that continues the surface around it: the loop's two sides
    are zipped (:func:`zip_sides`), each diagonal across becomes an arc between its ends
    (:func:`arc_curves` with the surface's directions into the hole, about ``edge_m`` metres
    a segment), and a ladder of faces joins consecutive arcs. Returns (new vertices (q, 3),
    faces (g, 3), the new vertices numbered from ``first_id``), faces oriented against the
    loop (as the faces around it). With ``only_curved``, only the faces between two
    consecutive curved arcs (a straight diagonal joins two surfaces, not one). ``sides``:
    (one, two) to zip (:func:`zip_pair`) instead of the loop cut at its long axis' ends;
    ``axis``: the loop's principal axis (3,) when known (:func:`principal_axes`)."""
    if sides is not None:
        diag, steps = zip_pair(vertices, *sides)
    else:
        diag, steps = zip_sides(vertices, loop, axis)
    t = into_hole(vertices, normals, loop)
    at = {int(g): r for r, g in enumerate(loop.tolist())}
    ra = np.array([at[int(x)] for x in diag[:, 0]])
    rb = np.array([at[int(x)] for x in diag[:, 1]])
    pa, pb = vertices[diag[:, 0]], vertices[diag[:, 1]]
    longest = float(np.linalg.norm(pa - pb, axis=1).max(initial=0.0))
    k = int(np.clip(np.ceil(1.5 * longest / max(edge_m, 1e-6)), 2, 16))
    ta, tb = t[ra], t[rb]
    if inner is not None:
        # The tangents of the circles through a point inside the rim, the end and the other
        # end (unbiased on a pipe, where the rim's normals lean towards the seen side).
        ca = circle_tangents(inner[diag[:, 0]], pa, pb)
        cb = circle_tangents(inner[diag[:, 1]], pb, pa)
        ta = np.where((np.abs(ca).sum(axis=1) > 0)[:, None], ca, ta)
        tb = np.where((np.abs(cb).sum(axis=1) > 0)[:, None], cb, tb)
    # An oblique diagonal cuts the strip slantwise (an ellipse on a pipe): straight.
    if axis is None:
        q = vertices[loop] - vertices[loop].mean(axis=0)
        axis = np.linalg.svd(q, full_matrices=False)[2][0]
    u = (pb - pa) / np.maximum(np.linalg.norm(pb - pa, axis=1, keepdims=True), 1e-12)
    oblique = np.abs(u @ axis) > OBLIQUE_COS
    ta[oblique] = 0.0
    tb[oblique] = 0.0
    known: list = []
    pts = arc_curves(pa, ta, pb, tb, k, smooth=ARC_SMOOTH, curved_out=known)
    m = len(diag)
    ids = np.empty((m, k + 1), dtype=np.int64)
    ids[:, 0], ids[:, k] = diag[:, 0], diag[:, 1]
    ids[:, 1:k] = first_id + np.arange(m * (k - 1)).reshape(m, k - 1)
    # The ends' diagonals are single vertices: their arcs are that vertex.
    for r in (0, m - 1):
        if diag[r, 0] == diag[r, 1]:
            ids[r] = diag[r, 0]
    cm, cn = ids[:-1], ids[1:]  # consecutive arcs
    on_one = steps == 0
    if only_curved:
        both = known[0][:-1] & known[0][1:]
        cm, cn, on_one = cm[both], cn[both], on_one[both]
    faces = []
    # Moved on side one: (C_{m+1}[t], C_m[t], C_m[t+1]), (C_{m+1}[t], C_m[t+1], C_{m+1}[t+1]).
    a, b = cn[on_one], cm[on_one]
    faces += [
        np.stack([a[:, :-1], b[:, :-1], b[:, 1:]], -1),
        np.stack([a[:, :-1], b[:, 1:], a[:, 1:]], -1),
    ]
    # Moved on side two: (C_m[t], C_m[t+1], C_{m+1}[t+1]), (C_m[t], C_{m+1}[t+1], C_{m+1}[t]).
    a, b = cm[~on_one], cn[~on_one]
    faces += [
        np.stack([a[:, :-1], a[:, 1:], b[:, 1:]], -1),
        np.stack([a[:, :-1], b[:, 1:], b[:, :-1]], -1),
    ]
    f = np.concatenate([x.reshape(-1, 3) for x in faces])
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 2] != f[:, 0])]
    return pts[:, 1:k].reshape(-1, 3), f
