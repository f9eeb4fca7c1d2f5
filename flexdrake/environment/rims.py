"""The rims of shadows carried on to where the scanner's view was cut off (the last stage of
the ``paper`` mesher, for scans with the stations' poses).

Where a nearer object (a pipe in front of a wall, a cabinet before the partition) cuts a
station's view of a surface, the surface was seen up to the object's silhouette, but the
scan holds it only up to its last scan line before that: one line's spacing short (1-3 cm at
a few metres), and the voxels' centroids stop half a voxel shorter still. A ray that meets
the surface in that strip passes the mesh, though a station saw the spot. The strip is not a
hole a filling closes (it lies along the rim of a shadow, which may be too wide or too bent
to be closed; or there is no shadow beyond at all, only the far side of an edge).

:func:`rim_extensions`: each boundary edge of the mesh (a, b) is carried on in the plane of
its faces, outwards and square to its rim, by ``EXTEND`` times the rim's own edge length (at
most ``WIDTH_MAX_M``): a strip of two faces per edge, their new vertices shared along the
rim. A strip is kept only when the scan says the surface went on there:

1. *cut off*: from each station the line of sight to the strip's far edge meets the mesh
   first, at least ``OFF_M`` off the surface's plane on the station's side. An occluder
   stood between: the station could not have seen the surface beyond its last line, so
   missing returns there say nothing. Where instead a station's view of the far edge is
   clear, the surface would have returned there had it gone on (from its front; or from
   its back, for a station behind it that looks through a doorway): the rim is a real
   edge (a box's corner, a door jamb, the end of a wall), and the strip is not laid;
2. *not crossed*: no scanner ray crosses its faces before its last ``margin_m``.

Without the stations' poses (a PLY) nothing is carried on: which view was cut off is not
known.
"""

from __future__ import annotations

import numpy as np

from flexdrake.environment.arcs import vertex_normals
from flexdrake.environment.crossing import crossed
from flexdrake.environment.fill import boundary_edges
from flexdrake.environment.quality import _scene

#: The strip's width in the rim edges' lengths (the gap left is up to one scan line).
EXTEND = 1.0
#: The widest strip, metres.
WIDTH_MAX_M = 0.04
#: An occluder lies at least this far in front of the surface's plane, metres (more than the
#: scan's noise: a line of sight grazing the rim's own faces is not cut off).
OFF_M = 0.01
#: A strip's faces lie within this angle of its rim's normals (the rim flat across).
FLAT_DEG = 10.0
#: A rim vertex's scan normal and its faces' normal agree within this angle (else it is on
#: a bend: a pipe's flank, a corner).
AGREE_DEG = 20.0
#: At most this many distinct stations (a mobile scanner's trajectory is not tested).
MAX_STATIONS = 64


def stations_of(viewpoints: np.ndarray) -> np.ndarray:
    """(s, 3) float, metres: the distinct scanner positions among ``viewpoints`` (n, 3)
    (NaN rows unknown), to 1 mm."""
    vp = np.round(viewpoints[np.isfinite(viewpoints).all(axis=1)], 3)
    if len(vp) == 0:
        return np.zeros((0, 3))
    # The runs of one position first (a scan's points come together): the distinct rows of
    # 10^6 in 10 ms, where a unique over all of them takes 2 s.
    starts = np.r_[0, np.flatnonzero((vp[1:] != vp[:-1]).any(axis=1)) + 1]
    return np.unique(vp[starts], axis=0)


def rim_extensions(
    vertices: np.ndarray,
    faces: np.ndarray,
    stations: np.ndarray,
    origins: np.ndarray,
    ends: np.ndarray,
    margin_m: float,
    stats: dict,
    spacing: np.ndarray,
    default_spacing: float,
    point_normals: np.ndarray | None = None,
    scenes: list | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The strips along the mesh's rims that the stations' views say go on.

    vertices : (n, 3) float, metres; faces : (f, 3) int, the mesh so far
    stations : (s, 3) float, metres, the scanner positions
    origins, ends : (r, 3) float, metres, the scanner's rays (station to return)
    margin_m : float, metres, the last stretch of a ray that does not count as crossing
    spacing : (p,) float, metres, the scan's spacing at the first p vertices (its points);
        a strip is ``EXTEND`` times the spacing at its rim wide (at most ``WIDTH_MAX_M``)
    default_spacing : float, metres, the spacing at the vertices the fillings laid
    point_normals : (p, 3) float, unit: the scan's normals at its points (their local
        plane, steadier at a rim than the faces'); the faces' elsewhere
    scenes : :func:`occluder_scene` s whose faces together are ``faces`` (built ahead, on a
        thread of its own); None: one built here

    Returns (new vertices (k, 3) float, numbered from ``len(vertices)``; new faces (m, 3)
    int). Sets ``stats["rim_edges"]`` (boundary edges tried) and ``stats["rim_faces"]``.
    """
    empty = (np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    stats["rim_edges"] = 0
    stats["rim_faces"] = 0
    if len(faces) == 0 or len(stations) == 0 or len(stations) > MAX_STATIONS:
        return empty
    edges = boundary_edges(faces)
    if len(edges) == 0:
        return empty
    nv = len(vertices)
    # A rim vertex with one edge in and one out (not where two holes touch).
    deg_out = np.bincount(edges[:, 0], minlength=nv)
    deg_in = np.bincount(edges[:, 1], minlength=nv)
    simple = (deg_out == 1) & (deg_in == 1)
    edges = edges[simple[edges[:, 0]] & simple[edges[:, 1]]]
    if len(edges) == 0:
        return empty
    stats["rim_edges"] = len(edges)
    a, b = edges[:, 0], edges[:, 1]
    # The faces' normals at the rim's vertices, from their ring of faces only.
    on_rim = np.zeros(nv, dtype=bool)
    on_rim[edges.ravel()] = True
    normals = vertex_normals(vertices, faces[on_rim[faces].any(axis=1)])
    cos_flat = np.cos(np.radians(FLAT_DEG))
    if point_normals is not None and len(point_normals):
        # The scan's normal where it agrees with the faces' (a rim vertex whose two
        # normals disagree is on a bend, a pipe's flank or a corner: not carried on).
        k = min(len(point_normals), nv)
        pn = point_normals[:k]
        c = np.einsum("ij,ij->i", pn, normals[:k])
        agree = np.isfinite(c) & (np.abs(c) > np.cos(np.radians(AGREE_DEG)))
        simple[:k] &= agree
        normals[:k][agree] = np.sign(c[agree])[:, None] * pn[agree]
    n_e = normals[a] + normals[b]
    n_e /= np.maximum(np.linalg.norm(n_e, axis=1, keepdims=True), 1e-12)
    d = vertices[b] - vertices[a]
    # The faces lie to the left of a -> b seen from their normal: outwards is d x n.
    out = np.cross(d, n_e)
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    # Each rim vertex moves along the mean of its two edges' outward directions, in its
    # tangent plane, by EXTEND times the scan's spacing there.
    move = np.zeros((nv, 3))
    np.add.at(move, a, out)
    np.add.at(move, b, out)
    reach = np.full(nv, float(default_spacing))
    reach[: len(spacing)] = spacing
    rim = np.flatnonzero(simple & (np.abs(move).sum(axis=1) > 0))
    nr = normals[rim]
    m = move[rim] - np.einsum("ij,ij->i", move[rim], nr)[:, None] * nr
    norm = np.linalg.norm(m, axis=1)
    ok_v = norm > 1e-9
    m = m / np.maximum(norm, 1e-12)[:, None]
    width = np.minimum(EXTEND * reach[rim], WIDTH_MAX_M)
    new_p = vertices[rim] + width[:, None] * m
    local = np.full(nv, -1, dtype=np.int64)
    local[rim[ok_v]] = np.flatnonzero(ok_v)
    keep = (local[a] >= 0) & (local[b] >= 0)
    a, b, n_e = a[keep], b[keep], n_e[keep]
    a2, b2 = local[a], local[b]
    # Flat across: the two rim vertices' normals and the strip's two faces agree.
    flat = np.einsum("ij,ij->i", normals[a], normals[b]) > cos_flat
    for p0, p1, p2 in ((vertices[b], vertices[a], new_p[a2]), (vertices[b], new_p[a2], new_p[b2])):
        fn = np.cross(p1 - p0, p2 - p0)
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-12)
        flat &= np.einsum("ij,ij->i", fn, n_e) > cos_flat
    a, b, n_e, a2, b2 = a[flat], b[flat], n_e[flat], a2[flat], b2[flat]
    if len(a) == 0:
        return empty
    far = 0.5 * (new_p[a2] + new_p[b2])

    # 1. cut off: every station's line of sight to the strip meets something else first.
    if scenes is None:
        scenes = [occluder_scene(vertices, faces)]
    cut = _cut_off(scenes, stations, far, n_e)
    a, b, a2, b2 = a[cut], b[cut], a2[cut], b2[cut]
    if len(a) == 0:
        return empty
    # The strip's faces (new vertex i numbered nv + i), wound as the rim's face runs b -> a
    # across the edge.
    pts = np.concatenate([vertices, new_p])
    f = np.concatenate([np.c_[b, a, nv + a2], np.c_[b, nv + a2, nv + b2]])
    # 2. not crossed: a strip one of whose faces a ray crosses goes.
    hit = crossed(pts, f, origins, ends, margin_m)
    k = len(a)
    good = ~(hit[:k] | hit[k:])
    f = np.concatenate([f[:k][good], f[k:][good]])
    if len(f) == 0:
        return empty
    # Only the new vertices the kept faces use, numbered on from nv.
    used = np.unique(f[f >= nv])
    renum = np.arange(len(pts))
    renum[used] = nv + np.arange(len(used))
    stats["rim_faces"] = len(f)
    return pts[used], renum[f]


def occluder_scene(vertices: np.ndarray, faces: np.ndarray):
    """An Open3D RaycastingScene of ``faces`` (f, 3) int of ``vertices`` (n, 3) float, metres,
    its tree built (one ray cast: 0.7 s at 7.5 x 10^5 faces, which the mesher spends on a
    thread of its own while the pipes are laid)."""
    import open3d as o3d

    rcs = _scene(vertices, faces)
    rcs.cast_rays(o3d.core.Tensor(np.zeros((1, 6), np.float32)))
    return rcs


def _cut_off(scenes, stations, far, n_e) -> np.ndarray:
    """(e,) bool: from every station the line of sight to the far points ``far`` (e, 3)
    meets the mesh (the ``scenes`` together) first, ``OFF_M`` or more off the plane (normal
    ``n_e``) on the station's side: in front of it for a station in front, behind it for one
    behind (which would have seen a surface there from its back, through a doorway say)."""
    import open3d as o3d

    ok = np.ones(len(far), dtype=bool)
    for s in stations:
        v = far - s
        dist = np.linalg.norm(v, axis=1)
        side = np.sign(np.einsum("ij,ij->i", s - far, n_e))
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            break
        rays = np.empty((len(idx), 6), np.float32)
        rays[:, :3] = s
        rays[:, 3:] = v[idx] / np.maximum(dist[idx], 1e-12)[:, None]
        ray_t = o3d.core.Tensor(rays)
        t = np.min([sc.cast_rays(ray_t)["t_hit"].numpy() for sc in scenes], axis=0)
        t = t.astype(float)
        hit_p = s + np.minimum(t, dist[idx])[:, None] * rays[:, 3:].astype(float)
        off = side[idx] * np.einsum("ij,ij->i", hit_p - far[idx], n_e[idx])
        ok[idx] = (t < dist[idx]) & (off > OFF_M)
    return ok
