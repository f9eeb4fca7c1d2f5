"""Pipes laid on their fitted cylinders round the holes of the mesh (after the shadow and
sparse stages).

A pipe seen only from its sides (two stations facing it across the room, or one far along
it) is sampled densely where it faces a station and in scan lines far apart where it turns
away: the spacing round the pipe grows as 1 / cos(incidence), so at 60-90 degrees the points
lie 2-5 cm apart on a pipe a few centimetres wide (a 7 cm pipe 3 m from the nearest
station: 60 points per metre from each). The triangulation meshes the sides that look at a
station and leaves the grazing flanks in between open, cut up by the few faces it did make
there (islands of one to a few triangles, long chords across); a stretch too sparse to
triangulate has no face at all. The shadow stage's fillings do not take these: the holes
are crossed by the grazing rays to their own returns, their rims run round the islands the
way a patch's rim does, they join the wall's shadow behind the pipe, or their flat and
zipped fillings cut inside the pipe (a chord of a thin pipe lies up to a radius behind it).

The points say where the surface is: they lie on one cylinder.
:func:`flexdrake.environment.laying.cylinder_fillings`:

1. *seeds*: each boundary loop whose vertices' normals are not all alike (a hole in a flat
   face is none), longest first, with the vertices of ``RINGS`` rings of faces round it:
   the axis square to their normals (:func:`fit_cylinder`, their spread round it at least
   ``SPREAD_DEG``), the circle through them across it (:func:`fit_circle`), then robust
   Gauss-Newton on the distances to the surface (:func:`refine_cylinder`); kept when it
   holds ``INLIERS`` of the vertices within max(``FIT_TOL_M``, ``FIT_TOL`` r), every vertex
   of the loop, ``ARC_DEG`` round the axis, with a radius ``R_MIN_M`` .. ``R_MAX_M`` and
   normals facing away from the axis;
2. *runs*: the scan's points and the mesh's vertices on the cylinder (within the tolerance,
   facing away from its axis where the faces give a normal), near the seed first, then
   along the axis while the run grows, up to gaps of ``RUN_GAP_M`` (:func:`_grow`), the
   cylinder fitted again to each run;
3. *checks* (:func:`_holds`): no scan points inside it (a pipe is solid: a door jamb's end
   or a cylinder fitted askew has some), no faces going on past it just outside (``EDGE``:
   the two faces of a box's edge, rounded by the voxels, that a small cylinder touches),
   covered round it by ``TUBE_ARC_DEG`` without a gap of ``ARC_BIN_DEG``, normals facing
   away from its axis (median cosine ``TUBE_COS``), at least ``TUBE_MIN`` radii long and
   held all along (``DENSE``);
4. *the pipe*: the whole cylinder between the run's ends, ``ALONG_M`` between rings
   (:mod:`flexdrake.environment.laying`). Loops already on a laid pipe seed nothing more;
   at most ``MAX_SEEDS`` seeds are grown (the time bound);
5. *tanks*: then the cylinders wider than ``R_MAX_M`` (vessels, tanks), by their own seeds
   and checks (:mod:`flexdrake.environment.tanks`), laid with the pipes.

The rays decide, as for the other fillings (:func:`flexdrake.environment.laying.lay_tubes`):
a face crossed by a scanner ray before its last ``margin_m`` is dropped, unless the ray's
return lies on the same cylinder (a grazing return from that very pipe); a ray that crossed
is cast again on the faces left (the pipe's far side). A face farther than ``reach_m`` from
every point and vertex is dropped (the shadow stage's bound on what it closes). Where a
pipe ends in free space the rays past its end take the laid faces there; where it runs
into a wall they are behind the wall's face.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from flexdrake.environment.planes import plane_axes

#: Loops with more edges are not fitted (a room's outer rim).
MAX_LOOP_EDGES = 4000
#: Every vertex of the fit lies within this of the radius: max(FIT_TOL_M, FIT_TOL * r) on
#: a pipe, max(FIT_TOL_M, WIDE_TOL * r) on a wider cylinder (:func:`fit_tol`).
FIT_TOL_M = 0.006
FIT_TOL = 0.05
#: A vessel's shell is out of round by up to about 1 % of its radius.
WIDE_TOL = 0.01
#: The share of the vertices round a loop that the fit must hold.
INLIERS = 0.7
#: Rings of faces round a loop whose vertices the fit takes.
RINGS = 3
#: The vertices the circle holds cover at least this much of it round the axis, degrees.
ARC_DEG = 60.0
#: The vertices' normals lie within this of the radial direction, degrees.
NORMAL_DEG = 30.0
#: A tank's seed's vertices bend away from their chord by over this many tolerances
#: (:func:`_bends`).
BEND = 2.0
#: The normals spread round the axis by at least this (their second principal spread),
#: degrees: a plane's normals do not.
SPREAD_DEG = 25.0
#: The radii of the cylinders fitted, metres.
R_MIN_M = 0.01
R_MAX_M = 0.3
#: Vertices on a pipe's cylinder that leave a gap over this along it end its run, metres.
RUN_GAP_M = 0.25
#: A pipe's run is searched this far along its axis from the loop it was found by, metres.
RUN_MAX_M = 12.0
#: The median cosine between a pipe's vertices' normals and its radial directions.
TUBE_COS = 0.9
#: A pipe holds at most this many vertices inside it (over twice the tolerance in) per
#: vertex on it: a pipe is solid.
INSIDE = 0.05
#: A pipe has at most this many vertices just outside it, not facing away from its axis,
#: per vertex on it (:func:`_grow`).
EDGE = 0.1
#: Loops whose vertices' mean unit normal is longer than this (normals all within about
#: 5 degrees) are holes in flat faces, not fitted.
LOOP_FLAT_COS = 0.998
#: At most this many loops' cylinders are grown (each 10-30 ms), longest loops first.
MAX_SEEDS = 40
#: A seed's first run is searched this far along its axis either way, metres.
LOCAL_M = 0.3
#: Rounds of growing a pipe's run along it and fitting it again.
GROW_ROUNDS = 8
#: A pipe's run holds a vertex in at least this share of its stretches of ``ALONG_M``.
DENSE = 0.6
#: The bins round the axis of :func:`_arc`, degrees.
ARC_BIN_DEG = 15.0
#: A pipe's run covers at least this much round it, without a gap, degrees.
TUBE_ARC_DEG = 90.0
#: A pipe's run is at least max(TUBE_MIN_M, TUBE_MIN * radius) long, metres.
TUBE_MIN_M = 0.2
TUBE_MIN = 4.0
#: The rings of a laid pipe lie this far apart along it, metres.
ALONG_M = 0.05
#: Loops longer than this (the diagonal of their vertices' box) are not fitted, metres.
LOOP_MAX_M = 10.0


def fit_tol(radius: float) -> float:
    """The distance from a cylinder of ``radius`` (metres) within which its points lie:
    the noise (``FIT_TOL_M``) or ``FIT_TOL`` of a pipe's radius, ``WIDE_TOL`` of a wider
    one's (beyond ``R_MAX_M``: a vessel's shell, :mod:`flexdrake.environment.tanks`)."""
    return max(FIT_TOL_M, (FIT_TOL if radius <= R_MAX_M else WIDE_TOL) * radius)


def fit_cylinder(points: np.ndarray, normals: np.ndarray):
    """A cylinder through ``points`` (m, 3), metres, with outward unit ``normals`` (m, 3).

    Returns (axis (3,) unit, centre (3,) a point of the axis, radius m, spread) or None when
    the normals do not determine it: the axis is the eigenvector of the smallest eigenvalue
    of sum n n^T (square to the normals), the centre the least-squares meeting point of the
    normal lines in the plane across the axis; ``spread`` is the normals' second principal
    spread round the axis (sqrt of the middle eigenvalue's share, about the sine of half
    the angle they cover)."""
    n = normals
    m = n.T @ n
    w, e = np.linalg.eigh(m)
    if w.sum() <= 0:
        return None
    axis = e[:, 0]
    spread = float(np.sqrt(max(w[1], 0.0) / w.sum()))
    # Normals projected across the axis, then the normal lines' meeting point.
    nq = n - np.outer(n @ axis, axis)
    nn = np.linalg.norm(nq, axis=1)
    ok = nn > 0.5
    if ok.sum() < 3:
        return None
    nq = nq[ok] / nn[ok, None]
    p = points[ok]
    proj = np.eye(3)[None] - nq[:, :, None] * nq[:, None, :]  # (k, 3, 3)
    a = proj.sum(axis=0)  # along the axis: the points' mean
    b = np.einsum("kij,kj->i", proj, p)
    try:
        centre = np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        return None
    d = p - centre
    d -= np.outer(d @ axis, axis)
    radius = float(np.median(np.linalg.norm(d, axis=1)))
    return axis, centre, radius, spread


def _rings(faces: np.ndarray, n: int):
    """The faces of each vertex: (start (n + 1,), face ids) in CSR form, for ``faces`` (f, 3)
    of ``n`` vertices."""
    owner = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(faces.ravel(), kind="stable")
    start = np.r_[0, np.cumsum(np.bincount(faces.ravel(), minlength=n))]
    return start, owner[order]


def _ring(faces: np.ndarray, vf, ids: np.ndarray) -> np.ndarray:
    """The vertices (sorted, unique) of the faces round the vertices ``ids``."""
    start, fid = vf
    lo, hi = start[ids], start[ids + 1]
    cnt = hi - lo
    pos = np.repeat(lo - np.r_[0, np.cumsum(cnt)[:-1]], cnt) + np.arange(cnt.sum())
    return np.unique(faces[fid[pos]])


def fit_circle(xy: np.ndarray):
    """The least-squares (algebraic, Kasa) circle through ``xy`` (m, 2): (centre (2,),
    radius), or None when the points are collinear."""
    a = np.c_[2 * xy, np.ones(len(xy))]
    b = (xy**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    r2 = sol[2] + sol[0] ** 2 + sol[1] ** 2
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return sol[:2], float(np.sqrt(r2))


def refine_cylinder(points: np.ndarray, axis, centre, radius: float, rounds: int = 6):
    """The cylinder (axis (3,) unit, centre (3,), radius m) nearest to ``points`` (m, 3),
    metres, from a first guess: ``rounds`` of Gauss-Newton over the axis's tilt (2), the
    centre across it (2) and the radius, on the points' distances to the surface, each
    weighted down beyond the fit's tolerance (Huber's weights: robust to a few points off
    the pipe)."""
    tol = fit_tol(radius)
    a, c, r = np.asarray(axis, float), np.asarray(centre, float), float(radius)
    for _ in range(rounds):
        e1, e2 = plane_axes(a)
        d = points - c
        t = d @ a
        q = d - np.outer(t, a)
        rho = np.maximum(np.linalg.norm(q, axis=1), 1e-12)
        u1, u2 = (q @ e1) / rho, (q @ e2) / rho
        res = rho - r
        # d rho / d(tilt along e_k) = -t u.e_k; d rho / d(centre along e_k) = -u.e_k.
        jac = np.stack([-t * u1, -t * u2, -u1, -u2, -np.ones_like(t)], axis=1)
        w = np.sqrt(np.minimum(1.0, tol / np.maximum(np.abs(res), 1e-12)))
        x, *_ = np.linalg.lstsq(jac * w[:, None], -res * w, rcond=None)
        a = a + x[0] * e1 + x[1] * e2
        a /= np.linalg.norm(a)
        c = c + x[2] * e1 + x[3] * e2
        r = r + x[4]
        if np.abs(x[2:]).max() < 1e-5 and np.abs(x[:2]).max() < 1e-4:
            break
    return a, c, float(r)


def _span(q: np.ndarray, sel: np.ndarray) -> float:
    """The arc (radians) round the axis that the points ``q[sel]`` ((m, 2) across it, from
    it) cover: the circle less its widest gap between them."""
    ang = np.sort(np.arctan2(q[sel, 1], q[sel, 0]))
    return float(2 * np.pi - np.diff(np.r_[ang, ang[0] + 2 * np.pi]).max()) if len(ang) else 0.0


def _bends(q: np.ndarray, radius: float, sel: np.ndarray) -> bool:
    """Whether the arc of the points ``q[sel]`` round the circle of ``radius`` bends away
    from its chord by over ``BEND`` tolerances (a plane's points could not all lie within
    the tolerance of it)."""
    return radius * (1.0 - np.cos(min(_span(q, sel), np.pi) / 2)) > BEND * fit_tol(radius)


def _fit_loop(vertices, normals, faces, vf, lp, r_lim=(R_MIN_M, R_MAX_M), wide=False):
    """The cylinder of loop ``lp`` (vertex ids) fitted to its vertices and the rings of
    faces round it (``RINGS``), or None (module docstring): the axis square to the faces'
    normals, then the circle through the vertices across it (radius within ``r_lim``),
    fitted again to the vertices the first circle holds (within the tolerance), which must
    be at least ``INLIERS`` of them, hold every vertex of the loop, cover ``ARC_DEG`` round
    the axis and mostly face away from it. ``wide``: a tank's seed
    (:mod:`flexdrake.environment.tanks`): no bound on the normals' spread, the loop's
    vertices within twice the tolerance (a rim at grazing incidence), and the vertices'
    arc bent by over ``BEND`` tolerances (:func:`_bends`) rather than ``ARC_DEG`` long."""
    ring = lp
    for _ in range(RINGS):
        ring = _ring(faces, vf, ring)
    p, n = vertices[ring], normals[ring]
    use = np.linalg.norm(n, axis=1) > 0.5
    if use.sum() < 6:
        return None
    fit = fit_cylinder(p[use], n[use])
    if fit is None:
        return None
    axis, _, _, spread = fit
    if spread < np.sin(np.radians(SPREAD_DEG) / 2) and not wide:
        return None
    e1, e2 = plane_axes(axis)
    xy = np.stack([p @ e1, p @ e2], axis=1)
    circ = fit_circle(xy)
    if circ is None or not (r_lim[0] <= circ[1] <= r_lim[1]):
        return None
    first = np.abs(np.linalg.norm(xy - circ[0], axis=1) - circ[1]) <= 2 * fit_tol(circ[1])
    if first.mean() < 0.5 or (wide and not _bends(xy - circ[0], circ[1], first)):
        return None  # not near a cylinder about this axis (or as flat as a plane)
    axis, c3, radius = refine_cylinder(p, axis, circ[0][0] * e1 + circ[0][1] * e2, circ[1])
    if not (r_lim[0] <= radius <= r_lim[1]):
        return None
    e1, e2 = plane_axes(axis)
    tol = fit_tol(radius)
    q = np.stack([(p - c3) @ e1, (p - c3) @ e2], axis=1)
    rr = np.linalg.norm(q, axis=1)
    inl = np.abs(rr - radius) <= tol
    on_loop = np.isin(ring, lp)
    rim = np.abs(rr[on_loop] - radius) <= (2 if wide else 1) * tol
    if inl.sum() < INLIERS * len(ring) or not rim.all():
        return None
    if not (_bends(q, radius, inl) if wide else _span(q, inl) >= np.radians(ARC_DEG)):
        return None
    radial = np.c_[q, np.zeros(len(q))] / np.maximum(rr, 1e-12)[:, None]
    n2 = np.stack([n @ e1, n @ e2, n @ axis], axis=1)
    if np.median(np.einsum("ij,ij->i", radial[inl & use], n2[inl & use])) < 0.5:
        return None  # the inside of a curved wall (or normals too poor to say)
    centre = c3 - axis * float(axis @ c3) + axis * float(np.mean(p @ axis))
    return axis, centre, radius


def _grow(vertices, normals, tree, seed_t, axis, centre, radius, lo, hi, scanned=None, wide=False):
    """The run along the axis of the vertices on the cylinder (axis, centre, radius) that
    holds the axial position ``seed_t``: the vertices within the fit's tolerance of it
    (facing away from its axis where they have a normal), their positions along the axis
    split where they leave gaps over ``RUN_GAP_M``; searched between ``lo`` and ``hi``
    along the axis (metres from ``centre``). Returns (the run's vertex ids, how many
    vertices lie inside the cylinder along the run, more than twice the tolerance in, how
    many just outside it (one to three tolerances) not facing away from its axis; of
    those ``scanned`` (bool per vertex) where given). ``wide``: a tank's
    (:mod:`flexdrake.environment.tanks`): its stretches of ``ALONG_M`` holding vertices in
    fewer than TUBE_ARC_DEG / 2 of bins of ``ARC_BIN_DEG`` round it are gaps, and the
    counts are taken ``ALONG_M`` in from the run's ends."""
    tol = fit_tol(radius)
    step = max(radius, 0.02)
    ts = np.arange(lo, hi + step, step)
    q = centre + ts[:, None] * axis
    reach = float(np.hypot(radius + 3 * tol, 0.5 * step))
    found = tree.query_ball_point(q, reach)
    ids = np.unique(np.concatenate([np.asarray(f, dtype=np.int64) for f in found]))
    if len(ids) == 0:
        return ids, 0, 0
    d = vertices[ids] - centre
    t = d @ axis
    q = d - np.outer(t, axis)
    rr = np.linalg.norm(q, axis=1)
    # On it, and facing away from the axis where the faces give a normal (a wall the pipe
    # runs along touches the cylinder, square to it but along the one line).
    n = normals[ids]
    cos = np.einsum("ij,ij->i", q / np.maximum(rr, 1e-12)[:, None], n)
    facing = (cos >= np.cos(np.radians(NORMAL_DEG))) | (np.abs(n).sum(axis=1) == 0)
    on = (np.abs(rr - radius) <= tol) & facing
    if scanned is not None:
        on &= scanned[ids]  # the evidence: the scan's points, not the fillings' vertices
    inner = rr < radius - tol
    if scanned is not None:
        inner &= scanned[ids]  # the scan's own points (a filling may cut inside a pipe)
    t_in = t[inner]
    # Off it just outside, square to the way out: the faces of an edge going on past the
    # cylinder that touches them (a box's edge, rounded by the voxels), not a pipe's.
    shell = (rr > radius + tol) & (rr < radius + 3 * tol) & ~facing
    if scanned is not None:
        shell &= scanned[ids]
    t_sh = t[shell]
    ids, t = ids[on], t[on]
    if wide and len(ids):
        # A tank's seen side covers a wide arc at every height; the stray points of other
        # surfaces crossing its cylinder past its ends (a pipe above it, the ceiling) do not.
        nb = round(360.0 / ARC_BIN_DEG)
        e1, e2 = plane_axes(axis)
        b = np.floor(np.mod(np.arctan2(q[on] @ e2, q[on] @ e1), 2 * np.pi) / (2 * np.pi) * nb)
        s = np.floor((t - t.min()) / ALONG_M).astype(np.int64)
        cover = np.bincount(np.unique(s * nb + b.astype(np.int64) % nb) // nb)
        keep = cover[s] * ARC_BIN_DEG >= TUBE_ARC_DEG / 2
        ids, t = ids[keep], t[keep]
    if len(ids) == 0:
        return ids, 0, 0
    order = np.argsort(t)
    ids, t = ids[order], t[order]
    cut = np.flatnonzero(np.diff(t) > RUN_GAP_M)
    starts = np.r_[0, cut + 1]
    stops = np.r_[cut + 1, len(t)]
    k = np.searchsorted(t[starts], seed_t, side="right") - 1
    k = int(np.clip(k, 0, len(starts) - 1))
    t0, t1 = t[starts[k]], t[stops[k] - 1]
    if wide:
        t0, t1 = t0 + ALONG_M, t1 - ALONG_M  # a vessel's cap, the floor it stands on
    inside = int(((t_in >= t0) & (t_in <= t1)).sum())
    return ids[starts[k] : stops[k]], inside, int(((t_sh >= t0) & (t_sh <= t1)).sum())


def _arc(angles: np.ndarray) -> float:
    """The longest arc (radians) of consecutive bins of ``ARC_BIN_DEG`` round the axis that
    all hold some of ``angles`` (radians): a pipe's seen side is covered all along it; the
    two faces of a box's edge, which a small cylinder touches, leave the bend between
    them empty."""
    nb = round(360.0 / ARC_BIN_DEG)
    full = np.zeros(nb, dtype=bool)
    full[(np.mod(angles, 2 * np.pi) / (2 * np.pi) * nb).astype(np.int64) % nb] = True
    if full.all():
        return 2 * np.pi
    k = int(np.argmin(full))  # an empty bin: runs do not wrap past it
    run = best = 0
    for b in np.roll(full, -k):
        run = run + 1 if b else 0
        best = max(best, run)
    return best * 2 * np.pi / nb


def _holds(vertices, normals, run, axis, centre, radius, inside, shell, wide=False) -> bool:
    """Whether the run ``run`` (vertex ids, from :func:`_grow`, with its counts ``inside``
    and ``shell``) is a pipe's: radius within bounds, no surface inside it, no faces going
    on past it, covered round it by ``TUBE_ARC_DEG`` without a gap, normals facing away
    from its axis (median cosine ``TUBE_COS``), at least max(TUBE_MIN_M, TUBE_MIN * radius)
    long and holding a vertex in ``DENSE`` of its stretches of ``ALONG_M``. ``wide``: a
    tank's (:mod:`flexdrake.environment.tanks`), radius over ``R_MAX_M`` and at least
    ``TUBE_MIN_M`` long."""
    if not (R_MIN_M <= radius <= R_MAX_M) and not wide:
        return False
    if inside > INSIDE * len(run):
        return False  # surface inside it: not a pipe (a door jamb's end), or fitted askew
    if shell > EDGE * len(run):
        return False  # faces going on past it: an edge
    d = vertices[run] - centre
    t = d @ axis
    q = d - np.outer(t, axis)
    rr = np.linalg.norm(q, axis=1)
    e1, e2 = plane_axes(axis)
    if _arc(np.arctan2(q @ e2, q @ e1)) < np.radians(TUBE_ARC_DEG):
        return False
    n = normals[run]
    good = np.linalg.norm(n, axis=1) > 0.5
    cosr = np.einsum("ij,ij->i", q[good] / rr[good, None], n[good])
    if len(cosr) < 12 or np.median(cosr) < TUBE_COS:
        return False
    t0, t1 = float(t.min()), float(t.max())
    if t1 - t0 < max(TUBE_MIN_M, 0.0 if wide else TUBE_MIN * radius):
        return False
    bins = np.unique(((t - t0) / ALONG_M).astype(np.int64))
    return len(bins) >= DENSE * ((t1 - t0) / ALONG_M)


def _on_tube(tube, points: np.ndarray, slack: float = 1.0) -> bool:
    """Whether all ``points`` (m, 3) lie on ``tube`` (axis, centre, radius, t0, t1): within
    ``slack`` times the fit's tolerance of its surface, between its ends."""
    axis, centre, radius, t0, t1 = tube
    d = points - centre
    t = d @ axis
    rr = np.linalg.norm(d - np.outer(t, axis), axis=1)
    tol = slack * fit_tol(radius)
    return bool(((np.abs(rr - radius) <= tol) & (t >= t0 - tol) & (t <= t1 + tol)).all())


def _same(tube, axis, centre, radius, t0, t1) -> bool:
    """Whether ``tube`` (axis, centre, radius, t0, t1) is the pipe (axis, centre, radius)
    between ``t0`` and ``t1``: parallel, coaxial and as wide within a third of the radius,
    their runs overlapping."""
    a2, c2, r2, s0, s1 = tube
    dc = centre - c2
    off = np.linalg.norm(dc - (dc @ a2) * a2)
    if abs(a2 @ axis) < 0.99 or off > radius / 3 or abs(r2 - radius) > radius / 3:
        return False
    ends = ((c2 + s0 * a2) - centre) @ axis, ((c2 + s1 * a2) - centre) @ axis
    return t0 < max(ends) and t1 > min(ends)


class Evidence(NamedTuple):
    """What the fits and the runs of the cylinder stage
    (:func:`flexdrake.environment.laying.cylinder_fillings`) read: the mesh's
    ``vertices`` (n, 3), their faces' normals ``vn`` (n, 3), ``faces`` and their CSR rings
    ``vf`` (:func:`_rings`), and the vertices used as evidence along a cylinder: their ids
    ``mesh_ids``, positions ``vm``, normals ``nm``, kd-tree ``tree`` and whether each is a
    scan point (``scanned``)."""

    vertices: np.ndarray
    vn: np.ndarray
    faces: np.ndarray
    vf: tuple
    mesh_ids: np.ndarray
    vm: np.ndarray
    nm: np.ndarray
    tree: object
    scanned: np.ndarray


def follow(ev: Evidence, lp, fit, holds, r_lim, wide=False):
    """The run of the cylinder ``fit`` (axis, centre, radius) of loop ``lp``: grown along
    its axis and fitted again (the stage's step 2), its radius within
    ``r_lim`` (lo, hi) and checked by ``holds`` (:func:`_holds`' arguments; ``wide``: a
    tank's run, :func:`_grow`). Returns
    (axis, centre, radius, run's vertex ids) or None."""
    vertices = ev.vertices
    axis, centre, radius = fit
    seed_t = float(np.mean((vertices[lp] - centre) @ axis))
    # First round near the seed, fitted again to it; the second round checked (a false fit
    # fails there, cheaply); then grown along the cylinder and fitted again to all of it (a
    # seed's axis, from a few faces, is a few degrees off; the run it finds, shorter) until
    # the run stops growing.
    lo, hi = seed_t - LOCAL_M, seed_t + LOCAL_M
    span = 0.0
    for rnd in range(GROW_ROUNDS + 1):
        run, inside, shell = _grow(
            ev.vm, ev.nm, ev.tree, seed_t, axis, centre, radius, lo, hi, ev.scanned, wide
        )
        run = ev.mesh_ids[run]
        t = (vertices[run] - centre) @ axis
        last = rnd == GROW_ROUNDS or (rnd > 1 and np.ptp(t) < span + ALONG_M)
        if rnd == 1 or len(run) < 12 or last:
            if len(run) < 12 or not holds(
                vertices, ev.vn, run, axis, centre, radius, inside, shell
            ):
                return None
        if last:
            return axis, centre, radius, run
        span = float(np.ptp(t))
        sub = run if len(run) <= 3000 else run[:: len(run) // 3000 + 1]
        axis, centre, radius = refine_cylinder(vertices[sub], axis, centre, radius)
        if not (r_lim[0] <= radius <= r_lim[1]):
            return None
        t = (vertices[run] - centre) @ axis
        seed_t = float(np.mean((vertices[lp] - centre) @ axis))
        if rnd == 0:
            lo, hi = seed_t - LOCAL_M, seed_t + LOCAL_M  # checked near the seed first
        else:
            lo, hi = max(t.min() - 1.0, -RUN_MAX_M), min(t.max() + 1.0, RUN_MAX_M)
