"""The clearance and its gradient with respect to q, for planners and optimisers.

The clearance is the fast path's lower bound (as :meth:`World.check`), split into the
robot-environment and the robot-robot parts (a planner usually wants both: some robot-robot
pairs sit at a constant distance). The environment gradient follows the critical sphere: its
field gradient times the Jacobian of its centre; the robot-robot gradient uses Drake's
witness points and normal, ``nhat_BA_W . (J_A(p_Ca) - J_B(p_Cb))``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexdrake.results import Result, Status
from flexdrake.world.selfcheck import self_pairs


@dataclass
class ClearanceGradient(Result):
    """env_clearance_m / self_clearance_m : lower bounds (m) with their gradients (nq,);
    clearance_m, gradient : the smaller of the two; env_link, self_links : the critical
    link(s). A part with nothing within its horizon has a zero gradient (the self part is
    then the horizon, ``self_clearance_is_bound``). Status ok (a value was computed; the
    clearance's sign is the caller's verdict, see :meth:`World.check`)."""

    status: Status
    reason: str
    clearance_m: float
    gradient: np.ndarray
    env_clearance_m: float
    env_gradient: np.ndarray
    self_clearance_m: float
    self_gradient: np.ndarray
    env_link: str = ""
    self_links: tuple[str, str] = field(default_factory=lambda: ("", ""))
    self_clearance_is_bound: bool = False


def _distance_gradients(world, nodes: np.ndarray, C: np.ndarray) -> np.ndarray:
    """(k, 3) gradients of the true distance at the centres C (k, 3) of the sphere-tree
    nodes ``nodes`` (k,): away from the nearest point of the true triangles (open3d), towards
    it inside material; the field's gradient as fallback (no triangles, or on them)."""
    import open3d as o3d

    floor = world._node_floor[nodes]
    g = np.zeros((len(C), 3))
    for fld, sc, sel in (
        (world.field, world.verifier.full, ~floor),
        (world.floor_field, world.verifier.floor, floor),
    ):
        if fld is None or not sel.any():
            continue
        k = np.flatnonzero(sel)
        g[k] = fld.gradient(C[k])
        if sc is None:
            continue
        res = sc.scene.compute_closest_points(o3d.core.Tensor(C[k].astype(np.float32)))
        v = C[k] - res["points"].numpy().astype(float)
        n = np.linalg.norm(v, axis=1)
        ok = n > 1e-6
        if ok.any():
            _, up = fld.bounds(C[k[ok]])
            sign = np.where(up < 0, -1.0, 1.0)
            g[k[ok]] = sign[:, None] * v[ok] / n[ok, None]
    return g


def clearance_gradient(world, q) -> ClearanceGradient:
    """See the module docstring. q : (nq,) float."""
    q = world.check_q(q)
    with world.query() as dm:
        return _clearance_gradient(world, dm, q)


def _clearance_gradient(world, dm, q) -> ClearanceGradient:
    R, p = dm.link_poses(q, world.kin.link_names)
    witness = []
    lo, _, _ = world._env(R, p, witness=witness)
    env = float(lo[0])
    g_env = np.zeros(world.nq)
    env_link = ""
    if witness and np.isfinite(env):
        node = np.concatenate([w[1] for w in witness])
        centre = np.concatenate([w[2] for w in witness])
        lb = np.concatenate([w[3] for w in witness])
        k = int(np.argmin(lb))
        nd = int(node[k])
        fld = world.floor_field if world._node_floor[nd] else world.field
        if fld is not None:
            g = _distance_gradients(world, node[k : k + 1], centre[k : k + 1])[0]
            env_link = world.kin.link_names[world.tree.link[nd]]
            dm.plant.SetPositions(dm.plant_context, q)
            g_env = g @ dm.point_jacobian(env_link, centre[k])
    self_h = max(world.config.self_horizon_m, world.margin_m)
    dm.set_positions(q)
    pairs = self_pairs(world, dm, R[0], p[0], self_h)
    best = min(pairs, key=lambda s: s.distance_m, default=None)
    self_d = best.distance_m if best is not None else self_h
    g_self = np.zeros(world.nq)
    links = ("", "")
    if best is not None:
        dm.plant.SetPositions(dm.plant_context, q)
        Ja = dm.point_jacobian(best.link_a, best.point_W)
        Jb = dm.point_jacobian(best.link_b, best.point_b_W)
        g_self = best.nhat_BA_W @ (Ja - Jb)
        links = (best.link_a, best.link_b)
    use_env = env <= self_d
    return ClearanceGradient(
        Status.OK,
        "",
        min(env, self_d),
        g_env if use_env else g_self,
        env,
        g_env,
        self_d,
        g_self,
        env_link,
        links,
        best is None,
    )


def env_gradients(world, Q) -> tuple[np.ndarray, np.ndarray]:
    """The robot-environment clearance lower bound and its gradient for many configurations
    at once (an optimiser's constraint; the same values and gradients as
    :func:`clearance_gradient`'s ``env_clearance_m`` / ``env_gradient``, row by row, with one
    sphere descent and one closest-point query for the whole batch).

    Q : (m, nq) float, rad / m. Returns (lower (m,) m, gradient (m, nq) m per unit of q);
    a row with nothing within the horizon has an infinite lower bound and a zero gradient."""

    Q = world.check_Q(Q)
    m = len(Q)
    G = np.zeros((m, world.nq))
    R, p = world.fk.many(Q)
    witness = []
    lo, _, _ = world._env(R, p, witness=witness)
    lo = np.asarray(lo, float)
    if not witness:
        return lo, G
    cfg = np.concatenate([w[0] for w in witness])
    node = np.concatenate([w[1] for w in witness])
    centre = np.concatenate([w[2] for w in witness])
    lb = np.concatenate([w[3] for w in witness])
    # per configuration, its critical sphere (the smallest lower bound; ties: the first)
    order = np.lexsort((lb, cfg))
    first = order[np.r_[True, cfg[order][1:] != cfg[order][:-1]]]
    rows = cfg[first]
    keep = np.isfinite(lo[rows])
    first, rows = first[keep], rows[keep]
    if not len(first):
        return lo, G
    nd, c = node[first], centre[first]
    g = _distance_gradients(world, nd, c)
    links = world.kin.link_names
    with world.query() as dm:
        for j, r in enumerate(rows):
            dm.plant.SetPositions(dm.plant_context, Q[r])
            G[r] = g[j] @ dm.point_jacobian(links[world.tree.link[nd[j]]], c[j])
    return lo, G
