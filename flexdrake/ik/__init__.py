"""Spline inverse kinematics: the flexible arm follows a NURBS curve, posed as a Drake
MathematicalProgram.

``solve(robot, target_p_W, approach=None, q_seed=None, config=None, world=None)`` is the
planner's mode (a posture on a curve with few controllers), ``solve_candidates(...)`` gives
several distinct free postures nearest the current one first, and ``follow(robot, curve, ...)``
is the interactive mode (the arm follows controllers a user moved). They return
:class:`IkResult` (``status`` a :class:`flexdrake.results.Status`).
"""

from flexdrake.ik.config import IkConfig, IkResult
from flexdrake.ik.solver import solve, solve_candidates
from flexdrake.ik.spline import fit_curve, follow

__all__ = ["IkConfig", "IkResult", "fit_curve", "follow", "solve", "solve_candidates"]
