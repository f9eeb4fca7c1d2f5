"""Configuration and result types of the spline IK."""

import dataclasses
from dataclasses import dataclass, field

import numpy as np

STATUSES = ("solved", "unreachable", "failed")
SOLVERS = ("snopt", "ipopt")


def _default_free_joints() -> list[str]:
    return ["swing1", "swing2", "arm*", "swing3", "suspension", "turn2"]


@dataclass
class IkConfig:
    """Which joints the IK may move, and how it solves.

    Attributes
    ----------
    free_joints : list[str], fnmatch patterns on joint or position names. The crawler, turn1
        and the gripper jaws stay at their seed values unless named here.
    move_base : bool, also free the crawler (planar x, y, yaw) and turn1
    n_controllers : int, 3..5, control points of the curve the arm follows (mode a)
    curve_degree : int, degree of that curve (capped at n_controllers - 1)
    approach_tol_deg : float, degrees, gripper axis within this angle of ``approach``
    solver : "snopt" or "ipopt", the first solver tried
    fallback_solver : "snopt", "ipopt" or "" (none): tried on the last attempt
    tcp_tol_m : float, metres, largest tcp error that counts as reached
    max_attempts : int, restarts from other seeds before giving up
    refine_on_curve : bool, after the first solve fit the curve and re-pose the arm on it
        (joint origins on the curve at their arc lengths); off = report the fit only
    smooth_weight : float, 1/rad^2, cost on the bend change between neighbouring joints
    bend_weight : float, 1/rad^2, cost on each joint's bend
    posture_weight : float, 1/rad^2 (or 1/m^2), pull of the free joints toward the seed
    curve_weight : float, 1/m^2, cost on each joint origin's distance to the curve
    seed_bend_rad : float, rad, bend given to an exactly straight arm before solving
    random_seed : int, for the restarts (solves are deterministic)
    """

    free_joints: list[str] = field(default_factory=_default_free_joints)
    move_base: bool = False
    n_controllers: int = 4
    curve_degree: int = 3
    approach_tol_deg: float = 5.0
    solver: str = "snopt"
    fallback_solver: str = "ipopt"
    tcp_tol_m: float = 1e-4
    max_attempts: int = 6
    refine_on_curve: bool = True
    smooth_weight: float = 1.0
    bend_weight: float = 0.05
    posture_weight: float = 0.01
    curve_weight: float = 100.0
    seed_bend_rad: float = 0.05
    random_seed: int = 0


@dataclass
class IkResult:
    """Outcome of one IK solve.

    Attributes
    ----------
    status : "solved", "unreachable" or "failed"
    reason : str, why (empty when solved)
    q : dict[str, float], SI, keyed by Drake's position names
    q_vector : (nq,) float, the same as a vector
    tcp_error_m : float, metres, |p_WTcp(q) - target|
    curve : NurbsCurve or None, the curve the arm follows (world frame, from the arm root)
    curve_fit_rms_m : float, metres, RMS distance of the joint origins to the curve points at
        their arc lengths
    solve_time_s : float, seconds
    nearest_p_W : (3,) float or None, metres, nearest reachable tcp position (unreachable)
    remaining_distance_m : float, metres, distance left to the target (unreachable)
    approach_error_rad : float, rad, angle between the gripper axis and ``approach`` (0 if none)
    solver : str, the solver that produced q
    attempts : int, solves tried
    """

    status: str
    reason: str
    q: dict[str, float]
    q_vector: np.ndarray
    tcp_error_m: float
    curve: object | None = None
    curve_fit_rms_m: float = float("nan")
    solve_time_s: float = 0.0
    nearest_p_W: np.ndarray | None = None
    remaining_distance_m: float = 0.0
    approach_error_rad: float = 0.0
    solver: str = ""
    attempts: int = 0

    @property
    def success(self) -> bool:
        return self.status == "solved"

    def to_dict(self) -> dict:
        """Plain JSON-able dict (arrays as lists, the curve as control points and knots)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "curve":
                v = (
                    None
                    if v is None
                    else {
                        "control_points": v.control_points.tolist(),
                        "weights": v.weights.tolist(),
                        "degree": v.degree,
                        "knots": v.knots.tolist(),
                    }
                )
            elif isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, float) and not np.isfinite(v):
                v = None
            out[f.name] = v
        return out
