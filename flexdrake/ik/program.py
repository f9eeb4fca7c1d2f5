"""Spline-IK MathematicalPrograms: Drake's InverseKinematics with C++ costs and constraints
only (PositionCost, PositionConstraint, AngleBetweenVectorsConstraint, QuadraticCost,
bounding boxes), solved by SNOPT or IPOPT.

:class:`TargetProgram` is built once per robot and re-used: between solves only its bounds
(the fixed positions, the tcp target), its quadratic cost's coefficients and the initial
guess change (the approach constraint is swapped when given). :func:`solve_program` builds a
one-off program (the interactive mode, caller hooks, the nearest-point search).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flexdrake.errors import InputError

_SOLVER_CACHE: dict[str, object] = {}
QUICK_ITERATIONS = 60


class _QuietDrake:
    """Drake's log below errors during a solve (IPOPT warns when it hits its iteration limit,
    which is a result here, not news for the user)."""

    def __enter__(self):
        import logging

        self.logger = logging.getLogger("drake")
        self.level = self.logger.level
        self.logger.setLevel(logging.ERROR)

    def __exit__(self, *exc):
        self.logger.setLevel(self.level)


def get_solver(name: str, quick: bool = False):
    """A Drake solver by name ("snopt" or "ipopt") and its options. ``quick``: a looser
    optimality tolerance and fewer iterations (feasibility as tight), for the programs with
    collision constraints, where a feasible posture is what is wanted."""
    from pydrake.solvers import IpoptSolver, SnoptSolver, SolverOptions

    key = (name, bool(quick))
    if key not in _SOLVER_CACHE:
        if name == "snopt":
            solver = SnoptSolver()
        elif name == "ipopt":
            solver = IpoptSolver()
        else:
            raise InputError(f"solver: expected 'snopt' or 'ipopt', got {name!r}")
        if not solver.available() or not solver.enabled():
            raise InputError(f"solver: {name!r} is not available in this Drake build")
        options = SolverOptions()
        sid = solver.solver_id()
        if name == "snopt":
            options.SetOption(sid, "Major iterations limit", QUICK_ITERATIONS if quick else 400)
            options.SetOption(sid, "Major optimality tolerance", 1e-3 if quick else 1e-6)
            options.SetOption(sid, "Major feasibility tolerance", 1e-7)
        else:  # tuned as measured in the issue: default IPOPT is slow on this problem
            options.SetOption(sid, "tol", 1e-2 if quick else 1e-4)
            options.SetOption(sid, "acceptable_tol", 1e-2 if quick else 1e-3)
            options.SetOption(sid, "constr_viol_tol", 1e-7)
            options.SetOption(sid, "mu_strategy", "adaptive")
            options.SetOption(sid, "max_iter", QUICK_ITERATIONS if quick else 500)
            options.SetOption(sid, "print_level", 0)
        _SOLVER_CACHE[key] = (solver, options)
    return _SOLVER_CACHE[key]


@dataclass
class Problem:
    """What one program asks.

    Attributes
    ----------
    q_init : (nq,) float, initial guess (and the value of every fixed variable)
    free : (nq,) bool, decision variables that may move
    target_p_W : (3,) float or None, tcp position; a constraint, or a cost if ``tcp_as_cost``
    approach : (3,) float or None, unit gripper-axis direction in world
    approach_tol_rad : float
    point_targets : (n_joints + 1, 3) float or None, joint-origin targets (curve points)
    point_mask : (n_joints + 1,) bool or None, which of those to use
    q_ref : (nq,) float, posture the free joints are pulled toward
    tcp_as_cost : bool, minimise the tcp distance instead of constraining it
    smooth : bool, add the bend-smoothness and bend costs
    extra : callable(ik) or None, adds further costs or constraints to the
        InverseKinematics ``ik`` (e.g. ``ik.AddMinimumDistanceLowerBoundConstraint``) and
        returns the constraint bindings whose satisfaction decides success (or None)
    quick : solve with the quick options (see :func:`get_solver`)
    """

    q_init: np.ndarray
    free: np.ndarray
    q_ref: np.ndarray
    target_p_W: np.ndarray | None = None
    approach: np.ndarray | None = None
    approach_tol_rad: float = 0.0
    point_targets: np.ndarray | None = None
    point_mask: np.ndarray | None = None
    tcp_as_cost: bool = False
    smooth: bool = True
    extra: Callable | None = None
    quick: bool = False


def _posture_hessian(chain, cfg, problem: Problem):
    """Quadratic cost 0.5 q'Hq + g'q on all positions: bend smoothness between neighbouring
    joints, bend, and the pull toward q_ref on free joints."""
    nq = chain.nq
    H = np.zeros((nq, nq))
    g = np.zeros(nq)
    free = problem.free
    if problem.smooth:
        n = len(chain.qx)
        D = np.diff(np.eye(n), axis=0)  # (n-1, n) first differences along the arm
        S = cfg.smooth_weight * D.T @ D + cfg.bend_weight * np.eye(n)
        for idx in (chain.qx, chain.qy):
            H[np.ix_(idx, idx)] += 2.0 * S
    w = np.where(free, cfg.posture_weight, 0.0)
    H += 2.0 * np.diag(w)
    g -= 2.0 * w * problem.q_ref
    return H, g


def solve_program(chain, cfg, problem: Problem, solver_name: str):
    """Build and solve one program.

    Returns
    -------
    q : (nq,) float, the solver's answer (not yet checked)
    solver_ok : bool, the solver's own success flag
    extra_ok : bool, the bindings returned by ``problem.extra`` hold (tolerance 1e-5)
    """
    from pydrake.multibody.inverse_kinematics import InverseKinematics

    plant = chain.plant
    ik = InverseKinematics(plant, chain.context, with_joint_limits=True)
    prog = ik.get_mutable_prog()
    q = ik.q()
    fixed = ~problem.free
    if fixed.any():
        qf = problem.q_init[fixed]
        prog.AddBoundingBoxConstraint(qf, qf, q[fixed])
    H, g = _posture_hessian(chain, cfg, problem)
    prog.AddQuadraticCost(H, g, q, is_convex=True)
    world = chain.world
    zero = np.zeros(3)
    if problem.point_targets is not None:
        C = cfg.curve_weight * np.eye(3)
        mask = problem.point_mask
        for i, frame in enumerate(chain.origin_frames):
            if mask is None or mask[i]:
                ik.AddPositionCost(world, problem.point_targets[i], frame, zero, C)
    if problem.target_p_W is not None:
        p = np.asarray(problem.target_p_W, dtype=float)
        if problem.tcp_as_cost:
            ik.AddPositionCost(world, p, chain.tcp_frame, zero, 1e4 * np.eye(3))
        else:
            ik.AddPositionConstraint(chain.tcp_frame, zero, world, p, p)
    if problem.approach is not None:
        ik.AddAngleBetweenVectorsConstraint(
            world,
            np.asarray(problem.approach, dtype=float),
            chain.tcp_frame,
            np.array([0.0, 0.0, 1.0]),
            0.0,
            problem.approach_tol_rad,
        )
    extra = list((problem.extra(ik) or []) if problem.extra is not None else [])
    solver, options = get_solver(solver_name, problem.quick)
    q0 = np.clip(problem.q_init, chain.lower, chain.upper)
    if prog.num_vars() > len(q0):  # the hook added variables: start them at zero
        x0 = np.zeros(prog.num_vars())
        x0[prog.FindDecisionVariableIndices(q)] = q0
        q0 = x0
    with _QuietDrake():
        result = solver.Solve(prog, q0, options)
    extra_ok = not extra or bool(prog.CheckSatisfied(extra, result.get_x_val(), 1e-5))
    return np.asarray(result.GetSolution(q), dtype=float), bool(result.is_success()), extra_ok


class TargetProgram:
    """The planner mode's program, built once: tcp PositionConstraint, joint limits, a box on
    every position (fixed positions pinned by it), the quadratic posture cost, and an optional
    approach constraint. :meth:`solve` changes bounds, coefficients and the initial guess."""

    def __init__(self, chain):
        from pydrake.multibody.inverse_kinematics import InverseKinematics

        self.chain = chain
        self.ik = InverseKinematics(chain.plant, chain.context, with_joint_limits=True)
        self.prog = self.ik.get_mutable_prog()
        self.q = self.ik.q()
        lo = np.where(np.isfinite(chain.lower), chain.lower, -1e6)
        hi = np.where(np.isfinite(chain.upper), chain.upper, 1e6)
        self.box = self.prog.AddBoundingBoxConstraint(lo, hi, self.q)
        self.cost = self.prog.AddQuadraticCost(
            np.eye(chain.nq), np.zeros(chain.nq), self.q, is_convex=True
        )
        zero = np.zeros(3)
        self.pos = self.ik.AddPositionConstraint(chain.tcp_frame, zero, chain.world, zero, zero)
        self.approach = None
        self._approach_key = None
        self._cost_key = None

    def solve(self, cfg, problem: Problem, solver_name: str):
        """Returns (q (nq,), solver_ok) as :func:`solve_program` (no hooks here)."""
        chain = self.chain
        fixed = ~problem.free
        lo = np.where(np.isfinite(chain.lower), chain.lower, -1e6)
        hi = np.where(np.isfinite(chain.upper), chain.upper, 1e6)
        lo = np.where(fixed, problem.q_init, lo)
        hi = np.where(fixed, problem.q_init, hi)
        self.box.evaluator().set_bounds(lo, hi)
        key = (problem.free.tobytes(), problem.q_ref.tobytes(), problem.smooth)
        if key != self._cost_key:
            H, g = _posture_hessian(chain, cfg, problem)
            self.cost.evaluator().UpdateCoefficients(H, g, 0.0, is_convex=True)
            self._cost_key = key
        p = np.asarray(problem.target_p_W, dtype=float)
        self.pos.evaluator().set_bounds(p, p)
        akey = (
            None
            if problem.approach is None
            else (np.asarray(problem.approach, float).tobytes(), problem.approach_tol_rad)
        )
        if akey != self._approach_key:
            if self.approach is not None:
                self.prog.RemoveConstraint(self.approach)
                self.approach = None
            if problem.approach is not None:
                self.approach = self.ik.AddAngleBetweenVectorsConstraint(
                    chain.world,
                    np.asarray(problem.approach, dtype=float),
                    chain.tcp_frame,
                    np.array([0.0, 0.0, 1.0]),
                    0.0,
                    problem.approach_tol_rad,
                )
            self._approach_key = akey
        solver, options = get_solver(solver_name)
        q0 = np.clip(problem.q_init, lo, hi)
        with _QuietDrake():
            result = solver.Solve(self.prog, q0, options)
        return np.asarray(result.GetSolution(self.q), dtype=float), bool(result.is_success())


def target_program(chain) -> TargetProgram:
    """The chain's (cached) :class:`TargetProgram`."""
    prog = getattr(chain, "_target_program", None)
    if prog is None:
        prog = chain._target_program = TargetProgram(chain)
    return prog
