"""The distance field's signs: which points are inside material (ray parity per connected
component of a closed part, :func:`material`), and which lattice nodes are
(:func:`_material_nodes`: groups of nodes joined where their distance bounds cover the segment
between them, each group decided by the parity tests of two of its nodes).
"""

from __future__ import annotations

import math

import numpy as np

#: the slack of a float32 distance, m (open3d's queries are float32; the field's nodes too)
F32_EPS_M = 2e-5


def component_labels(F: np.ndarray) -> tuple[np.ndarray, int] | None:
    """(label (f,) int64, number of components) of the faces F (f, 3) of a closed 2-manifold
    (faces sharing an edge are connected; every edge has exactly two faces; compiled:
    :func:`.lattice_kernels.face_components`), or None when some edge has one face or more
    than two (an open part, or parts sharing a face)."""
    from flexdrake.world.lattice_kernels import face_components

    F = np.ascontiguousarray(F, np.int64)
    if len(F) == 0:
        return np.zeros(0, np.int64), 0
    ok, label, n = face_components(F, int(F.max()) + 1)
    return (label, int(n)) if ok else None


def components(V: np.ndarray, F: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """The connected components [(vertices (k, 3), faces (g, 3))] of the closed 2-manifold
    triangles V (n, 3), F (f, 3) (see :func:`component_labels`), as
    ``trimesh.Trimesh.split`` gives them, in seconds where trimesh takes tens at 10^6 faces.
    None when some edge has one face or more than two (an open part, or parts sharing a face:
    trimesh's split then also fills the holes it leaves)."""
    got = component_labels(F)
    if got is None:
        return None
    label, _ = got
    out = []
    if not len(F):
        return out
    by = np.argsort(label, kind="stable")
    cuts = np.flatnonzero(np.diff(label[by])) + 1
    new = np.full(len(V), -1, np.int64)
    for faces in np.split(by, cuts):
        Fc = F[faces]
        keep = np.unique(Fc)  # this component's vertices (sorted), not a pass over all of V
        new[keep] = np.arange(len(keep))
        out.append((V[keep], new[Fc]))
    return out


def _occupancy(part, points: np.ndarray) -> np.ndarray:
    """(n,) bool: points inside the closed part (open3d ray parity, 5 rays, majority), one
    scene per connected component: open3d's hit counting drops a hit of a geometry at the
    same distance as its previous one (meant for a shared edge), so the coincident faces of
    two components in one scene lose one of their hits (tried: 10 nodes of the plant room in
    one scene came out outside)."""
    import open3d as o3d

    if part.occupancy_of is not None:
        return _occupancy(part.occupancy_of, points)

    if part.occupancy_scene is None:
        # one scene per connected component: parity is wrong where components overlap or
        # share faces (CAD assemblies), so each is tested alone and the results are OR-ed
        V, F = np.asarray(part.vertices), np.asarray(part.faces)
        comps = components(V, F) if part.sign == "solid" else [(V, F)]
        if comps is None:  # not a closed 2-manifold: trimesh's split (it fills small holes)
            import trimesh

            whole = trimesh.Trimesh(V, F, process=False)
            comps = [
                (np.asarray(c.vertices), np.asarray(c.faces))
                for c in whole.split(only_watertight=False)
            ]
        part.occupancy_scene = []
        for cv, cf in comps:
            sc = o3d.t.geometry.RaycastingScene()
            sc.add_triangles(
                o3d.core.Tensor(np.asarray(cv, np.float32)),
                o3d.core.Tensor(np.asarray(cf, np.uint32)),
            )
            part.occupancy_scene.append((sc, cv.min(axis=0), cv.max(axis=0)))
    # open3d casts fixed ray directions: a point aligned with mesh edges or coincident faces
    # can get the wrong parity, so jitter the queries by far less than the node slack
    rng = np.random.default_rng(len(points))
    jitter = rng.uniform(-0.25 * F32_EPS_M, 0.25 * F32_EPS_M, points.shape)
    pj = points + jitter
    inside = np.zeros(len(points), bool)
    for sc, lo, hi in part.occupancy_scene:
        box = np.all((pj >= lo) & (pj <= hi), axis=1)
        if box.any():
            q = o3d.core.Tensor(pj[box].astype(np.float32))
            inside[box] |= sc.compute_occupancy(q, nsamples=5).numpy() > 0.5
    return inside


def material(parts: list, points: np.ndarray) -> np.ndarray:
    """(n,) bool: points inside material (a solid part, or outside a hollow one)."""
    mat = np.zeros(len(points), bool)
    for p in parts:
        if p.sign == "surface":
            continue
        src = p.occupancy_of or p
        lo, hi = src.bbox()
        box = np.all((points >= lo) & (points <= hi), axis=1)
        inside = np.zeros(len(points), bool)
        if box.any():
            inside[box] = _occupancy(p, points[box])
        m = inside if p.sign == "solid" else ~inside
        mat |= m & (points[:, 2] > p.z_min)
    return mat


def _material_nodes(signed, lo_f, dims, origin, h):
    """Which nodes are in material, for the signs. ``lo_f`` (N,)
    holds lower bounds on each node's distance to the triangles. Two nodes p, q whose bounds
    exceed the distance between them (``lo_p + lo_q > |p - q|``; for a floor cut's plane
    z_min, where material also ends, their heights' distances to it too) are on the same
    side: every point of the segment p-q is nearer to one of them than its bound, so the
    segment meets no surface. The nodes beyond h / 2 (where this holds for every 6-neighbour)
    are labelled in 6-connected components (scipy); each node of the thin shell within h / 2
    of a surface then joins the groups of its 26 neighbours for which it holds
    (:func:`.lattice_kernels.join_shell`, union-find). Each group is decided by the ray-parity
    test of two of its nodes (first and last; more, by majority, when those two disagree), a
    node alone by its own test. A node within a quarter of the float32 slack of a surface
    (``lo_f <= -0.75 F32_EPS_M``) is not tested: ``on`` marks it, and the caller gives it
    both signs' bounds, [-hi, hi] (its parity test, jittered by as much, could go either way:
    the same bounds are what a wrong one gave). Returns (material (N,) bool, on (N,) bool, the
    number of nodes ray-tested)."""
    from scipy import ndimage

    from flexdrake.world.lattice_kernels import group_ends, join_shell

    slack = 2.0 * F32_EPS_M
    lo_e = np.asarray(lo_f, np.float32).reshape(dims)
    zn = np.arange(dims[2]) * h + origin[2]
    for z in {float(p.z_min) for p in signed if math.isfinite(p.z_min)}:
        lo_e = np.minimum(lo_e, np.abs(zn - z).astype(np.float32)[None, None, :])
    far = lo_e > 0.5 * h + slack
    labels, n_comp = ndimage.label(far)
    del far
    ids = labels.reshape(-1)
    on = np.asarray(lo_f).reshape(-1) <= -0.75 * F32_EPS_M  # id 0: not tested
    shell = np.flatnonzero((ids == 0) & ~on)
    ids[shell] = np.arange(n_comp + 1, n_comp + 1 + len(shell), dtype=ids.dtype)
    parent = np.arange(n_comp + 1 + len(shell), dtype=np.int64)
    join_shell(ids, shell, lo_e.reshape(-1), np.array(dims, np.int64), float(h), slack, parent)
    del lo_e, shell
    root, first, last = group_ends(ids, parent)
    first[0] = -1
    groups = np.flatnonzero(first >= 0)
    pair = groups[last[groups] != first[groups]]

    def points(idx):
        return np.column_stack(np.unravel_index(idx, dims)) * h + origin

    got = material(signed, points(np.r_[first[groups], last[pair]]))
    group_mat = np.zeros(len(parent), bool)
    group_mat[groups] = got[: len(groups)]
    b = got[len(groups) :]
    n_tested = len(got)
    node_root = root[ids]
    for r in pair[group_mat[pair] != b]:  # a parity test went wrong: ask more members
        members = np.flatnonzero(node_root == r)
        pick = members[np.linspace(0, len(members) - 1, 9).astype(np.int64)]
        group_mat[r] = material(signed, points(pick)).sum() >= 5
        n_tested += 9
    return group_mat[node_root], on, n_tested
