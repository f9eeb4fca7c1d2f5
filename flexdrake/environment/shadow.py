"""The shadow stage of the ``paper`` mesher: holes of the mesh that lie where no scanner ray
went are closed, when they are no wider than ``MeshConfig.shadow_max_m``.

A scan leaves holes that are not openings: the shadow a pipe casts on the wall behind it (a
long, narrow strip), a grazing strip along a crease, the back of a pipe that faces away from
every station (the triangulation then holds an open half-tube). Each is a boundary loop of
the mesh whose filling lies in space that no scanner ray crossed: the scan says nothing
against a surface there. A real opening (a doorway) is seen through: rays from a station
pass it to the returns beyond, and its filling would be crossed.

For each boundary loop (edges with one face; a loop that touches itself is cut into simple
loops at the repeated vertex):

1. the loop is ear-clipped (mapbox_earcut) in the plane of its Newell normal, or, when it
   folds there, its two sides (cut at the ends of its long axis) are zipped;
2. its *width* is the diameter of the widest disc that fits in it: at most its extent
   across its long axis (principal axes of its vertices); where that is over the bound,
   twice the largest distance from the filling (face centroids, edge midpoints) to the loop.
   A long, narrow strip is narrow whatever its perimeter. Loops wider than ``max_width_m``
   stay open;
3. this flat filling is kept when no scanner ray (station to its return, the last
   ``margin_m`` next to the return excluded) crosses any of its faces, a crossing within
   ``min(margin_m, width / 4)`` of the mesh around the hole excepted (a ray grazing the rim
   where the surface was last seen says nothing about the hole; one through the middle
   of a narrow slot does);
4. a loop that runs round the faces' normal the way they do is the rim of a patch, not a
   hole: it is closed only when the surface turns round across it (the normals on its two
   sides differ by more than 90 degrees: the open back of a pipe), not at the edge of a
   strip of wall scanned alone;
5. a strip (at least ``ELONGATION`` times as long as wide, and wider than
   ``CURVED_MIN_WIDTH`` segments) also gets a curved filling that goes on with the surface
   around it: its sides are zipped, each diagonal across becomes a circular arc whose end
   tangents are those of the circles through the far end, the near end and a point of the
   surface two edges inside the rim (:func:`circle_tangents`; exact on a pipe), and ladders
   of faces join the arcs. Diagonals slantwise to the strip stay straight, the arcs' turns
   are a running median along it, and no arc bulges more than ``BULGE_MAX`` chords. Its
   faces are kept one by one where no scanner ray crosses them (as in 3).
   In front of the flat chord (inside a pipe, up to a radius behind its unseen back), the
   arcs stop the rays at the back itself.

6. a *flat* loop (every vertex within ``FLAT_TOL_M`` of one plane) wider than
   ``max_width_m`` is closed, flat, up to ``flat_max_m`` across its long axis when no ray
   crosses any face of its filling (the floor of a station's blind cone that no other
   station sees, the side of a box that faces away from every station); a doorway seen
   through stays open;
7. a loop that is not flat, wider than ``max_width_m`` but at most ``bent_max_m`` (1 m;
   the widest disc in its zipped or ear-clipped filling), is closed by that filling under
   the same ray and rim tests: the corner behind a pipe along a wall's top, which no ray
   reached;
8. the open back of a tube (a rim as in 4, or a loop whose normals face away from its other
   side: a pipe seen over more than half of it, whose loop runs as a hole's) is no opening:
   when a ray crosses its flat filling, its curved filling (5) is still kept face by face
   where no ray crosses it. A tube's back wider than ``max_width_m`` (up to
   ``bent_max_m``: a pipe wider than 25 cm, or its back joined with the hole where it meets
   a wall) gets a curved filling too. Both keep only the faces between two curved arcs (a
   straight diagonal would join two surfaces through free space);
9. in the loops left open (too wide, too bent, crossed), the backs of tubes are cut out as
   strips of their own (:mod:`flexdrake.environment.tubes`: two runs of the loop whose
   vertices face each other away across the hole) and closed by their curved filling, face
   by face where no ray crosses it (stats ``shadow_tube_strips``, ``shadow_strip_faces``);
10. in the loops still open (joining several surfaces across free space), the runs that lie
   on one plane, with their surface in it (a wall, the ceiling, the floor, a box's side),
   get a patch on that plane only (:mod:`flexdrake.environment.planes`): the grid cells
   inside the runs' hull and inside the hole, never across the free space between
   surfaces. A patch whose cells rays cross (more than ``PATCH_CROSSED`` of them) is
   dropped whole: a doorway seen through stays open (stats ``shadow_plane_patches``,
   ``shadow_plane_closed``, ``shadow_plane_faces``).

Measured on the virtual test field (10**6 points, ``benchmarks/mesh.py``), the stage lifts
the rays from inside stopped from 98.7 to 99.55 %, with phantom hits 0.29 -> 0.34 % and the
doorway rays passing 99.98 %.
"""

from __future__ import annotations

import functools

import numpy as np

from flexdrake.environment import planes, tubes
from flexdrake.environment.arcs import (  # noqa: F401 (arcs' names, as before)
    ARC_AGREE_DEG,
    ARC_SMOOTH,
    BULGE_MAX,
    OBLIQUE_COS,
    SMOOTH,
    arc_curves,
    circle_tangents,
    curved_filling,
    inner_points,
    into_hole,
    principal_axes,
    vertex_normals,
    zip_faces,
    zip_sides,
)
from flexdrake.environment.crossing import (  # noqa: F401 (crossing's names, as before)
    aside,
    cast_before_ends,
    crossed,
)
from flexdrake.environment.fill import _earclip, boundary_edges, boundary_loops
from flexdrake.environment.quality import _scene

#: The last stretch of a ray before its return that does not count as crossing a face
#: (the return's noise), metres: the shadow stage's default and the sparse faces'.
RAY_MARGIN_M = 0.02

#: Only strips (at least this many times as long as wide) get a curved filling.
ELONGATION = 3.0
#: Holes narrower than this many times ``edge_m`` stay flat (their bulge would be small).
CURVED_MIN_WIDTH = 2.0
#: Loops with more edges are never closed (a room's outer rim has thousands).
MAX_LOOP_EDGES = 4000
#: A loop is flat when every vertex lies within this of its least-squares plane, metres
#: (the 10 mm within which a surface counts as covered).
FLAT_TOL_M = 0.01
#: Loops that are not flat are closed up to this wide (the widest disc in them), metres,
#: when no ray crosses them (and never wider than ``flat_max_m``).
BENT_MAX_M = 1.0
#: A loop whose rim normals face away from its other side by more than this (degrees past
#: square; :func:`_facing_away`) is the open back of a tube.
TUBE_AWAY_DEG = 15.0


def _segment_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(m,) distance from each of ``points`` (m, 3) to the nearest segment a_i b_i (k, 3)."""
    ab = b - a
    best = np.full(len(points), np.inf)
    step = max(1, 2_000_000 // max(len(a), 1))
    for s in range(0, len(points), step):
        p = points[s : s + step, None, :]
        t = np.einsum("mkj,kj->mk", p - a[None], ab) / np.maximum(
            np.einsum("kj,kj->k", ab, ab), 1e-24
        )
        q = a[None] + np.clip(t, 0.0, 1.0)[..., None] * ab[None]
        best[s : s + step] = np.sqrt(((p - q) ** 2).sum(axis=2)).min(axis=1)
    return best


def loop_width(vertices: np.ndarray, loop: np.ndarray, tri: np.ndarray) -> float:
    """Twice the largest distance from the filling ``tri`` (k, 3) of ``loop`` to the loop:
    the diameter of the widest disc in the hole, metres."""
    p = vertices
    probes = [p[tri].mean(axis=1)]
    for i, j in ((0, 1), (1, 2), (2, 0)):
        probes.append(0.5 * (p[tri[:, i]] + p[tri[:, j]]))
    a = p[loop]
    b = p[np.roll(loop, -1)]
    return 2.0 * float(_segment_distance(np.concatenate(probes), a, b).max(initial=0.0))


def close_shadows(
    vertices: np.ndarray,
    faces: np.ndarray,
    origins: np.ndarray,
    ends: np.ndarray,
    max_width_m: float,
    edge_m: float,
    margin_m: float = RAY_MARGIN_M,
    normals: np.ndarray | None = None,
    curved: bool = True,
    flat_max_m: float = 0.0,
    bent_max_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Close the boundary loops of a mesh that lie in the scan's shadow (module docstring).

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (f, 3) int, consistently oriented
    origins, ends : (r, 3) float, metres: the scanner rays (station, return)
    max_width_m : widest hole closed (diameter of the widest disc in it), metres; 0: none
    edge_m : about the length of a segment of the curved filling, metres
    margin_m : the last stretch of a ray (next to its return) that may touch a filling
    normals : (n, 3) unit vertex normals; None: from the faces
    curved : add the curved fillings of the strips (step 5 of the module docstring)
    flat_max_m : flat loops (every vertex within ``FLAT_TOL_M`` of their plane) are closed
        up to this extent across their long axis, metres, when wider than ``max_width_m``
        (flat, not curved; same ray and rim tests)
    bent_max_m : loops that are not flat are closed up to this wide (the widest disc in
        their zipped or ear-clipped filling), metres, when wider than ``max_width_m``,
        never wider than ``flat_max_m`` (flat fillings; same ray and rim tests); None:
        ``BENT_MAX_M``

    Returns
    -------
    new_vertices : (q, 3) float, metres, numbered after ``vertices``
    new_faces : (g, 3) int64, to be appended to ``faces``
    stats : ``shadow_loops`` (closed loops found), ``shadow_narrow`` (of them no wider than
        ``max_width_m``), ``shadow_closed``, ``shadow_crossed`` (left: a ray crosses them),
        ``shadow_rims`` (left: the rim of a patch that is not a tube),
        ``shadow_curved_faces`` (faces of the curved fillings kept), ``shadow_faces``,
        ``shadow_width_max_m`` (the widest closed within ``max_width_m``; its extent across
        when that is within the bound), ``shadow_flat_wide`` (flat loops wider than
        ``max_width_m`` closed), ``shadow_flat_width_max_m`` (the widest of them, its
        extent across) and ``shadow_bent_wide`` (loops not flat, wider than
        ``max_width_m`` and at most ``bent_max_m``, closed), ``shadow_tubes_crossed``
        (tube backs within ``max_width_m`` whose flat filling a ray crosses, closed by
        their curved filling but for the faces crossed), ``shadow_tube_strips`` and
        ``shadow_strip_faces`` (step 9)
    """
    faces = np.asarray(faces, dtype=np.int64)
    bent_max_m = BENT_MAX_M if bent_max_m is None else bent_max_m
    stats = {
        "shadow_loops": 0,
        "shadow_narrow": 0,
        "shadow_closed": 0,
        "shadow_crossed": 0,
        "shadow_rims": 0,
        "shadow_curved_faces": 0,
        "shadow_faces": 0,
        "shadow_width_max_m": 0.0,
        "shadow_flat_wide": 0,
        "shadow_flat_width_max_m": 0.0,
        "shadow_bent_wide": 0,
        "shadow_tubes_crossed": 0,
        "shadow_tube_strips": 0,
        "shadow_strip_faces": 0,
        "shadow_plane_patches": 0,
        "shadow_plane_closed": 0,
        "shadow_plane_faces": 0,
        "shadow_plane_corners": 0,
    }
    empty = np.empty((0, 3), dtype=np.int64)
    if max_width_m <= 0 or len(faces) == 0 or len(origins) == 0:
        return np.empty((0, 3)), empty, stats
    nv = len(vertices)
    edges = boundary_edges(faces)
    loops, _ = boundary_loops(edges, MAX_LOOP_EDGES)
    loops = [s for lp in loops for s in simple_loops(lp)]
    stats["shadow_loops"] = len(loops)
    flat, widths, kept, wide, bent, pos = [], [], [], [], [], []
    # Each loop's vertices about their mean, and their principal axes (all at once).
    centred = [vertices[lp] - vertices[lp].mean(axis=0) if len(lp) > 3 else None for lp in loops]
    many = [i for i, q in enumerate(centred) if q is not None]
    principal = dict(zip(many, principal_axes([centred[i] for i in many]), strict=True))
    for li, lp in enumerate(loops):
        if len(lp) == 3:
            tri = lp[None, [0, 2, 1]]  # against the loop
            w = 0.0
        else:
            q = centred[li]
            axes = principal[li]
            # The hole's extent across its long axis bounds the widest disc in it.
            across = float(np.ptp(q @ axes[1]))
            # A flat loop wider than the bound (the unseen floor of a blind cone, the side
            # of a cabinet no station faces) up to flat_max_m.
            wide_flat = (
                across > max_width_m
                and across <= flat_max_m
                and float(np.abs(q @ axes[2]).max()) <= FLAT_TOL_M
            )
            if across > 4.0 * max_width_m and not wide_flat:
                continue
            tri = _earclip(vertices, lp)
            if tri is None:
                # A loop that folds in its plane (or is not planar): zip its two sides
                # (a flat one's zipped faces stay in its plane, within FLAT_TOL_M).
                tri = zip_faces(vertices, lp, axes[0])
                if len(tri) == 0:
                    continue
            if wide_flat:
                flat.append(tri)
                widths.append(across)
                kept.append(lp)
                pos.append(li)
                wide.append(True)
                bent.append(False)
                continue
            w = across if across <= max_width_m else loop_width(vertices, lp, tri)
            if max_width_m < w <= min(bent_max_m, flat_max_m):
                # Wider than the bound and bent: the corner behind a pipe along a wall's
                # top, seen by no ray; closed flat (by its zipped or ear-clipped sides).
                flat.append(tri)
                widths.append(w)
                kept.append(lp)
                pos.append(li)
                wide.append(True)
                bent.append(True)
                continue
        if w > max_width_m:
            continue
        wide.append(False)
        bent.append(False)
        flat.append(tri)
        widths.append(w)
        kept.append(lp)
        pos.append(li)
    stats["shadow_narrow"] = len(kept)
    if not kept:  # step 10 only
        open_ = [lp for lp in loops if len(lp) >= 2 * planes.MIN_RUN]
        pv, pf = _plane_fillings(
            vertices, faces, open_, origins, ends, margin_m, flat_max_m, edge_m, stats
        )(nv)
        stats["shadow_faces"] = len(pf)
        return pv, pf, stats

    # The flat fillings, each kept whole when no ray crosses it; then the curved ones, kept
    # face by face where no ray crosses them (in front of the flat one, which lies inside
    # a thin pipe, they stop the rays at its unseen back).
    f = np.concatenate(flat)
    owner = np.concatenate([np.full(len(x), k) for k, x in enumerate(flat)])
    ok = np.ones(len(kept), dtype=bool)
    # The faces around the loops: their rims (where a grazing ray says nothing) and normals.
    ring = faces[np.isin(faces, np.concatenate(kept)).any(axis=1)]
    rim_rcs = _scene(vertices, ring)
    # The rim's tolerance: the margin, at most a quarter of the hole's width (a ray through
    # the middle of a narrow slot counts).
    rim_m = np.minimum(margin_m, 0.25 * np.asarray(widths))
    # The rays cast on a thread of their own (Open3D lets go of the GIL) while the loops'
    # normals and the curved fillings' inner points are made (none depends on the rays).
    hit = aside(crossed, vertices, f, origins, ends, margin_m, rim_rcs, rim_m[owner])
    # The rim of a patch is a loop too, which runs round the faces' normal the way they do
    # (a hole runs the other way). The open back of a pipe is such a rim, and so is the edge
    # of a strip of wall scanned alone: the pipe's seen surface turns round across the
    # loop (its normals on the two sides differ by more than 90 degrees), the strip's does
    # not. Only the rims of such tubes are closed.
    if normals is None:
        normals = vertex_normals(vertices, ring)
    if curved:
        on_b = np.zeros(nv, dtype=bool)
        on_b[edges.ravel()] = True
        inner = inner_points(vertices, faces[np.isin(faces, np.unique(ring)).any(axis=1)], on_b)
    # All loops at once: Newell's vector and the mean unit normal of each.
    cat = np.concatenate(kept)
    lens = np.array([len(lp) for lp in kept])
    starts = np.r_[0, np.cumsum(lens)[:-1]]
    nxt = np.arange(len(cat)) + 1
    nxt[starts + lens - 1] = starts
    p = vertices[cat]
    newell = np.add.reduceat(np.cross(p, p[nxt]), starts, axis=0)
    mean_n = np.add.reduceat(normals[cat], starts, axis=0) / lens[:, None]
    rim_dir = np.einsum("ij,ij->i", newell, mean_n) > 0.0
    # A tube's sides face apart (their normals over 90 degrees apart: the mean normal is
    # shorter than cos 45 degrees); a flat patch's do not.
    apart = np.linalg.norm(mean_n, axis=1) < np.cos(np.pi / 4)
    away = _facing_away(vertices, normals, kept) < -np.sin(np.radians(TUBE_AWAY_DEG))
    ok[np.unique(owner[hit.result()])] = False
    stats["shadow_crossed"] = int((~ok).sum())
    rim = rim_dir & ~apart & ok
    stats["shadow_rims"] = int(rim.sum())
    ok &= ~rim
    # The open back of a tube: such a rim, or a loop whose normals on each side face away
    # from its other side (a pipe seen over more than half of it, whose loop runs as a
    # hole's; a convex edge), where a hole's in a wall or a patch's rim are square to it,
    # a crease's face towards it. It is no opening: a ray that crosses its flat filling
    # (past a pipe's end, along its silhouette) leaves its curved filling, face by face
    # where no ray crosses it (of its curved arcs only), not the whole back open.
    tube = (rim_dir & apart) | (away & ~rim_dir)
    partial = tube & ~ok & ~np.array(wide, dtype=bool)
    stats["shadow_tubes_crossed"] = int(partial.sum())
    parts = [f[ok[owner]]]
    stats["shadow_closed"] = int(ok.sum())
    big = np.array(wide, dtype=bool)
    stats["shadow_width_max_m"] = float(np.array(widths)[ok & ~big].max(initial=0.0))
    is_bent = np.array(bent, dtype=bool)
    stats["shadow_flat_wide"] = int((ok & big & ~is_bent).sum())
    stats["shadow_flat_width_max_m"] = float(np.array(widths)[ok & big & ~is_bent].max(initial=0.0))
    stats["shadow_bent_wide"] = int((ok & is_bent).sum())
    allv = vertices
    wide_tube = tube & big & is_bent
    curve = ((ok & ~big) | partial | wide_tube) if curved else np.zeros(len(kept), dtype=bool)
    # Step 10: the planar patches of the loops left open (planes.py), where no ray
    # crosses them; their rays go while the curved fillings are made.
    done = np.zeros(len(loops), dtype=bool)
    done[np.asarray(pos, dtype=np.int64)[ok | rim | curve]] = True
    open_ = [loops[i] for i in np.flatnonzero(~done) if len(loops[i]) >= 2 * planes.MIN_RUN]
    plane = _plane_fillings(
        vertices, faces, open_, origins, ends, margin_m, flat_max_m, edge_m, stats
    )
    if curved:
        new_v, bent, tol, count = [], [], [], nv
        for li, lp, w, closed, rm, wt, pt in zip(
            pos, kept, widths, curve, rim_m, wide_tube, partial, strict=True
        ):
            if not closed or len(lp) < 8 or w < CURVED_MIN_WIDTH * edge_m:
                continue
            axis = principal[li][0]
            length = np.ptp(centred[li] @ axis)
            if length < ELONGATION * w:
                continue
            v, fb = curved_filling(vertices, normals, lp, edge_m, count, inner, wt or pt, axis=axis)
            new_v.append(v)
            bent.append(fb)
            tol.append(np.full(len(fb), rm))
            count += len(v)
        # Step 9: the tubes' backs inside the loops left open (tubes.py).
        done = np.zeros(len(loops), dtype=bool)
        done[np.asarray(pos, dtype=np.int64)[ok | rim | curve]] = True
        open_ = [loops[i] for i in np.flatnonzero(~done) if len(loops[i]) >= 2 * tubes.MIN_RUN]
        strips = []
        if open_:
            ring2 = faces[np.isin(faces, np.concatenate(open_)).any(axis=1)]
            normals2 = vertex_normals(vertices, ring2)
            for lp in open_:
                strips += tubes.tube_strips(vertices, normals2, lp, bent_max_m, 2 * edge_m)
        stats["shadow_tube_strips"] = len(strips)
        nb = sum(len(x) for x in bent)
        if strips:
            ring2 = faces[np.isin(faces, np.concatenate([x[0] for x in strips])).any(axis=1)]
            ring2 = faces[np.isin(faces, np.unique(ring2)).any(axis=1)]
            normals2 = vertex_normals(vertices, ring2)
            inner2 = inner_points(vertices, ring2, on_b)
            for lp, one, two in strips:
                v, fb = curved_filling(
                    vertices, normals2, lp, edge_m, count, inner2, True, sides=(one, two)
                )
                new_v.append(v)
                bent.append(fb)
                tol.append(np.full(len(fb), margin_m))
                count += len(v)
        allv = np.concatenate([vertices, *new_v])
        fb = np.concatenate(bent) if bent else empty
        tol = np.concatenate(tol) if tol else np.empty(0)
        rim2 = _scene(vertices, ring2) if strips else None

        def curved_crossed(allv=allv, fb=fb, tol=tol, nb=nb, rim2=rim2):
            bad = crossed(allv, fb[:nb], origins, ends, margin_m, rim_rcs, tol[:nb])
            if rim2 is not None:
                bad = np.r_[bad, crossed(allv, fb[nb:], origins, ends, margin_m, rim2, tol[nb:])]
            return bad

        # Cast on a thread of their own while the planar patches are made (step 10).
        bad = aside(curved_crossed)
    pv, pf = plane(len(allv))
    if curved:
        bad = bad.result()
        stats["shadow_strip_faces"] = int((~bad[nb:]).sum())
        fb = fb[~bad]
        stats["shadow_curved_faces"] = len(fb)
        parts.append(fb)
    if len(pv):
        allv = np.concatenate([allv, pv])
        parts.append(pf)
    new = np.concatenate(parts)
    stats["shadow_faces"] = len(new)
    return allv[nv:], new, stats


#: The grid cell of the planar patches, in ``edge_m`` (at least ``PATCH_CELL_M``).
PATCH_CELL = 1.0
PATCH_CELL_M = 0.01


def patch_cell(edge_m: float) -> float:
    """The grid cell (m) of the planar patches, this stage's and the sparse faces'
    (:mod:`.sparse`), for points ``edge_m`` apart."""
    return max(PATCH_CELL * edge_m, PATCH_CELL_M)


#: A patch is kept when rays cross at most this fraction of its cells (those dropped); one
#: that goes on to a corner its runs do not reach, only when no ray crosses it.
PATCH_CROSSED = 0.05


def _plane_fillings(vertices, faces, loops, origins, ends, margin_m, max_m, edge_m, stats):
    """The planar patches of ``loops`` (step 10 of the module docstring), in two steps: this
    finds them and starts the rays on a thread of their own (Open3D lets go of the GIL: the
    caller goes on with its own work), and returns ``finish(first)``, which gives (new
    vertices (q, 3) metres, faces (g, 3) numbered from ``first``), a patch kept but for
    its crossed faces when rays cross at most ``PATCH_CROSSED`` of them (stats
    ``shadow_plane_patches``: found, ``shadow_plane_closed``: kept,
    ``shadow_plane_faces``)."""
    empty = np.empty((0, 3), dtype=np.int64)

    def none(first):
        return np.empty((0, 3)), empty

    if not loops or max_m <= 0:
        return none
    ring = faces[np.isin(faces, np.concatenate(loops)).any(axis=1)]
    normals = vertex_normals(vertices, ring)
    cell = patch_cell(edge_m)
    found = [pt for lp in loops for pt in planes.plane_patches(vertices, normals, lp, cell, max_m)]
    stats["shadow_plane_patches"] = len(found)
    if not found:
        return none
    # Each cell tested on its own (two faces), then the cells kept merged by rows. A patch
    # that goes on to a corner is kept when no ray crosses it, else its fallback (the runs'
    # own) by the rule of the others; the fallbacks are tested apart (a ray reports only
    # the first face it meets).
    rim_rcs = _scene(vertices, ring)
    cell_hit: dict = {}

    def test(tested):
        vs, fs, rims, count = [], [], [], len(vertices)
        for pt in tested:
            v, f = rectangles_of_cells(pt)
            vs.append(v)
            fs.append(f + count)
            rims.append(np.full(len(f), min(margin_m, 0.25 * pt.across_m)))
            count += len(v)
        allv = np.concatenate([vertices, *vs])
        f = np.concatenate(fs)
        hit = crossed(allv, f, origins, ends, margin_m, rim_rcs, np.concatenate(rims))
        at = 0
        for pt in tested:
            k = len(pt.cells)
            cell_hit[id(pt)] = hit[at : at + 2 * k].reshape(k, 2).any(axis=1)
            at += 2 * k

    cast = aside(test, found)
    return functools.partial(_plane_finish, found, test, cast, cell_hit, stats)


def _plane_finish(found, test, cast, cell_hit, stats, first):
    """The end of :func:`_plane_fillings` (``finish``), once the rays ``cast`` started there
    for the patches ``found`` (``cell_hit``: crossed cells by ``id`` of a patch; ``test``:
    the cast of more)."""
    empty = np.empty((0, 3), dtype=np.int64)
    # The runs' own patches of the corner patches, made while the rays go (needed only for
    # those that rays cross).
    own = {id(pt): pt.fallback() for pt in found if pt.corner and pt.fallback is not None}
    cast.result()
    back = {k: v for k, v in own.items() if cell_hit[k].any()}
    if any(b is not None for b in back.values()):
        test([b for b in back.values() if b is not None])
    out_v, out_f, count = [], [], first
    for pt in found:
        h = cell_hit[id(pt)]
        if pt.corner:
            if not h.any():
                stats["shadow_plane_corners"] += 1
            elif back.get(id(pt)) is None:
                continue
            else:
                pt = back[id(pt)]
                h = cell_hit[id(pt)]
        if h.mean() > PATCH_CROSSED:
            continue
        v, f = planes.cell_faces(pt, ~h)
        out_v.append(v)
        out_f.append(f + count)
        count += len(v)
        stats["shadow_plane_closed"] += 1
        stats["shadow_plane_faces"] += len(f)
    if not out_v:
        return np.empty((0, 3)), empty
    return np.concatenate(out_v), np.concatenate(out_f)


def rectangles_of_cells(pt) -> tuple[np.ndarray, np.ndarray]:
    """(vertices, faces) of each cell of the patch ``pt`` on its own (faces 2i, 2i + 1)."""
    return planes.rectangles(pt, pt.cells, pt.cells + 1)


def _facing_away(vertices, normals, loops) -> np.ndarray:
    """(k,) for each of ``loops``: the mean over its vertices of n . u, n the vertex's unit
    normal and u the unit direction to the loop's centroid across its long axis (the
    component along that axis removed): -cos(half the seen arc) on the open back of a pipe,
    about 0 round a hole in a flat wall or a flat patch, +cos 45 degrees along a concave
    crease."""
    out = np.zeros(len(loops))
    qs = [vertices[lp].mean(axis=0) - vertices[lp] for lp in loops]
    axes = principal_axes(qs)
    for i, lp in enumerate(loops):
        q = qs[i]
        axis = axes[i][0]
        q -= np.outer(q @ axis, axis)
        q /= np.maximum(np.linalg.norm(q, axis=1), 1e-12)[:, None]
        out[i] = float(np.einsum("ij,ij->i", normals[lp], q).mean())
    return out


def simple_loops(loop: np.ndarray) -> list[np.ndarray]:
    """A closed vertex loop (L,) that visits a vertex more than once (a pinch: two holes
    touching) cut into simple loops."""
    out, stack, pos = [], [], {}
    for v in loop.tolist():
        if v in pos:
            i = pos[v]
            sub = stack[i:]
            for w in sub[1:]:
                del pos[w]
            del stack[i + 1 :]
            if len(sub) >= 3:
                out.append(np.asarray(sub, dtype=np.int64))
        else:
            pos[v] = len(stack)
            stack.append(v)
    if len(stack) >= 3:
        out.append(np.asarray(stack, dtype=np.int64))
    return out
