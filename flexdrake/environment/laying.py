"""Pipes and tanks laid on their fitted cylinders (the cylinder stage's step 4,
:mod:`flexdrake.environment.cylinders`), kept where no scanner ray crosses them.

Each cylinder is laid whole between the ends of its run (:func:`tube_faces`: exact along
it, its lines are straight; ``SAG_M`` round it). A face crossed by a scanner ray before its
last ``margin_m`` is dropped, unless the ray's return lies on the same cylinder (within
``ON_TOL_M``: one of the grazing returns from that very pipe or tank, whose noise puts it a
few mm inside the fitted surface, that is, tens of mm along the ray at 85 degrees); a ray
that crossed is cast again on the faces left (``RAY_ROUNDS``: the far side). A face farther
than ``reach_m`` from every point and vertex is dropped (the shadow stage's bound on what it
closes).
"""

from __future__ import annotations

import time

import numpy as np

from flexdrake.environment import cylinders as cyl
from flexdrake.environment.cylinders import ALONG_M
from flexdrake.environment.planes import plane_axes
from flexdrake.environment.tanks import tank_tubes

#: A ray whose return lies within this of a filling's cylinder does not cross it, metres.
ON_TOL_M = 0.01
#: Rounds of casting the rays that crossed a laid pipe's face again on the faces left.
RAY_ROUNDS = 3
#: The chord of a side of a laid pipe lies within this of its circle, metres.
SAG_M = 0.0005


def tube_faces(axis, centre, radius, t0, t1, first):
    """The faces of a cylinder between ``t0`` and ``t1`` along its axis (metres from
    ``centre``): (vertices (q, 3), faces (g, 3) numbered from ``first``, outward), with
    ``ALONG_M`` between rings and enough sides that a side's chord lies within ``SAG_M``
    of the circle."""
    sides = int(np.ceil(np.pi / np.arccos(max(1.0 - SAG_M / radius, -1.0))))
    sides = max(sides, 12)
    rings = max(int(np.ceil((t1 - t0) / ALONG_M)), 1) + 1
    e1, e2 = plane_axes(axis)
    ang = np.arange(sides) * 2 * np.pi / sides
    circ = radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)
    ts = np.linspace(t0, t1, rings)
    v = (centre + ts[:, None, None] * axis + circ[None]).reshape(-1, 3)
    i = np.arange(rings - 1)[:, None] * sides
    j = np.arange(sides)[None, :]
    a = i + j
    b = i + (j + 1) % sides
    c = a + sides
    d = b + sides
    # e1 x e2 = axis: going round (a -> b) then along (a -> c) faces outward.
    f = np.concatenate(
        [np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)]
    )
    return v, f + first


def lay_tubes(vertices, tubes, origins, ends, margin_m, tree, reach_m):
    """The faces of ``tubes`` ((axis, centre, radius, t0, t1) each) that no ray crosses
    (module docstring).

    Parameters
    ----------
    vertices : (n, 3) float, metres: the mesh's (the new ones are numbered after them)
    origins, ends : (r, 3) float, metres: the scanner rays (station, return)
    margin_m : the last stretch of a ray (next to its return) that may cross a face
    tree : scipy cKDTree of the points and vertices the reach is measured from
    reach_m : no face farther than this from them, metres

    Returns
    -------
    new_vertices : (q, 3) float, metres, numbered after ``vertices``
    new_faces : (g, 3) int64
    owner : (g,) int, the tube of each new face
    """
    from flexdrake.environment.crossing import cast_before_ends
    from flexdrake.environment.quality import _scene

    nv = len(vertices)
    new_v, new_f, owner = [], [], []
    count = nv
    for k, (axis, centre, radius, t0, t1) in enumerate(tubes):
        v, f = tube_faces(axis, centre, radius, t0, t1, count)
        new_v.append(v)
        new_f.append(f)
        owner.append(np.full(len(f), k))
        count += len(v)
    allv = np.concatenate([vertices, *new_v])
    f = np.concatenate(new_f)
    owner = np.concatenate(owner)
    # The rays: a face crossed before a ray's last margin_m is dropped, unless the ray's
    # return lies on that face's cylinder (a grazing return from the pipe itself). A ray
    # that crossed a face is cast again on the faces left (it crosses the far side too).
    bad = np.zeros(len(f), dtype=bool)
    ax_all = np.array([c[0] for c in tubes])
    ce_all = np.array([c[1] for c in tubes])
    ra_all = np.array([c[2] for c in tubes])
    o, e = origins, ends
    for _ in range(RAY_ROUNDS):
        live = np.flatnonzero(~bad)
        if len(o) == 0 or len(live) == 0:
            break
        _, _, pid, sel = cast_before_ends(_scene(allv, f[live]), o, e, margin_m)
        if len(sel) == 0:
            break
        hit = live[pid[sel]]
        k = owner[hit]
        q = e[sel] - ce_all[k]
        q -= np.einsum("ij,ij->i", q, ax_all[k])[:, None] * ax_all[k]
        on = np.abs(np.linalg.norm(q, axis=1) - ra_all[k]) <= ON_TOL_M
        bad[hit[~on]] = True
        o, e = o[sel[~on]], e[sel[~on]]
    far = tree.query(allv[f].mean(axis=1), distance_upper_bound=reach_m)[0] > reach_m
    keep_f = ~bad & ~far
    f, owner = f[keep_f], owner[keep_f]
    # Only the new vertices the kept faces use, renumbered after ``vertices``.
    extra = allv[nv:]
    keep = np.zeros(len(extra), dtype=bool)
    keep[f.ravel() - nv] = True
    remap = np.full(len(extra), -1, dtype=np.int64)
    remap[keep] = nv + np.arange(keep.sum())
    return extra[keep], remap[f - nv], owner


def cylinder_fillings(vertices, faces, origins, ends, margin_m, stats, n_scan=None, reach_m=np.inf):
    """Lay the pipes and tanks round the holes of a mesh on their fitted cylinders (the steps:
    :mod:`flexdrake.environment.cylinders`).

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (f, 3) int, consistently oriented (normals outward, to the scanners)
    origins, ends : (r, 3) float, metres: the scanner rays (station, return)
    margin_m : the last stretch of a ray (next to its return) that may cross a filling
    stats : dict, updated with ``cylinder_seeds`` (loops fitted with a cylinder),
        ``cylinder_tubes`` (pipes and tanks laid), ``cylinder_faces`` (their faces kept),
        ``tank_seeds``, ``tank_tubes``, ``tank_faces`` (the tanks', of those) and ``tank_s``
        (the seconds spent finding the tanks)
    n_scan : the first ``n_scan`` vertices are the scan's points (the others made by the
        fillings before); None: all
    reach_m : no face laid farther than this from every vertex and point, metres (half the
        shadow stage's bound on the width of what it closes)

    Returns
    -------
    new_vertices : (q, 3) float, metres, numbered after ``vertices``
    new_faces : (g, 3) int64, to be appended to ``faces``
    """
    from scipy.spatial import cKDTree

    from flexdrake.environment.arcs import vertex_normals
    from flexdrake.environment.fill import boundary_edges, boundary_loops
    from flexdrake.environment.shadow import simple_loops

    faces = np.asarray(faces, dtype=np.int64)
    stats.update({"cylinder_seeds": 0, "cylinder_tubes": 0, "cylinder_faces": 0, "tank_faces": 0})
    stats.update({"tank_seeds": 0, "tank_tubes": 0, "tank_s": 0.0})
    none = np.empty((0, 3)), np.empty((0, 3), dtype=np.int64)
    if len(faces) == 0 or len(origins) == 0:
        return none
    nv = len(vertices)
    n_scan = nv if n_scan is None else n_scan
    loops, _ = boundary_loops(boundary_edges(faces), cyl.MAX_LOOP_EDGES)
    loops = [s for lp in loops for s in simple_loops(lp) if len(s) >= 3]
    loops = [lp for lp in loops if np.linalg.norm(np.ptp(vertices[lp], axis=0)) <= cyl.LOOP_MAX_M]
    if not loops:
        return none
    vf = cyl._rings(faces, nv)
    # The faces' normals at the vertices (on a thin pipe sampled sparsely, a point's own
    # normal from its 50 neighbours is that of a wide patch of it).
    vn = vertex_normals(vertices, faces)
    # The evidence along a pipe: the mesh's vertices and the scan's points no face uses (a
    # pipe's stretch sampled too sparsely to triangulate; no normal of the faces there).
    used = np.zeros(nv, dtype=bool)
    used[faces.ravel()] = True
    used[:n_scan] = True
    mesh_ids = np.flatnonzero(used)
    tree = cKDTree(vertices[mesh_ids])
    ev = cyl.Evidence(
        vertices, vn, faces, vf, mesh_ids, vertices[mesh_ids], vn[mesh_ids], tree, mesh_ids < n_scan
    )
    tubes = []  # (axis, centre, radius, t0, t1)
    claimed = np.zeros(nv, dtype=bool)
    # The longest loops first (the most of a pipe round them).
    loops.sort(key=len, reverse=True)
    for lp in loops:
        if claimed[lp].all() or any(cyl._on_tube(tb, vertices[lp]) for tb in tubes):
            continue
        n_lp = vn[lp]
        if np.linalg.norm(n_lp.mean(axis=0)) > cyl.LOOP_FLAT_COS:
            continue  # its own normals all alike: a hole in a flat face
        fit = cyl._fit_loop(vertices, vn, faces, vf, lp)
        if fit is None:
            continue
        stats["cylinder_seeds"] += 1
        if stats["cylinder_seeds"] > cyl.MAX_SEEDS:
            break  # the time bound (the longest loops, round most of a pipe, came first)
        got = cyl.follow(ev, lp, fit, cyl._holds, (cyl.R_MIN_M, cyl.R_MAX_M))
        if got is None:
            claimed[lp] = True  # not tried again from the loops it covers
            continue
        axis, centre, radius, run = got
        t = (vertices[run] - centre) @ axis
        t0, t1 = float(t.min()), float(t.max())
        claimed[run] = True
        # The same pipe from another seed: skip.
        if any(cyl._same(tb, axis, centre, radius, t0, t1) for tb in tubes):
            continue
        tubes.append((axis, centre, radius, t0, t1))
    # Then the tanks (wider cylinders; tanks.py), laid with the pipes.
    tk = time.perf_counter()
    n_pipes = len(tubes)
    tubes += tank_tubes(ev, loops, tubes, stats)
    stats["tank_s"] = time.perf_counter() - tk
    if not tubes:
        return none
    new_v, new_f, owner = lay_tubes(vertices, tubes, origins, ends, margin_m, tree, reach_m)
    stats["cylinder_tubes"] = len(tubes)
    stats["cylinder_faces"] = len(new_f)
    stats["tank_faces"] = int((owner >= n_pipes).sum())
    return new_v, new_f
