"""Spline inverse kinematics: the flexible arm follows a NURBS curve, posed as a Drake
MathematicalProgram.

``solve(robot, target_p_W, approach=None, q_seed=None, config=None)`` is the planner's mode
(find a curve with few controllers and the posture on it); ``follow(robot, curve, ...)`` is the
interactive mode (the arm follows controllers a user moved). Both return an :class:`IkResult`.
"""

from flexdrake.ik.config import IkConfig, IkResult
from flexdrake.ik.spline import fit_curve, follow, solve

__all__ = ["IkConfig", "IkResult", "fit_curve", "follow", "solve"]
