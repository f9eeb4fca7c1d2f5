"""Which faces the scanner's rays cross: the test of the shadow stage's fillings
(:mod:`flexdrake.environment.shadow`) and of the sparse faces' patches
(:mod:`flexdrake.environment.sparse`), and :func:`aside`, which runs such Open3D queries
on a thread of their own (they let go of the GIL) next to the caller's own work.
"""

from __future__ import annotations

import numpy as np

from flexdrake.environment.quality import _scene


def aside(fn, *args):
    """``fn(*args)`` started on a thread of its own: a future (``.result()``). For work that
    lets go of the GIL (Open3D's queries) next to the caller's own."""
    from concurrent.futures import ThreadPoolExecutor

    pool = ThreadPoolExecutor(1)
    try:
        return pool.submit(fn, *args)
    finally:
        pool.shutdown(wait=False)


def cast_before_ends(rcs, origins: np.ndarray, ends: np.ndarray, margin_m: float):
    """The rays ``origins`` -> ``ends`` (r, 3) cast into the Open3D RaycastingScene ``rcs``.
    Returns (rays (r, 6) float32: origin and unit direction, t (r,) first hit distance, m,
    pid (r,) the triangle hit, sel (k,) the rays hit before their last ``margin_m``)."""
    import open3d as o3d

    d = ends - origins
    r = np.linalg.norm(d, axis=1)
    rays = np.empty((len(d), 6), np.float32)
    rays[:, :3] = origins
    rays[:, 3:] = d / np.maximum(r, 1e-12)[:, None]
    hit = rcs.cast_rays(o3d.core.Tensor(rays))
    t = hit["t_hit"].numpy()
    pid = hit["primitive_ids"].numpy().astype(np.int64)
    return rays, t, pid, np.flatnonzero(t < r - margin_m)


def crossed(
    vertices: np.ndarray,
    faces: np.ndarray,
    origins: np.ndarray,
    ends: np.ndarray,
    margin_m: float,
    mesh=None,
    rim_m: np.ndarray | None = None,
) -> np.ndarray:
    """(f,) bool: which ``faces`` some ray ``origins`` -> ``ends`` (r, 3) crosses before its
    last ``margin_m`` metres. With ``mesh`` (an Open3D RaycastingScene of the mesh around
    the holes) and ``rim_m`` (f,) metres, a crossing of face i within ``rim_m[i]`` of the
    mesh does not count: a ray grazing the rim where the surface was last seen says nothing
    about the hole."""
    import open3d as o3d

    out = np.zeros(len(faces), dtype=bool)
    if len(faces) == 0 or len(origins) == 0:
        return out
    rcs = _scene(vertices, faces)
    rays, t, pid, sel = cast_before_ends(rcs, origins, ends, margin_m)
    if mesh is not None and len(sel):
        p = origins[sel] + t[sel, None] * rays[sel, 3:]
        q = o3d.core.Tensor(np.ascontiguousarray(p, dtype=np.float32))
        sel = sel[mesh.compute_distance(q).numpy() > rim_m[pid[sel]]]
    out[pid[sel]] = True
    return out
