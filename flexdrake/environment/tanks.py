"""Vessels and tanks (cylinders wider than a pipe) laid on their fitted cylinders, found by
the cylinder stage (:mod:`flexdrake.environment.cylinders`) after its pipes.

A tank 0.7-3 m across seen from stations round the room is sampled densely where it faces
one and in scan lines far apart on its flanks (75-85 degrees from every station): the
triangulation leaves slots open there, up and down it, and a ray from inside the room
passes through them. The pipes' seeds do not find it: beyond ``R_MAX_M`` their tolerance
(``FIT_TOL`` of the radius: 3 cm on a 0.6 m tank) holds a plane, and their checks assume
a pipe's shape: a run ``TUBE_MIN`` radii long (a tank is as wide as it is high), normals
spread ``SPREAD_DEG`` round the axis within three rings of faces of a loop, and the
surface just inside and just outside its whole run free (a tank's cap and the floor it
stands on meet its ends). The slot's loop itself is often one with the floor's or the
cap's holes round it (a loop of hundreds of edges round several surfaces).

:func:`tank_tubes` seeds from the same loops, longest first, each whole and, when it is
longer than ``PIECE_EDGES`` edges, cut into pieces of that many (the stretch of a joined
loop that runs along the tank), fitted as the pipes' are
(:func:`flexdrake.environment.cylinders._fit_loop` with ``wide``: the cylinder through
the vertices of ``RINGS`` rings of faces round it), kept when its radius is ``R_MAX_M`` ..
``R_WIDE_M``, it holds ``INLIERS`` of the vertices within the tolerance
(:func:`flexdrake.environment.cylinders.fit_tol`: the noise, or 1 % of the radius, a
shell's out-of-roundness) and all of the piece's within twice that (a rim seen at grazing
incidence), their arc round the axis bends away from its chord by over ``BEND``
tolerances (a plane's points could not lie within the tolerance of it: the evidence that
the surface is curved, whatever the radius) and their normals face away from the axis.
Then the pipes' run (:func:`flexdrake.environment.cylinders.follow` with ``wide``: a
stretch of ``ALONG_M`` covering under TUBE_ARC_DEG / 2 round it is a gap, and the surface
just inside and outside is counted ``ALONG_M`` in from the run's ends) and checks, with no
bound on the run's length but ``TUBE_MIN_M``: covered round it by ``TUBE_ARC_DEG`` without
a gap, normals facing away, held all along; its ends where it still covers TUBE_ARC_DEG /
2 (:func:`_ends`). At most ``MAX_FITS`` fits and ``MAX_SEEDS`` seeds grown. The cylinder
stage lays each tank whole between its ends and keeps its faces by the pipes' ray rules
(:mod:`flexdrake.environment.laying`: a face crossed by a scanner ray is dropped; the
reach bound); the caps are the other stages'.
"""

from __future__ import annotations

import numpy as np

from flexdrake.environment import cylinders as cyl
from flexdrake.environment.planes import plane_axes

#: The widest cylinder fitted, metres (radius).
R_WIDE_M = 1.5
#: The radii of the tanks, metres.
WIDE = (cyl.R_MAX_M, R_WIDE_M)
#: A loop longer than this many edges is tried in pieces of this many too.
PIECE_EDGES = 24
#: At most this many seeds are grown.
MAX_SEEDS = 6
#: At most this many loops or pieces are fitted (the time bound: 1-3 ms each).
MAX_FITS = 400


def _holds_wide(vertices, normals, run, axis, centre, radius, inside, shell) -> bool:
    """The pipes' checks (:func:`flexdrake.environment.cylinders._holds`) for a tank: its
    radius ``R_MAX_M`` .. ``R_WIDE_M`` and its run at least ``TUBE_MIN_M`` long (not
    ``TUBE_MIN`` radii)."""
    if not (cyl.R_MAX_M < radius <= R_WIDE_M):
        return False
    return cyl._holds(vertices, normals, run, axis, centre, radius, inside, shell, wide=True)


def _ends(d: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    """The ends of a tank's run (``d`` (m, 3): its vertices from the centre) along ``axis``:
    the farthest positions past which its vertices still cover TUBE_ARC_DEG / 2 round it
    in bins of ``ARC_BIN_DEG`` (a stray point past the rim of its cap does not move
    them)."""
    t = d @ axis
    e1, e2 = plane_axes(axis)
    nb = round(360.0 / cyl.ARC_BIN_DEG)
    b = np.floor(np.mod(np.arctan2(d @ e2, d @ e1), 2 * np.pi) / (2 * np.pi) * nb) % nb
    need = int(np.ceil(cyl.TUBE_ARC_DEG / 2 / cyl.ARC_BIN_DEG))
    ends = []
    for order in (np.argsort(t), np.argsort(-t)):
        first = np.unique(b[order], return_index=True)[1]  # each bin's first vertex
        k = np.sort(first)[min(need, len(first)) - 1]
        ends.append(float(t[order[k]]))
    return ends[0], ends[1]


def _pieces(lp: np.ndarray):
    """``lp`` whole, then (when longer than ``PIECE_EDGES``) cut into pieces of that many
    vertices."""
    yield lp
    if len(lp) > PIECE_EDGES:
        k = len(lp) // PIECE_EDGES
        yield from np.array_split(lp, k)


def tank_tubes(ev: cyl.Evidence, loops, tubes, stats) -> list:
    """The tanks round the holes (module docstring): (axis, centre, radius, t0, t1) each,
    not on any of ``tubes`` (the pipes laid); ``loops`` longest first. Updates ``stats``
    with ``tank_seeds`` and ``tank_tubes``."""
    found = []
    fits = 0
    stats.update({"tank_seeds": 0, "tank_tubes": 0})
    for lp in loops:
        if fits >= MAX_FITS or stats["tank_seeds"] >= MAX_SEEDS:
            break
        if np.linalg.norm(ev.vn[lp].mean(axis=0)) > cyl.LOOP_FLAT_COS:
            continue  # a hole in a flat face
        for piece in _pieces(lp):
            pv = ev.vertices[piece]
            if any(cyl._on_tube(tb, pv[:1], 2) and cyl._on_tube(tb, pv, 2) for tb in tubes + found):
                continue  # on a pipe or a tank laid (a rim within twice the tolerance, as a seed's)
            fits += 1
            fit = cyl._fit_loop(ev.vertices, ev.vn, ev.faces, ev.vf, piece, WIDE, wide=True)
            if fit is None:
                continue
            stats["tank_seeds"] += 1
            got = cyl.follow(ev, piece, fit, _holds_wide, WIDE, True)
            if got is not None:
                axis, centre, radius, run = got
                tube = (axis, centre, radius, *_ends(ev.vertices[run] - centre, axis))
                if not any(cyl._same(tb, *tube) for tb in found):
                    found.append(tube)
            if fits >= MAX_FITS or stats["tank_seeds"] >= MAX_SEEDS:
                break
    stats["tank_tubes"] = len(found)
    return found
