"""The shadow stage of the ``paper`` mesher: holes of the mesh that lie where no scanner ray
went are closed, when they are no wider than ``MeshConfig.shadow_max_m``.

A scan leaves holes that are not openings: the shadow a pipe casts on the wall behind it (a
long, narrow strip), a grazing strip along a crease, the open back of a thin pipe that faces
away from every station. Each is a boundary loop of the mesh whose filling lies in space that
no scanner ray crossed: the scan says nothing against a surface there. A real opening (a
doorway) is seen through: rays from a station pass it to the returns beyond.

For each boundary loop (edges with one face; a loop that touches itself is cut into simple
loops at the repeated vertex):

1. the loop is ear-clipped (mapbox_earcut) in the plane of its Newell normal; a loop that
   folds there is left open;
2. its *width* is twice the largest distance from the filling (the centroids and the edge
   midpoints of the ear-clipped faces) to the loop: about the diameter of the widest disc
   that fits in the hole. A long, narrow strip is narrow whatever its perimeter. Loops wider
   than ``max_width_m`` are left open;
3. the filling is kept only when no scanner ray (station to its return, the last
   ``margin_m`` next to the return excluded) crosses any of its faces.

The filling is flat (one face per ear): it adds no vertex. On the virtual test field
(10**6 points) the stage closes the shadow strips on the walls behind the pipes; the open
backs of the pipes are closed by a flat chord, which lies inside the true pipe but, being up
to a radius behind its unseen back, does not stop the rays that enter there within 10 mm.
"""

from __future__ import annotations

import numpy as np

from flexdrake.environment.fill import _earclip, boundary_edges, boundary_loops

#: Loops with more edges are never closed (a room's outer rim has thousands).
MAX_LOOP_EDGES = 4000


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


def crossed(
    vertices: np.ndarray, faces: np.ndarray, origins: np.ndarray, ends: np.ndarray, margin_m: float
) -> np.ndarray:
    """(f,) bool: which ``faces`` some ray ``origins`` -> ``ends`` (r, 3) crosses before its
    last ``margin_m`` metres."""
    import open3d as o3d

    out = np.zeros(len(faces), dtype=bool)
    if len(faces) == 0 or len(origins) == 0:
        return out
    rcs = o3d.t.geometry.RaycastingScene()
    rcs.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
    )
    d = ends - origins
    r = np.linalg.norm(d, axis=1)
    rays = np.empty((len(d), 6), np.float32)
    rays[:, :3] = origins
    rays[:, 3:] = d / np.maximum(r, 1e-12)[:, None]
    hit = rcs.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    pid = hit["primitive_ids"].numpy().astype(np.int64)
    sel = t < r - margin_m
    out[pid[sel]] = True
    return out


def close_shadows(
    vertices: np.ndarray,
    faces: np.ndarray,
    origins: np.ndarray,
    ends: np.ndarray,
    max_width_m: float,
    margin_m: float = 0.02,
) -> tuple[np.ndarray, dict]:
    """Close the boundary loops of a mesh that lie in the scan's shadow (module docstring).

    Parameters
    ----------
    vertices : (n, 3) float, metres
    faces : (f, 3) int, consistently oriented
    origins, ends : (r, 3) float, metres: the scanner rays (station, return)
    max_width_m : widest hole closed (diameter of the widest disc in it), metres; 0: none
    margin_m : the last stretch of a ray (next to its return) that may touch a filling

    Returns
    -------
    new_faces : (g, 3) int64, to be appended to ``faces``
    stats : ``shadow_loops`` (closed loops found), ``shadow_narrow`` (of them no wider than
        ``max_width_m``), ``shadow_closed``, ``shadow_crossed`` (left: a ray crosses them),
        ``shadow_faces``, ``shadow_width_max_m`` (the widest closed)
    """
    faces = np.asarray(faces, dtype=np.int64)
    stats = {
        "shadow_loops": 0,
        "shadow_narrow": 0,
        "shadow_closed": 0,
        "shadow_crossed": 0,
        "shadow_faces": 0,
        "shadow_width_max_m": 0.0,
    }
    empty = np.empty((0, 3), dtype=np.int64)
    if max_width_m <= 0 or len(faces) == 0 or len(origins) == 0:
        return empty, stats
    loops, _ = boundary_loops(boundary_edges(faces), MAX_LOOP_EDGES)
    loops = [s for lp in loops for s in simple_loops(lp)]
    stats["shadow_loops"] = len(loops)
    flat, widths, kept = [], [], []
    for lp in loops:
        tri = _earclip(vertices, lp)
        if tri is None:
            continue
        w = loop_width(vertices, lp, tri)
        if w > max_width_m:
            continue
        flat.append(tri)
        widths.append(w)
        kept.append(lp)
    stats["shadow_narrow"] = len(kept)
    if not kept:
        return empty, stats

    fill = np.concatenate(flat)
    face_owner = np.concatenate([np.full(len(f), k) for k, f in enumerate(flat)])
    ok = np.ones(len(kept), dtype=bool)
    ok[np.unique(face_owner[crossed(vertices, fill, origins, ends, margin_m)])] = False
    new = fill[ok[face_owner]]
    stats["shadow_crossed"] = int((~ok).sum())
    stats["shadow_closed"] = int(ok.sum())
    stats["shadow_faces"] = len(new)
    stats["shadow_width_max_m"] = float(np.array(widths)[ok].max(initial=0.0))
    return new, stats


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
