"""A held object: an extra robot part on a link (the hand), checked against the room.

:func:`with_held` returns a :class:`HeldWorld`, a view of a :class:`~flexdrake.world.World`
that shares its distance field, robot and verifier and adds the object:

* fast path (conservative, like the robot's): sphere trees that contain the object
  (:func:`flexdrake.world.spheres.build_sphere_tree` on a cylinder or box primitive), placed
  by the hand's pose, against the environment field's lower bounds (refined only where they
  cannot decide);
* exact (``verify``): 5 mm surface samples of the object against the true triangles (open3d)
  and room vertices inside the object;
* ``max_displacement`` and so ``interpolate`` / ``check_path`` include the object's points;
* ``clearance_gradient``: the object's critical sphere, field gradient times the point
  Jacobian on the hand.

The pick-up place is exempt: where the object rested when it was grasped (its volume then,
dilated by ``exempt_m``), the scanned remains of the object and its support are not obstacles
for the object itself; once it leaves that zone it is checked everywhere. Robot-object
contacts are not checked (the object hangs from the gripper, away from the arm).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from flexdrake.errors import InputError
from flexdrake.results import Status
from flexdrake.world import paths
from flexdrake.world.reports import Contact
from flexdrake.world.shapes import RobotShape, signed_distance, surface_samples
from flexdrake.world.spheres import build_sphere_tree

HELD = "held_object"
STEP_RAD = math.radians(0.5)
#: The most surface samples of a held object for the exact check (``verify``): a larger
#: object is sampled more coarsely, and its ``cover`` (the bound on what lies between
#: samples) grows with the spacing, so the check stays conservative at a bounded cost.
MAX_SAMPLES = 200_000


@dataclass
class HeldObject:
    """kind : cylinder (dims = radius, height; axis along the object's z) or box (dims =
    full size xyz); link : the robot link that holds it; X_LO (4, 4) : its pose in the link
    frame; X_WO_pick (4, 4) or None : its pose when grasped (the exempt zone); exempt_m :
    that zone's dilation, m."""

    kind: str
    dims: tuple[float, ...]
    link: str = "hand"
    X_LO: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    X_WO_pick: np.ndarray | None = None
    exempt_m: float = 0.05

    @classmethod
    def cylinder(cls, robot, q, radius_m, height_m, offset_m=None, margin_m=0.02):
        """A cylinder along the gripper axis, its centre ``offset_m`` (default 0: at the tcp,
        between the jaws) beyond the tcp, grasped at configuration q (the pick-up zone)."""
        off = 0.0 if offset_m is None else float(offset_m)
        X = np.eye(4)
        X[2, 3] = robot.spec.tcp_offset_m + off  # tcp is (0, 0, tcp_offset) on the hand
        return cls._grasped(robot, q, "cylinder", (float(radius_m), float(height_m)), X, margin_m)

    @classmethod
    def from_mesh_file(cls, robot, q, path, unit="m", margin_m=0.02):
        """A mesh (in the tcp frame) held as its axis-aligned bounding box (conservative)."""
        from flexdrake import scans

        mesh = scans.read_mesh(path, unit=unit)
        lo, hi = np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1])
        X = np.eye(4)
        X[:3, 3] = 0.5 * (lo + hi) + np.array([0.0, 0.0, robot.spec.tcp_offset_m])
        return cls._grasped(robot, q, "box", tuple(float(v) for v in hi - lo), X, margin_m)

    @classmethod
    def from_tool(cls, robot, tool, resolve=None):
        """The tool in the gripper (:class:`flexdrake.robot.tool.ToolSpec`) as a held object on
        the hand, with no pick-up zone: it is checked everywhere. ``resolve(path, field)``
        finds a mesh file named relative to the activity."""
        X_HT = np.eye(4)
        X_HT[2, 3] = robot.spec.tcp_offset_m  # the tcp on the hand
        X_TS = tool.X_TS()
        if tool.file:
            from flexdrake import scans

            path = resolve(tool.file, "tool.file") if resolve is not None else tool.file
            mesh = scans.read_mesh(path, unit=tool.unit)
            lo, hi = np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1])
            X_TS = X_TS.copy()
            X_TS[:3, 3] = X_TS[:3, 3] + X_TS[:3, :3] @ (0.5 * (lo + hi))
            kind, dims = "box", tuple(float(v) for v in hi - lo)
        elif tool.shape == "cylinder":
            kind, dims = "cylinder", (float(tool.radius_m), float(tool.length_m))
        else:
            kind, dims = "box", tuple(float(v) for v in tool.size_m)
        return cls(kind, dims, "hand", X_HT @ X_TS, None, 0.0)

    @classmethod
    def _grasped(cls, robot, q, kind, dims, X_LO, margin_m):
        link = robot.plant.GetBodyByName("hand", robot.instance)
        robot.set_q(q)
        X_WL = link.EvalPoseInWorld(robot.plant_context).GetAsMatrix4()
        return cls(kind, dims, "hand", X_LO, X_WL @ X_LO, max(0.05, 2.5 * margin_m))

    def bounding_radius(self) -> float:
        d = self.dims
        if self.kind == "cylinder":
            return math.hypot(d[0], 0.5 * d[1])
        return 0.5 * math.sqrt(sum(v * v for v in d))


class HeldWorld:
    """A :class:`World` with a held object: a :class:`flexdrake.world.api.CollisionWorld`.

    The checks (check, check_many, check_path, verify, clearance_gradient,
    max_displacement, interpolate) include the object; the world's data that the object does
    not change (the robot, the config, the room, the kinematics, the verifier) are the
    world's own (:data:`FORWARDED`); :attr:`base` is the world without the object."""

    def __init__(self, world, held: HeldObject):
        check_fits(world, held)
        self._world = world
        self.held = held
        self._link = world.kin.link_index(held.link)
        shape = RobotShape(
            HELD,
            self._link,
            held.link,
            held.kind,
            tuple(held.dims),
            held.X_LO[:3, :3].copy(),
            held.X_LO[:3, 3].copy(),
        )
        self.shape = shape
        self.tree = build_sphere_tree([shape], world.config.leaf_overshoot_m, 0.15)
        from flexdrake.world.spheres import area_volume

        area = area_volume(held.kind, held.dims)[0]
        spacing = max(world.config.verify_spacing_m, math.sqrt(area / MAX_SAMPLES))
        pts, cover = surface_samples(held.kind, held.dims, spacing)
        self._samples_O = pts
        self._cover = cover

    @property
    def base(self):
        """The world without the held object."""
        return self._world

    # -- geometry ----------------------------------------------------------------------------
    def _poses(self, Q):
        R, p = self._world.fk.many(np.atleast_2d(Q))
        return R[:, self._link], p[:, self._link]

    def _exempt(self, c_W: np.ndarray, r: np.ndarray) -> np.ndarray:
        X = self.held.X_WO_pick
        if X is None:
            return np.zeros(len(c_W), bool)
        local = (c_W - X[:3, 3]) @ X[:3, :3]
        sd = signed_distance(self.held.kind, self.held.dims, local)
        return sd + r <= self.held.exempt_m

    def held_lower(self, Q, want_node: bool = False, exact: bool = True):
        """(m,) lower bounds (m) on the object's clearance for rows of Q (m, nq); with
        ``want_node`` also the critical (config, centre_W) of each. With ``exact``, the
        leaves below the margin get the exact second opinion (:mod:`.exact`: the distances
        from their centres to the room's triangles and the unknown voxels)."""
        Q = np.atleast_2d(np.asarray(Q, float))
        m = len(Q)
        fld = self._world.field
        lower = np.full(m, np.inf)
        best_c = np.zeros((m, 3))
        if fld is None:
            return (lower, best_c) if want_node else lower
        R, p = self._poses(Q)
        t = self.tree
        margin = self._world.margin_m
        cfg = np.repeat(np.arange(m), len(t.roots))
        node = np.tile(t.roots, m)
        horizon = margin + 0.05
        finals = []
        while len(node):
            c = np.einsum("nij,nj->ni", R[cfg], t.centre_L[node]) + p[cfg]
            lo, _ = fld.bounds(c)
            slb = lo - t.radius[node]
            ex = self._exempt(c, t.radius[node])
            slb = np.where(ex, np.inf, slb)
            refine = (slb < horizon) & ~t.leaf[node] & ~ex
            final = ~refine
            if final.any():
                finals.append((cfg[final], node[final], c[final], slb[final]))
            ch = t.children[node[refine]]
            valid = ch >= 0
            cfg = np.repeat(cfg[refine], valid.sum(axis=1))
            node = ch[valid]
        if not finals:
            return (lower, best_c) if want_node else lower
        fc, fn, fcen, fs = (np.concatenate([f[k] for f in finals]) for k in range(4))
        if exact:
            from flexdrake.world.exact import sphere_lower

            ask = np.flatnonzero(fs < margin)
            if len(ask):
                e = sphere_lower(
                    self._world, fcen[ask], t.radius[fn[ask]], np.zeros(len(ask), bool), margin
                )
                fs[ask] = np.maximum(fs[ask], e)
        np.minimum.at(lower, fc, fs)
        if want_node:
            for g in np.unique(fc):
                sel = np.flatnonzero(fc == g)
                best_c[g] = fcen[sel[np.argmin(fs[sel])]]
        return (lower, best_c) if want_node else lower

    def _part_at(self, c_W) -> tuple[str, np.ndarray]:
        import open3d as o3d

        sc = self._world.verifier.full
        if sc is None:
            return "", c_W
        res = sc.scene.compute_closest_points(o3d.core.Tensor(np.asarray([c_W], np.float32)))
        gid = int(res["geometry_ids"].numpy()[0])
        return sc.names[gid], res["points"].numpy()[0].astype(float)

    # -- the World interface -----------------------------------------------------------------
    def check(self, q):
        rep = self._world.check(q)
        lb, c = self.held_lower(np.asarray(q, float)[None], want_node=True)
        lb = float(lb[0])
        if lb >= rep.min_clearance_m:
            return rep
        contacts = list(rep.contacts)
        status = Status(rep.status)
        if lb < self._world.margin_m:
            part, point = self._part_at(c[0])
            contacts.append(Contact(HELD, part, "environment", lb, point))
            if status is Status.OK:
                status = Status.COLLIDING
        return dataclasses.replace(
            rep,
            status=status,
            min_clearance_m=lb,
            contacts=contacts,
            reason=rep.reason
            if Status(rep.status) is status
            else f"{len(contacts)} contact(s) within the {self._world.margin_m} m margin",
            env_clearance_m=min(rep.env_clearance_m, lb),
        )

    def check_many(self, Q, accurate: bool = False, exact: bool = True):
        many = self._world.check_many(Q, accurate, exact)
        lb = self.held_lower(Q, exact=exact)
        low = np.minimum(many.min_clearance_m, lb)
        statuses = np.where(
            (many.statuses == Status.OK.value) & (lb < self._world.margin_m),
            Status.COLLIDING.value,
            many.statuses,
        ).astype(many.statuses.dtype)
        status = Status.OK if (statuses == Status.OK.value).all() else Status(many.status)
        if status.ok and not (statuses == Status.OK.value).all():
            status = Status.COLLIDING
        return dataclasses.replace(
            many,
            status=status,
            statuses=statuses,
            min_clearance_m=low,
            env_clearance_m=np.minimum(many.env_clearance_m, lb),
        )

    def max_displacement(self, Qa, Qb):
        base = self._world.max_displacement(Qa, Qb)
        Ra, pa = self._poses(Qa)
        Rb, pb = self._poses(Qb)
        return np.maximum(base, self._own_displacement(Ra, pa, Rb, pb))

    def max_displacement_along(self, Q):
        base = self._world.max_displacement_along(Q)
        R, p = self._poses(Q)
        return np.maximum(base, self._own_displacement(R[:-1], p[:-1], R[1:], p[1:]))

    def _own_displacement(self, Ra, pa, Rb, pb):
        cL = self.held.X_LO[:3, 3]
        ca = np.einsum("kij,j->ki", Ra, cL) + pa
        cb = np.einsum("kij,j->ki", Rb, cL) + pb
        dR = np.einsum("kji,kjl->kil", Ra, Rb)
        ang = np.arccos(np.clip((np.trace(dR, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
        return np.linalg.norm(cb - ca, axis=1) + ang * self.held.bounding_radius()

    def interpolate(self, qs, max_step_rad, max_step_m):
        return paths.interpolate(self, qs, max_step_rad, max_step_m)

    def check_path(self, qs, max_step_rad=STEP_RAD, max_step_m=0.005):
        return paths.check_path(self, qs, max_step_rad, max_step_m)

    def _crossing(self, sc, centre, R_WO):
        """(figure (m, negative), point (3,), part) of the deepest room triangle crossing the
        object outside the pick-up zone (as :meth:`ExactVerifier.shape_results` figures it:
        minus an open surface's depth in the object, -PROVEN_M for a closed part), or None.
        A triangle counts where its deepest point in the object lies outside the zone."""
        from flexdrake.world.intersect import triangle_depth
        from flexdrake.world.verify import PROVEN_M

        ix = sc.index
        idx = ix.near(centre, self.held.bounding_radius())
        if not len(idx):
            return None
        T = (ix.V[ix.F[idx]] - centre) @ R_WO
        hit, depth, w = triangle_depth(self.held.kind, self.held.dims, T, witness=True)
        w_W = w @ R_WO.T + centre
        hit &= ~self._exempt(w_W, np.zeros(len(w_W)))
        if not hit.any():
            return None
        closed = np.array([sc.closed(g) for g in range(len(sc.parts))], bool)[ix.part[idx]]
        fig = np.where(hit, np.where(closed, -PROVEN_M, -np.maximum(depth, PROVEN_M)), np.inf)
        k = int(np.argmin(fig))
        return float(fig[k]), w_W[k], sc.names[int(ix.part[idx[k]])]

    def verify(self, q):
        """The world's exact report, with the object's exact clearance (surface samples vs
        the true triangles, outside the pick-up zone) folded in."""
        import open3d as o3d

        rep = self._world.verify(q)
        sc = self._world.verifier.full
        if sc is None:
            return rep
        R, p = self._poses(np.asarray(q, float)[None])
        X = self.held.X_LO
        P = (self._samples_O @ X[:3, :3].T + X[:3, 3]) @ R[0].T + p[0]
        keep = ~self._exempt(P, np.zeros(len(P)))
        P = P[keep]
        d_min, part, point = math.inf, "", None
        if len(P):
            res = sc.scene.compute_closest_points(o3d.core.Tensor(P.astype(np.float32)))
            cp = res["points"].numpy().astype(float)
            d = np.linalg.norm(P - cp, axis=1)
            k = int(np.argmin(d))
            d_min, point = float(d[k]), cp[k]
            part = sc.names[int(res["geometry_ids"].numpy()[k])]
        # room vertices inside the object (a part wholly inside it)
        centre = (R[0] @ X[:3, 3]) + p[0]
        near = sc.tree.query_ball_point(centre, self.held.bounding_radius())
        if near:
            near = np.asarray(near)
            Vw = sc.vertices[near]
            Vw = Vw[~self._exempt(Vw, np.zeros(len(Vw)))]
            if len(Vw):
                R_WO = R[0] @ X[:3, :3]
                sd = signed_distance(self.held.kind, self.held.dims, (Vw - centre) @ R_WO)
                j = int(np.argmin(sd))
                if sd[j] < d_min:
                    d_min, point, part = float(sd[j]), Vw[j], part or "environment"
        if d_min <= self._cover + 4e-5:  # a triangle may cross the object: test them exactly
            got = self._crossing(sc, centre, R[0] @ X[:3, :3])
            if got is not None and got[0] < d_min:
                d_min, point, part = got
        if d_min >= rep.min_clearance_m:
            return rep
        lower = d_min - self._cover
        status = Status(rep.status)
        contacts = list(rep.contacts)
        if lower < self._world.margin_m:
            contacts.append(Contact(HELD, part, "environment", d_min, point))
            if status.ok:
                status = Status.COLLIDING
        out = dataclasses.replace(
            rep,
            status=status,
            reason=rep.reason or ("" if status.ok else "the held object touches the room"),
            min_clearance_m=d_min,
            contacts=contacts,
            env_clearance_m=min(rep.env_clearance_m, d_min),
            touching=bool(rep.touching or d_min < 0),
        )
        out.held_parts = [HELD, part]
        return out

    def env_gradients(self, Q):
        return _held_env_gradients(self, Q)

    def clearance_gradient(self, q):
        g = self._world.clearance_gradient(q)
        lb, c = self.held_lower(np.asarray(q, float)[None], want_node=True, exact=False)
        lb = float(lb[0])
        if not lb < g.env_clearance_m:
            return g
        w = self._world
        grad_p = w.field.gradient(c)[0]
        with w.query() as dm:
            dm.plant.SetPositions(dm.plant_context, np.asarray(q, float))
            genv = grad_p @ dm.point_jacobian(self.held.link, c[0])
        use_env = lb <= g.self_clearance_m
        return dataclasses.replace(
            g,
            clearance_m=min(lb, g.self_clearance_m),
            gradient=genv if use_env else g.gradient,
            env_clearance_m=lb,
            env_gradient=genv,
            env_link=HELD,
        )


def _held_env_gradients(hw, Q):
    """:meth:`HeldWorld.env_gradients`: the robot's, replaced by the held object's critical
    sphere (field gradient times the point Jacobian) where the object is nearer the room."""
    Q = np.atleast_2d(np.asarray(Q, float))
    w = hw._world
    lo, G = w.env_gradients(Q)
    lb, c = hw.held_lower(Q, want_node=True, exact=False)
    lb = np.asarray(lb, float)
    near = np.flatnonzero(lb < lo)
    if len(near):
        grad_p = w.field.gradient(c[near])
        with w.query() as dm:
            for j, r in enumerate(near):
                dm.plant.SetPositions(dm.plant_context, Q[r])
                G[r] = grad_p[j] @ dm.point_jacobian(hw.held.link, c[r])
        lo = lo.copy()
        lo[near] = lb[near]
    return lo, G


def check_fits(world, held: HeldObject) -> None:
    """Raise InputError when ``held`` cannot fit in the room at all: its smallest extent
    (a cylinder's diameter or height, a box's shortest side) is longer than the diagonal of
    the bounding box of everything in the environment (a 20 m object on a 5 m bench: a unit
    or a typing mistake). Anything smaller is checked as the robot is, pose by pose."""
    d = [float(v) for v in held.dims]
    if not all(math.isfinite(v) and v > 0 for v in d):
        raise InputError(f"held object {held.kind} {tuple(d)}: expected finite sizes > 0 (m)")
    smallest = min(2.0 * d[0], d[1]) if held.kind == "cylinder" else min(d)
    boxes = [np.asarray(p.mesh.bounds, float) for p in getattr(world, "parts", None) or []]
    if not boxes:
        return
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    diag = float(np.linalg.norm(hi - lo))
    if smallest > diag:
        size = f"radius {d[0]:g} m, height {d[1]:g} m" if held.kind == "cylinder" else f"{d} m"
        raise InputError(
            f"held object ({held.kind}, {size}): its smallest extent {smallest:g} m is larger "
            f"than the whole environment (its bounding box's diagonal is {diag:.3g} m): it "
            "cannot fit; expected an object in metres that fits in the room"
        )


def with_held(world, held: HeldObject) -> HeldWorld:
    """A view of ``world`` with ``held`` attached (see the module docstring)."""
    base = world._world if isinstance(world, HeldWorld) else world
    return HeldWorld(base, held)


#: what a held world reads from its world unchanged: data, and the checks of inputs and of
#: the robot alone (self distances, the known-free record, the world's description)
FORWARDED = (
    "robot",
    "config",
    "parts",
    "warnings",
    "unknown_mode",
    "kin",
    "fk",
    "verifier",
    "field",
    "position_names",
    "nq",
    "angle_idx",
    "linear_idx",
    "margin_m",
    "clearance_kind",
    "check_q",
    "check_Q",
    "q_from_dict",
    "query",
    "self_pairs",
    "info",
    "environment_meshes",
    "contact_points",
    "mark_known_free",
)


def _forward(name: str):
    return property(lambda self: getattr(self._world, name), doc=f"The world's ``{name}``.")


for _name in FORWARDED:
    setattr(HeldWorld, _name, _forward(_name))
