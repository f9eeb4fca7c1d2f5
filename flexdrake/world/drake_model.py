"""Drake queries on the robot's own diagram (``robot.plant``, ``robot.scene_graph``).

The robot's collision primitives are SceneGraph proximity geometry in the plant that
:func:`flexdrake.robot.build` made, so robot self-collision (Drake filters parent-child
pairs) is Drake's own exact signed distance. The world builds no plant of its own: the room
is not SceneGraph geometry (Drake's proximity queries would treat a non-convex Mesh as its
convex hull), its clearance goes through the distance field, and it is drawn by the viewers
straight from ``world.environment_meshes()``.

A :class:`RobotQuery` holds one context of that diagram; the world keeps a pool of them so
that each thread uses its own (Drake systems may be shared between threads, contexts not).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from flexdrake.world.reports import PlainWhenRead


@dataclass
class SelfPair:
    """A robot-robot pair within the query distance: link names, signed distance (m) and the
    witness point on link_a in world (3,)."""

    link_a: str
    link_b: str
    distance_m: float
    point_W: np.ndarray
    point_b_W: np.ndarray | None = None
    nhat_BA_W: np.ndarray | None = None


class LazySelfPair(PlainWhenRead, SelfPair):
    """A :class:`SelfPair` whose witness points and normal come from ``witness()`` (a
    callable returning (p_WCa (3,), p_WCb (3,), nhat_BA_W (3,))) when first read (the same
    values as computed at once). Pickles as a plain SelfPair."""

    def __init__(self, link_a: str, link_b: str, distance_m: float, witness):
        self.link_a, self.link_b = link_a, link_b
        self.distance_m = float(distance_m)
        self._src = witness
        self._wit = None

    def _witness(self) -> tuple:
        if self._wit is None:
            self._wit = tuple(self._src())
            self._src = None
        return self._wit

    @property
    def point_W(self) -> np.ndarray:
        return self._witness()[0]

    @property
    def point_b_W(self) -> np.ndarray:
        return self._witness()[1]

    @property
    def nhat_BA_W(self) -> np.ndarray:
        return self._witness()[2]

    def _plain(self) -> SelfPair:
        return SelfPair(self.link_a, self.link_b, self.distance_m, *self._witness())


def _drake_witness(r, R, p, frames) -> tuple:
    """Drake's result ``r``'s witness points in world from the link poses R (n, 3, 3), p
    (n, 3) and the geometries' frames (:meth:`RobotQuery.geometry_frames`), and its normal."""
    ka, Ra, pa = frames[r.id_A]
    kb, Rb, pb = frames[r.id_B]
    return (
        R[ka] @ (Ra @ r.p_ACa + pa) + p[ka],
        R[kb] @ (Rb @ r.p_BCb + pb) + p[kb],
        np.asarray(r.nhat_BA_W, float).reshape(3),
    )


def body_of_geometry(robot) -> dict:
    """GeometryId -> body name for every geometry of the robot's SceneGraph (cached on the
    robot)."""

    def make():
        inspector = robot.scene_graph.model_inspector()
        out = {}
        for gid in inspector.GetAllGeometryIds():
            body = robot.plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
            if body is not None:
                out[gid] = body.name()
        return out

    return robot.cached("world.body_of_geometry", make)


class RobotQuery:
    """One context of ``robot.diagram`` with the queries the world needs. Not thread-safe
    itself: one thread at a time (see :meth:`flexdrake.world.World.query`)."""

    def __init__(self, robot):
        if robot.scene_graph is None or robot.diagram is None:
            from flexdrake.errors import InputError

            raise InputError("world: the robot has no SceneGraph; build it with robot.build()")
        self.robot = robot
        self.plant = robot.plant
        self.scene_graph = robot.scene_graph
        self.instance = robot.instance
        self.context, self.plant_context = robot.new_context()
        self.sg_context = self.scene_graph.GetMyContextFromRoot(self.context)
        self.position_names = list(robot.position_names)
        self._body_of = body_of_geometry(robot)
        self._bodies: dict = {}
        self._pending = None

    def link_poses(self, q: np.ndarray, link_names: list[str]):
        """(R (1, n, 3, 3), p (1, n, 3)) world poses of the named links at q (Drake's FK,
        faster than the batched numpy FK for a single configuration)."""
        self._set(q)
        return self._poses(link_names)

    def set_positions(self, q: np.ndarray | None) -> None:
        """Set q (nq,) for :meth:`pair_distances`: in the context when a query first needs
        it (a check whose pairs all have a closed form never touches Drake's context);
        None drops a pending one."""
        self._pending = q

    def _set(self, q: np.ndarray) -> None:
        self._pending = None
        self.plant.SetPositions(self.plant_context, q)

    def sync(self) -> None:
        """Apply the positions :meth:`set_positions` left pending (before a direct read of
        the plant's context)."""
        if self._pending is not None:
            self._set(self._pending)

    def _poses(self, link_names: list[str]):
        """Link poses at the configuration already set in the context (see link_poses)."""
        index = self._bodies.get(tuple(link_names))
        if index is None:
            index = [int(self.plant.GetBodyByName(n, self.instance).index()) for n in link_names]
            self._bodies[tuple(link_names)] = index
        X = self.plant.get_body_poses_output_port().Eval(self.plant_context)
        M = np.array([X[i].GetAsMatrix4() for i in index])  # (n, 4, 4)
        return M[None, :, :3, :3].copy(), M[None, :, :3, 3].copy()

    def pair_distances(self, geometry_pairs, max_distance: float, detail_below: float, poses=None):
        """The exact signed distances of the given SceneGraph geometry pairs (id_A, id_B) at
        the configuration already set in the context (:meth:`link_poses`): (d, pairs) as
        Drake's query of those pairs alone: d the smallest signed distance (m;
        ``max_distance`` if none closer), pairs the :class:`SelfPair` closer than
        ``detail_below`` (m).

        poses : (R (n, 3, 3), p (n, 3), frames) the link poses at that configuration and
            :meth:`geometry_frames` of their names: the witness points from them (numpy)
            instead of Drake's pose objects (the same points, cheaper)."""
        best = float(max_distance)
        out = []
        if not geometry_pairs:
            return best, out
        self.sync()
        qo = self.scene_graph.get_query_output_port().Eval(self.sg_context)
        for ga, gb in geometry_pairs:
            r = qo.ComputeSignedDistancePairClosestPoints(ga, gb)
            d = float(r.distance)
            best = min(best, d)
            if d < detail_below:
                out.append(self._pair(qo, r) if poses is None else self._pair_at(r, *poses))
        return best, out

    def geometry_frames(self, link_names: list[str]) -> dict:
        """GeometryId -> (index into link_names, R_BG (3, 3), p_BG (3,)): each robot
        geometry's fixed pose in its body's frame (cached on the robot)."""

        def make():
            inspector = self.scene_graph.model_inspector()
            index = {n: i for i, n in enumerate(link_names)}
            out = {}
            for gid, body in self._body_of.items():
                if body in index:
                    X = inspector.GetPoseInFrame(gid).GetAsMatrix4()
                    out[gid] = (index[body], X[:3, :3].copy(), X[:3, 3].copy())
            return out

        return self.robot.cached(("world.geometry_frames", tuple(link_names)), make)

    def _pair_at(self, r, R, p, frames) -> SelfPair:
        b = self._body_of
        w = partial(_drake_witness, r, R, p, frames)
        return LazySelfPair(b.get(r.id_A, "?"), b.get(r.id_B, "?"), r.distance, w)

    def point_jacobian(self, body_name: str, p_W: np.ndarray) -> np.ndarray:
        """(3, nq) d p_W / d q of a point fixed to a body at the last set configuration."""
        from pydrake.multibody.tree import JacobianWrtVariable

        body = self.plant.GetBodyByName(body_name, self.instance)
        X_WB = body.EvalPoseInWorld(self.plant_context)
        p_BQ = X_WB.inverse().multiply(np.asarray(p_W, float))
        return self.plant.CalcJacobianTranslationalVelocity(
            self.plant_context,
            JacobianWrtVariable.kQDot,
            body.body_frame(),
            p_BQ,
            self.plant.world_frame(),
            self.plant.world_frame(),
        )

    def _pair(self, qo, r) -> SelfPair:
        X_WA = qo.GetPoseInWorld(r.id_A)
        X_WB = qo.GetPoseInWorld(r.id_B)
        return SelfPair(
            self._body_of.get(r.id_A, "?"),
            self._body_of.get(r.id_B, "?"),
            float(r.distance),
            X_WA.multiply(r.p_ACa),
            X_WB.multiply(r.p_BCb),
            np.asarray(r.nhat_BA_W, float).reshape(3),
        )
