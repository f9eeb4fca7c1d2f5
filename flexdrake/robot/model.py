"""The robot as a Drake MultibodyPlant: :func:`add_robot` into any plant, :func:`build` a
stand-alone one, and :class:`Robot`, which holds it with its joint table and forward kinematics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import InputError
from flexdrake.robot.description import Description, describe
from flexdrake.robot.operations import Part, part_of_position, parts_table
from flexdrake.robot.sdformat import generate_sdf
from flexdrake.robot.spec import RobotSpec, load_spec


@dataclass
class JointInfo:
    """One joint of the robot. Lists hold one entry per position, SI units.

    positions : Drake's position names for the joint (``arm0_qx``, ``arm0_qy``, ...)
    part : the console part(s) that drive each position (``"+part/-part"``)
    """

    name: str
    type: str
    positions: list[str]
    lower: list[float]
    upper: list[float]
    rate: list[float]
    accel: list[float]
    part: list[str]

    def to_json(self) -> dict:
        def clean(values):
            return [v if math.isfinite(v) else None for v in values]

        return {
            "name": self.name,
            "type": self.type,
            "positions": self.positions,
            "lower": clean(self.lower),
            "upper": clean(self.upper),
            "rate": self.rate,
            "accel": self.accel,
            "part": self.part,
        }


def add_robot(
    plant,
    spec: RobotSpec | None = None,
    *,
    model_name: str | None = None,
    description: Description | None = None,
):
    """Parse the robot into ``plant`` (not yet finalized) and set every joint's position,
    velocity and acceleration limits from ``spec`` (Drake ignores SDFormat limits on universal
    and planar joints). ``description``: ``describe(spec)`` when already made (it is
    computed once otherwise). Returns the ModelInstanceIndex."""
    from pydrake.multibody.parsing import Parser

    spec = spec or load_spec()
    desc = description if description is not None else describe(spec)
    text = generate_sdf(spec, description=desc)
    if model_name is not None:
        text = text.replace(f"<model name='{spec.name}'>", f"<model name='{model_name}'>", 1)
    parser = Parser(plant)
    (instance,) = parser.AddModelsFromString(text, "sdf")
    for j in desc.joints:
        joint = plant.GetJointByName(j.name, instance)
        joint.set_position_limits(np.array(j.lower), np.array(j.upper))
        joint.set_velocity_limits(-np.array(j.rate), np.array(j.rate))
        joint.set_acceleration_limits(-np.array(j.accel), np.array(j.accel))
    return instance


class Robot:
    """The robot in a finalized MultibodyPlant with its SceneGraph, built once by
    :func:`build` and passed along (IK, world, planner, viz): nothing downstream rebuilds
    a plant or re-derives the robot from its spec.

    Attributes
    ----------
    spec : RobotSpec
    description : :class:`flexdrake.robot.description.Description`, ``describe(spec)``
        computed once: links (poses at q = 0, visual and collision shapes), joints, frames
    plant, scene_graph, diagram : the Drake systems, THE plant of record (its SceneGraph
        holds the robot's collision primitives, so robot self-collision is Drake's own
        query); ``context`` is the diagram's context and ``plant_context`` the plant's
        subcontext (used by the helpers below; not for other threads: see
        :meth:`new_context`).
    instance : ModelInstanceIndex of the robot
    position_names : list[str], ``plant.GetPositionNames(add_model_instance_prefix=False,
        always_add_suffix=False)`` for the robot's model instance
    joints : list[JointInfo], in position order
    parts : dict[str, Part], the console's operation parts
    q_lower, q_upper, v_max, a_max : (nq,) float, SI
    tcp_frame : the ``tcp`` Frame (grasp point between the jaws; +z is the gripper axis)
    arm_joints : list of the flexible arm's UniversalJoints, root to tip
    arm_root_frame, arm_tip_frame : frames at the first flexible joint and at swing3
    arm_arc_lengths : (n_arm + 1,) float, m; arc length of each flexible joint origin from the
        arm root, and last the arm's straight length (to swing3)
    """

    def __init__(
        self,
        spec: RobotSpec,
        plant,
        scene_graph,
        diagram,
        instance,
        description: Description | None = None,
    ):
        self.spec = spec
        self.description = description if description is not None else describe(spec)
        self._cache: dict = {}
        self.plant, self.scene_graph, self.diagram = plant, scene_graph, diagram
        self.instance = instance
        self.context = diagram.CreateDefaultContext() if diagram is not None else None
        self.plant_context = (
            plant.GetMyMutableContextFromRoot(self.context)
            if self.context is not None
            else plant.CreateDefaultContext()
        )
        names = plant.GetPositionNames(
            instance, add_model_instance_prefix=False, always_add_suffix=False
        )
        self.position_names: list[str] = list(names)
        self._index = {n: i for i, n in enumerate(self.position_names)}
        self.nq = len(self.position_names)
        if plant.num_positions() != self.nq:
            raise InputError("Robot: the plant holds other models' positions; use World instead")
        self.parts: dict[str, Part] = parts_table(spec.arm.n_joints)
        self.joints: list[JointInfo] = []
        for j in self.description.joints:
            joint = plant.GetJointByName(j.name, instance)
            start = joint.position_start()
            pos = self.position_names[start : start + joint.num_positions()]
            self.joints.append(
                JointInfo(
                    j.name,
                    joint.type_name(),
                    pos,
                    list(map(float, joint.position_lower_limits())),
                    list(map(float, joint.position_upper_limits())),
                    list(map(float, joint.velocity_upper_limits())),
                    list(map(float, joint.acceleration_upper_limits())),
                    [part_of_position(self.parts, p) for p in pos],
                )
            )
        self.q_lower = plant.GetPositionLowerLimits()
        self.q_upper = plant.GetPositionUpperLimits()
        self.v_max = plant.GetVelocityUpperLimits()
        self.a_max = plant.GetAccelerationUpperLimits()
        self.tcp_frame = plant.GetFrameByName("tcp", instance)
        self.arm_joints = [
            plant.GetJointByName(f"arm{i}", instance) for i in range(spec.arm.n_joints)
        ]
        self.arm_root_frame = self.arm_joints[0].frame_on_child()
        self.arm_tip_frame = plant.GetJointByName("swing3", instance).frame_on_child()
        self.arm_arc_lengths = np.concatenate([[0.0], np.cumsum(spec.arm.segment_lengths())])

    # -- derived data, made once per robot --------------------------------------------------
    def cached(self, key, make):
        """``make()`` the first time ``key`` (hashable) is asked for, then the same object:
        later stages keep what they derive from this robot here (the world its vectorised
        kinematics, collision shapes and sphere trees), so that several worlds, planners
        and views of one robot share them."""
        try:
            return self._cache[key]
        except KeyError:
            value = self._cache[key] = make()
            return value

    def new_context(self):
        """(context, plant_context): a fresh context of :attr:`diagram` for a caller of
        its own (one per thread: Drake systems are safe to share, contexts are not)."""
        if self.diagram is None:
            raise InputError("Robot: built without a diagram; no SceneGraph context to make")
        context = self.diagram.CreateDefaultContext()
        return context, self.plant.GetMyMutableContextFromRoot(context)

    # -- positions -------------------------------------------------------------------------
    def q_default(self) -> np.ndarray:
        """(nq,) float: zeros (arm straight, crawler at the origin) clipped into the limits."""
        return np.clip(np.zeros(self.nq), self.q_lower, self.q_upper)

    def index(self, position_name: str) -> int:
        try:
            return self._index[position_name]
        except KeyError:
            raise InputError(
                f"unknown position name {position_name!r}; expected one of {self.position_names}"
            ) from None

    def q_from_dict(self, values: dict[str, float], base: np.ndarray | None = None) -> np.ndarray:
        """(nq,) float from a dict keyed by position names; others come from ``base``
        (default :meth:`q_default`)."""
        q = self.q_default() if base is None else self.check_q(base).copy()
        for name, value in values.items():
            q[self.index(name)] = float(value)
        return self.check_q(q)

    def q_to_dict(self, q) -> dict[str, float]:
        q = self.check_q(q)
        return {n: float(v) for n, v in zip(self.position_names, q, strict=True)}

    def check_q(self, q, name: str = "q") -> np.ndarray:
        """``q`` as a (nq,) float array; InputError on a wrong length or a non-finite entry."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.nq,):
            raise InputError(f"{name}: expected shape ({self.nq},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            bad = [self.position_names[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise InputError(f"{name}: non-finite values for {bad}")
        return q

    # -- the one feasible set ---------------------------------------------------------------
    def limit_violation(self, q) -> float | np.ndarray:
        """How far ``q`` lies outside the robot's feasible set (0 inside).

        The feasible set is the plant's box of position limits, the same as the spec's, as
        ``model info --json`` prints and as the IK, the planners and every sampler use: each
        flexible joint bends at most ``bend_limit_deg`` per axis (22.5 deg), so a set of two
        bends 45 deg per axis and the arm 90 deg.

        q : (nq,) or (m, nq) float, SI
        Returns a float (rad or m, the largest excess over all positions) for one
        configuration, or an (m,) float array for m of them.
        """
        Q = np.asarray(q, dtype=float)
        if Q.shape[-1:] != (self.nq,) or Q.ndim not in (1, 2):
            raise InputError(f"q: expected shape ({self.nq},) or (m, {self.nq}), got {Q.shape}")
        excess = np.maximum(self.q_lower - Q, Q - self.q_upper)
        v = np.maximum(excess.max(axis=-1), 0.0)
        v = np.where(np.isfinite(Q).all(axis=-1), v, np.inf)
        return float(v) if Q.ndim == 1 else v

    def limit_problems(self, q, tol: float = 1e-9) -> list[str]:
        """One line per position of ``q`` (nq,) outside its limits, naming the position, its
        value and the limit (angles in degrees, as a person reads them); [] inside."""
        q = np.asarray(q, dtype=float).reshape(-1)
        out = []
        angular = self.angular_mask()
        for i, name in enumerate(self.position_names):
            v, lo, hi = q[i], self.q_lower[i], self.q_upper[i]
            if not np.isfinite(v):
                out.append(f"{name} = {v}: not a finite number")
            elif v < lo - tol or v > hi + tol:
                if angular[i]:
                    out.append(
                        f"{name} = {v:.6g} rad ({math.degrees(v):.4g} deg) is outside "
                        f"[{math.degrees(lo):.4g}, {math.degrees(hi):.4g}] deg"
                    )
                else:
                    out.append(f"{name} = {v:.6g} m is outside [{lo:.4g}, {hi:.4g}] m")
        return out

    def angular_mask(self) -> np.ndarray:
        """(nq,) bool: True for positions in radians, False for lengths in metres."""
        mask = np.ones(self.nq, bool)
        for j in self.joints:
            for k, p in enumerate(j.positions):
                linear = j.type == "prismatic" or (j.type == "planar" and k < 2)
                mask[self._index[p]] = not linear
        return mask

    def within_limits(self, q, tol: float = 1e-9) -> bool:
        return bool(self.limit_violation(self.check_q(q)) <= tol)

    # -- kinematics ------------------------------------------------------------------------
    def set_q(self, q) -> None:
        self.plant.SetPositions(self.plant_context, self.check_q(q))

    def X_WF(self, q, frame):
        """Pose (RigidTransform) of ``frame`` in world at ``q``."""
        self.set_q(q)
        return frame.CalcPoseInWorld(self.plant_context)

    def X_WTcp(self, q):
        """Pose (RigidTransform) of the tcp frame in world at ``q``."""
        return self.X_WF(q, self.tcp_frame)

    def p_WTcp(self, q) -> np.ndarray:
        """(3,) float, m: tcp position in world at ``q``."""
        return self.X_WTcp(q).translation().copy()

    def p_WTcp_many(self, Q) -> np.ndarray:
        """(m, 3) float, m: tcp positions for each row of Q (m, nq)."""
        Q = np.atleast_2d(np.asarray(Q, float))
        return np.array([self.p_WTcp(q) for q in Q]).reshape(-1, 3)

    def arm_points_W(self, q) -> np.ndarray:
        """(n_arm + 1, 3) float, m: world positions of the flexible joints' origins and swing3."""
        self.set_q(q)
        frames = [j.frame_on_child() for j in self.arm_joints] + [self.arm_tip_frame]
        return np.array([f.CalcPoseInWorld(self.plant_context).translation() for f in frames])

    def random_q(self, rng: np.random.Generator, base_range_m: float = 0.0) -> np.ndarray:
        """(nq,) float: uniform within the limits; crawler x, y within +-base_range_m, yaw any."""
        lo, hi = self.q_lower.copy(), self.q_upper.copy()
        for name, r in (
            ("crawler_x", base_range_m),
            ("crawler_y", base_range_m),
            ("crawler_qz", math.pi),
        ):
            lo[self.index(name)], hi[self.index(name)] = -r, r
        return rng.uniform(lo, hi)


@dataclass
class BuildOptions:
    """How :func:`build` makes the diagram."""

    time_step: float = 0.0
    with_scene_graph: bool = True
    extra: dict = field(default_factory=dict)


def build(spec: RobotSpec | None = None, options: BuildOptions | None = None) -> Robot:
    """Build the robot alone: MultibodyPlant + SceneGraph in a Diagram, finalized.

    spec : RobotSpec, default :func:`load_spec` (``models/flexarm.yaml``)
    """
    from pydrake.multibody.plant import AddMultibodyPlantSceneGraph
    from pydrake.systems.framework import DiagramBuilder

    spec = spec or load_spec()
    options = options or BuildOptions()
    description = describe(spec)
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, options.time_step)
    instance = add_robot(plant, spec, description=description)
    plant.Finalize()
    diagram = builder.Build()
    return Robot(spec, plant, scene_graph, diagram, instance, description)
