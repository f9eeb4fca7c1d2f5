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

import numpy as np

from flexdrake.environment.cylinders import ALONG_M
from flexdrake.environment.planes import plane_axes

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
