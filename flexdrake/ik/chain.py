"""The flexible arm as a chain for spline IK: which position variables are free, where the
universal joints sit, the feasible set (the plant's box of limits, ``robot.limit_violation``),
fast forward kinematics of the joint origins, and the geometric seeds.

Everything here reads the robot through the ``flexdrake.robot`` contract (``robot.plant``,
``robot.arm_joints``, ``robot.arm_arc_lengths``, ``robot.arm_tip_frame``, ``robot.tcp_frame``,
``robot.limit_violation``); it never edits the robot.
"""

from __future__ import annotations

import fnmatch
import weakref

import numpy as np

from flexdrake.errors import InputError, SpecError

_CHAINS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def arm_chain(robot) -> ArmChain:
    """The (cached) :class:`ArmChain` of a robot."""
    try:
        return _CHAINS[robot]
    except (KeyError, TypeError):
        chain = ArmChain(robot)
        try:
            _CHAINS[robot] = chain
        except TypeError:  # robot not weak-referenceable: no cache
            pass
        return chain


class ArmChain:
    """Kinematic facts of the flexible arm, read once from a built robot.

    Attributes
    ----------
    plant : MultibodyPlant
    context : plant Context, private to the IK (the robot's own context is untouched)
    names : list[str], position names
    lower, upper : (nq,) float, position limits
    qx, qy : (n_joints,) int, position indices of each universal joint's two angles
    arc : (n_joints + 1,) float, metres, arc length of each joint origin from the arm root;
        the last entry is the arm tip (swing3 origin)
    seg : (n_joints,) float, metres, segment lengths
    bend : float, rad, the per-axis bend limit of one arm joint
    origin_frames : list of Frame, one per joint origin and the tip
    """

    def __init__(self, robot):
        # A weak proxy: the chain is cached per robot (a WeakKeyDictionary) and must not keep
        # its robot alive.
        try:
            self.robot = weakref.proxy(robot)
        except TypeError:
            self.robot = robot
        plant = robot.plant
        self.plant = plant
        # A private context; inside a copy of the robot's diagram context when there is one,
        # so that geometry queries (e.g. minimum-distance constraints) work in the IK.
        diagram = getattr(robot, "diagram", None)
        if diagram is not None:
            self._root_context = diagram.CreateDefaultContext()
            self.context = plant.GetMyMutableContextFromRoot(self._root_context)
            sg = getattr(robot, "scene_graph", None)
            self.sg_context = (
                sg.GetMyContextFromRoot(self._root_context) if sg is not None else None
            )
        else:
            self.context = plant.CreateDefaultContext()
            self.sg_context = None
        self.nq = plant.num_positions()
        self.names = list(
            plant.GetPositionNames(add_model_instance_prefix=False, always_add_suffix=False)
        )
        self.lower = np.asarray(plant.GetPositionLowerLimits(), dtype=float)
        self.upper = np.asarray(plant.GetPositionUpperLimits(), dtype=float)
        self.joints: dict[str, tuple[int, int]] = {}
        for index in plant.GetJointIndices():
            j = plant.get_joint(index)
            if j.num_positions() > 0:
                self.joints[j.name()] = (j.position_start(), j.num_positions())
        arm = list(robot.arm_joints)
        if not arm:
            raise SpecError("robot.arm_joints: the robot has no flexible-arm joints")
        self.arm_names = [j.name() for j in arm]
        self.qx = np.array([j.position_start() for j in arm])
        self.qy = self.qx + 1
        self.arc = np.asarray(robot.arm_arc_lengths, dtype=float)
        if self.arc.shape != (len(arm) + 1,) or np.any(np.diff(self.arc) <= 0):
            raise SpecError(
                f"robot.arm_arc_lengths: expected {len(arm) + 1} increasing values, got {self.arc}"
            )
        self.seg = np.diff(self.arc)
        self.origin_frames = [j.frame_on_child() for j in arm] + [robot.arm_tip_frame]
        self.parent_frames = [j.frame_on_parent() for j in arm]
        self.tcp_frame = robot.tcp_frame
        self.world = plant.world_frame()
        arm_spec = getattr(getattr(robot, "spec", None), "arm", None)
        bend = getattr(arm_spec, "bend_limit", getattr(arm_spec, "bend_limit_rad", None))
        if bend is None:  # fall back to the box limits of the first joint
            bend = float(min(self.upper[self.qx[0]], -self.lower[self.qx[0]]))
        self.bend = float(bend)

    # -- which variables are free ---------------------------------------------------------
    def free_mask(self, patterns, move_base: bool = False) -> np.ndarray:
        """(nq,) bool: position variables matched by any pattern (fnmatch on joint names or
        position names). ``move_base`` also frees the crawler."""
        cache = self.__dict__.setdefault("_mask_cache", {})
        key = (tuple(patterns), bool(move_base))
        if key not in cache:
            cache[key] = self._free_mask(patterns, move_base)
        return cache[key].copy()

    def _free_mask(self, patterns, move_base: bool) -> np.ndarray:
        mask = np.zeros(self.nq, dtype=bool)
        pats = list(patterns) + (["crawler"] if move_base else [])
        for pat in pats:
            hit = False
            for name, (start, n) in self.joints.items():
                if fnmatch.fnmatchcase(name, pat):
                    mask[start : start + n] = True
                    hit = True
            for i, name in enumerate(self.names):
                if fnmatch.fnmatchcase(name, pat):
                    mask[i] = True
                    hit = True
            if not hit:
                raise InputError(
                    f"free_joints: pattern {pat!r} matches no joint; joints are "
                    f"{sorted(self.joints)}"
                )
        return mask

    # -- kinematics -----------------------------------------------------------------------
    def set_q(self, q) -> None:
        self.plant.SetPositions(self.context, np.asarray(q, dtype=float))

    def origins_W(self, q) -> np.ndarray:
        """Joint origins of the arm (root first, tip last) in world: (n_joints + 1, 3)."""
        self.set_q(q)
        return np.array([f.CalcPoseInWorld(self.context).translation() for f in self.origin_frames])

    def p_WTcp(self, q) -> np.ndarray:
        """(3,) tcp position in world, metres."""
        self.set_q(q)
        return self.tcp_frame.CalcPoseInWorld(self.context).translation().copy()

    def tcp_axis_W(self, q) -> np.ndarray:
        """(3,) gripper axis (tcp +z) in world."""
        self.set_q(q)
        return self.tcp_frame.CalcPoseInWorld(self.context).rotation().matrix()[:, 2].copy()

    def root_axis_W(self, q) -> np.ndarray:
        """(3,) direction of the straight arm at its root (the first joint's parent z)."""
        self.set_q(q)
        return self.parent_frames[0].CalcPoseInWorld(self.context).rotation().matrix()[:, 2].copy()

    # -- limits: the one feasible set ------------------------------------------------------
    def limit_violation(self, q) -> float:
        """``robot.limit_violation(q)``: largest excess over the plant's box (0 within)."""
        return float(self.robot.limit_violation(np.asarray(q, dtype=float)))

    def project(self, q) -> np.ndarray:
        """Clip q into the plant's box of limits (the feasible set)."""
        return np.clip(np.asarray(q, dtype=float), self.lower, self.upper)

    # -- geometric seed from a curve ------------------------------------------------------
    def seed_from_curve(self, curve, q_start) -> np.ndarray:
        """Posture whose joint origins lie on ``curve``, built joint by joint: each next origin
        is where the sphere of the segment length about the current one meets the curve, and
        the universal joint's angles are read from that direction (R_FM = Rx(qx) Ry(qy)).

        Parameters
        ----------
        curve : NurbsCurve in world, starting near the arm root
        q_start : (nq,) float; joints before the arm and after it are kept

        Returns
        -------
        q : (nq,) float, within the limits
        """
        q = np.array(q_start, dtype=float)
        n_s = 400
        L = curve.length()
        s_grid = np.linspace(0.0, L, n_s + 1)
        pts = curve.point_at_length(s_grid)
        end_tangent = curve.derivative(np.array([curve.domain[1]]))[0]
        end_tangent /= max(np.linalg.norm(end_tangent), 1e-12)
        self.set_q(q)
        p = self.origin_frames[0].CalcPoseInWorld(self.context).translation()
        k0 = int(np.argmin(np.linalg.norm(pts - p, axis=1)))
        for i in range(len(self.qx)):
            self.set_q(q)
            X_WF = self.parent_frames[i].CalcPoseInWorld(self.context)
            p = X_WF.translation()
            d = np.linalg.norm(pts[k0:] - p, axis=1)
            beyond = np.nonzero(d >= self.seg[i])[0]
            if beyond.size:
                k = k0 + int(beyond[0])
                # Linear interpolation between grid points for the crossing.
                if k > k0:
                    # Refine inside the grid cell, then interpolate linearly.
                    fine = curve.point_at_length(np.linspace(s_grid[k - 1], s_grid[k], 33))
                    df = np.linalg.norm(fine - p, axis=1)
                    m = int(np.clip(np.searchsorted(df, self.seg[i]), 1, 32))
                    t = (self.seg[i] - df[m - 1]) / max(df[m] - df[m - 1], 1e-12)
                    target = fine[m - 1] + np.clip(t, 0.0, 1.0) * (fine[m] - fine[m - 1])
                else:
                    target = pts[k]
                k0 = k
            else:  # past the curve's end: continue along its end tangent
                e = pts[-1]
                w = e - p
                b = np.dot(w, end_tangent)
                c = np.dot(w, w) - self.seg[i] ** 2
                t = -b + np.sqrt(max(b * b - c, 0.0))
                target = e + t * end_tangent
                k0 = len(pts) - 1
            d_F = X_WF.rotation().inverse().multiply(target - p)
            d_F = d_F / max(np.linalg.norm(d_F), 1e-12)
            # Rx(a) Ry(b) e_z = (sin b, -sin a cos b, cos a cos b)
            q[self.qy[i]] = np.arcsin(np.clip(d_F[0], -1.0, 1.0))
            q[self.qx[i]] = np.arctan2(-d_F[1], d_F[2])
            q = self.project(q)
        return q
