"""Configuration and result types of the spline IK."""

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import SpecError
from flexdrake.results import Result, Status

SOLVERS = ("snopt", "ipopt")
N_CONTROLLERS = (3, 8)  # the valid range of IkConfig.n_controllers (and of ik --controllers)


def _default_free_joints() -> list[str]:
    return ["turn1", "swing1", "swing2", "arm*", "swing3", "suspension", "turn2"]


@dataclass
class IkConfig:
    """Which joints the IK may move, and how it solves.

    Attributes
    ----------
    free_joints : list[str], fnmatch patterns on joint or position names. The crawler and the
        gripper jaws stay at their seed values unless named here (the column's turn1 is free).
    move_base : bool, also free the crawler (planar x, y, yaw)
    n_controllers : int, 3..8, control points of the curve the arm follows (capped at the
        number of arm joint origins)
    curve_degree : int, degree of that curve (capped at n_controllers - 1)
    approach_tol_deg : float, degrees, gripper axis within this angle of ``approach``
    solver : "snopt" or "ipopt", the solver of every attempt but the last
    fallback_solver : "snopt", "ipopt" or "" (none): the solver of the last attempt
    tcp_tol_m : float, metres, largest tcp error that counts as reached
    max_attempts : int, solves from diverse seeds (warm seed, geometric seed, random seeds)
        before giving up with ``failed``
    refine_on_curve : bool, after the solve fit the curve and re-pose the arm on it with a
        second program (measured: the RMS fit changes by < 0.01 mm, the time doubles; off)
    smooth_weight : float, 1/rad^2, cost on the bend change between neighbouring joints
    bend_weight : float, 1/rad^2, cost on each joint's bend
    posture_weight : float, 1/rad^2 (or 1/m^2), pull of the free joints toward the seed
    curve_weight : float, 1/m^2, cost on each joint origin's distance to the curve (follow)
    seed_bend_rad : float, rad, smallest total bend of the geometric seed (never straight)
    random_seed : int, for the restarts (every solve starts from it: deterministic)
    check_self : bool, without a world, reject self-colliding postures (Drake's signed
        distance on the robot's collision shapes, the same query as the world's)
    self_margin_m : float, metres, self clearance below this counts as colliding (the
        world's default margin)
    floor_z_m : float or None, metres, without a world every robot point but the crawler's
        stays at or above this plane; None: no floor check
    world_cut_iterations : int, with a world, re-solves of a colliding attempt, each with the
        world's clearance linearised at the last posture as a constraint
    newton_first : bool, project each seed (the warm one, the geometric one) onto the target
        by Newton steps before solving a program from it (fast; the program when it fails)
    newton_optimise : bool, once on target the Newton steps also descend the posture cost
        (Gauss-Newton SQP on the program's cost). Measured: curve fit median 1.4 -> 1.1 mm,
        cold median 1.8 -> 14 ms under the same load; off
    newton_iterations : int, most Newton steps per projection
    polish_rms_m : float, metres, a Newton answer whose joint origins lie farther (RMS) from
        its fitted curve is polished by the program started from it
    """

    free_joints: list[str] = field(default_factory=_default_free_joints)
    move_base: bool = False
    n_controllers: int = 4
    curve_degree: int = 3
    approach_tol_deg: float = 5.0
    solver: str = "snopt"
    fallback_solver: str = "ipopt"
    tcp_tol_m: float = 1e-4
    max_attempts: int = 8
    refine_on_curve: bool = False
    smooth_weight: float = 1.0
    bend_weight: float = 0.05
    posture_weight: float = 0.01
    curve_weight: float = 100.0
    seed_bend_rad: float = 0.05
    random_seed: int = 0
    check_self: bool = True
    self_margin_m: float = 0.02
    floor_z_m: float | None = 0.0
    world_cut_iterations: int = 4
    newton_first: bool = True
    newton_optimise: bool = False
    newton_iterations: int = 20
    polish_rms_m: float = 0.005

    def validate(self) -> None:
        """SpecError naming ``IkConfig.field = value: expected ...``."""

        def bad(name, expected):
            raise SpecError(f"IkConfig.{name} = {getattr(self, name)!r}: expected {expected}")

        if self.solver not in SOLVERS:
            bad("solver", f"one of {SOLVERS}")
        if self.fallback_solver not in (*SOLVERS, ""):
            bad("fallback_solver", f"one of {SOLVERS} or ''")
        lo, hi = N_CONTROLLERS
        if not isinstance(self.n_controllers, int) or not lo <= self.n_controllers <= hi:
            bad("n_controllers", f"an integer in {lo}..{hi}")
        if not isinstance(self.curve_degree, int) or self.curve_degree < 1:
            bad("curve_degree", "an integer >= 1")
        if not isinstance(self.max_attempts, int) or self.max_attempts < 1:
            bad("max_attempts", "an integer >= 1")
        for name in ("tcp_tol_m",):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                bad(name, "a positive length (m)")
        if not (math.isfinite(self.approach_tol_deg) and 0 <= self.approach_tol_deg <= 180):
            bad("approach_tol_deg", "degrees in 0..180")
        for name in (
            "smooth_weight",
            "bend_weight",
            "posture_weight",
            "curve_weight",
            "seed_bend_rad",
            "self_margin_m",
            "polish_rms_m",
        ):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                bad(name, "a finite value >= 0")
        if self.floor_z_m is not None and not math.isfinite(self.floor_z_m):
            bad("floor_z_m", "a finite height (m) or null")
        if not isinstance(self.free_joints, list) or not all(
            isinstance(p, str) and p for p in self.free_joints
        ):
            bad("free_joints", "a list of joint-name patterns")


def _curve_dict(curve) -> dict | None:
    if curve is None:
        return None
    return {
        "control_points": curve.control_points.tolist(),
        "weights": curve.weights.tolist(),
        "degree": curve.degree,
        "knots": curve.knots.tolist(),
    }


@dataclass
class IkResult(Result):
    """Outcome of one IK solve.

    Attributes
    ----------
    status : Status; ok (target reached within the limits, the posture free), unreachable
        (proven: the target lies outside an outer bound of the free joints' reach), colliding
        (postures that reach the target were found, none free; contacts in ``reason``),
        failed (no posture found after ``attempts`` solves; nothing proven)
    reason : str, why (empty when ok)
    q : dict[str, float], SI, keyed by Drake's position names
    q_vector : (nq,) float, the same as a vector
    tcp_error_m : float, metres, |p_WTcp(q) - target|
    curve : NurbsCurve or None, the curve the arm follows (world frame, from the arm root)
    curve_fit_rms_m : float, metres, RMS distance of the joint origins to the curve points at
        their arc lengths
    solve_time_s : float, seconds
    nearest_p_W : (3,) float or None, metres, nearest tcp position found (unreachable)
    remaining_distance_m : float, metres, distance left to the target (not ok)
    approach_error_rad : float, rad, angle between the gripper axis and ``approach`` (0 if none)
    solver : str, the solver that produced q
    attempts : int, solves tried
    limit_violation : float, ``robot.limit_violation(q)`` (0 within the plant's box)
    clearance_m : float or None, metres, the free check's clearance lower bound (the world's,
        or the self clearance and the floor height without one; capped where the check is)
    contacts : list[str], "link-other" pairs found within the margin (colliding)
    reach_excess_m : float, metres, how far the target lies outside the outer reach bound
        (<= 0: inside, nothing proven)
    warm : bool, the solution came from the given seed (warm start)
    """

    status: Status
    reason: str
    q: dict[str, float]
    q_vector: np.ndarray
    tcp_error_m: float
    curve: object | None = field(default=None, metadata={"json": False})
    curve_fit_rms_m: float = float("nan")
    solve_time_s: float = 0.0
    nearest_p_W: np.ndarray | None = None
    remaining_distance_m: float = 0.0
    approach_error_rad: float = 0.0
    solver: str = ""
    attempts: int = 0
    limit_violation: float = 0.0
    clearance_m: float | None = None
    contacts: list[str] = field(default_factory=list)
    reach_excess_m: float = float("nan")
    warm: bool = False

    @property
    def success(self) -> bool:
        """True when the status is ok."""
        return Status(self.status) is Status.OK

    def extra_dict(self) -> dict:
        return {"curve": _curve_dict(self.curve)}
