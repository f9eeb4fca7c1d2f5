"""Planner mode of the spline IK: :func:`solve` (one posture for a tcp target) and
:func:`solve_candidates` (several distinct free postures, nearest the current one first).

Verdicts, and what each rests on:

* ``ok``: forward kinematics puts the tcp within ``tcp_tol_m`` of the target (and the gripper
  axis within the approach tolerance), the posture lies in the plant's box
  (``robot.limit_violation(q) == 0``) and the free check passes (the world's, or self and
  floor without one);
* ``unreachable``: the target lies outside an outer bound of the free joints' reach
  (:mod:`flexdrake.ik.reach`), a proof from the geometry;
* ``colliding``: postures reaching the target were found, but none is free (contacts named);
* ``failed``: nothing found after restarts from diverse seeds; nothing proven.

Attempts: with a ``q_seed`` (a warm start) first its Newton projection onto the target
(:mod:`flexdrake.ik.newton`), then SNOPT from it; when both fail, the cold sequence: the
geometric seed, then random seeds (deterministic: ``config.random_seed``), each colliding
attempt teaching the next ones what to keep clear of (without a world: Drake distance
constraints on the robot's colliding shape pairs and floor constraints on the shapes found
low; with one: the world's clearance linearised at the colliding posture). A cold solve runs
the same cold sequence, so a warm start may be faster, never worse.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from flexdrake.errors import InputError
from flexdrake.ik import seeds
from flexdrake.ik.chain import arm_chain
from flexdrake.ik.config import IkConfig, IkResult
from flexdrake.ik.free import free_check
from flexdrake.ik.program import Problem, solve_program, target_program
from flexdrake.ik.reach import reach_bound
from flexdrake.ik.spline import fit_curve
from flexdrake.ik.targets import _angle, _vec3, q_start, unit_approach
from flexdrake.nurbs import NurbsCurve
from flexdrake.results import Status

_REACH_TOL_M = 1e-9  # float noise on the bound; the bound itself is exact geometry


def fit_result_curve(chain, q, cfg):
    """(NurbsCurve, rms m) fitted to the joint origins of q (fast path of ``fit_curve``)."""
    from flexdrake.ik.curvefit import fit_points

    s = chain.arc
    n = min(cfg.n_controllers, len(s))
    deg = min(cfg.curve_degree, n - 1)
    P, U, rms = fit_points(chain.origins_W(q), s, n, deg)
    return NurbsCurve(P, degree=deg, knots=U), rms


class _Task:
    """One target: everything the attempts share."""

    def __init__(self, robot, target_p_W, approach, q_seed, cfg, world, extra):
        self.robot = robot
        self.cfg = cfg
        self.chain = chain = arm_chain(robot)
        self.target = _vec3(target_p_W, "target_p_W")
        self.app = unit_approach(approach)
        self.app_tol = float(np.deg2rad(cfg.approach_tol_deg))
        self.q_given = q_start(robot, chain, q_seed)
        self.warm = q_seed is not None
        self.free = chain.free_mask(cfg.free_joints, cfg.move_base)
        default = np.asarray(robot.q_default(), dtype=float)
        self.q_cold = chain.project(np.where(self.free, default, self.q_given))
        self.world = world
        self.extra = extra
        self.attempts = 0
        self.avoid_self: set = set()  # pairs learnt from colliding attempts: constrained next
        self.avoid_floor: set = set()  # geometry ids found below the floor plane
        self.cuts: list = []  # world clearance linearisations (g (nq,), lower bound) of an attempt
        self.best_fail = None  # (err + aerr, q, err, aerr, solver, why)
        self.colliding = []  # (clearance, q, err, aerr, solver, verdict)

    def program(self, q_init, q_ref, solver):
        """Solve one program from q_init; returns the candidate q (within the box)."""
        prob = Problem(
            q_init=q_init,
            free=self.free,
            q_ref=q_ref,
            target_p_W=self.target,
            approach=self.app,
            approach_tol_rad=self.app_tol,
            extra=self.extra,
        )
        if self.extra is None and not (self.avoid_self or self.avoid_floor or self.cuts):
            q, _ = target_program(self.chain).solve(self.cfg, prob, solver)
            xok = True
        else:
            prob.extra = self._hook
            prob.quick = bool(self.avoid_self or self.avoid_floor or self.cuts)
            q, _, xok = solve_program(self.chain, self.cfg, prob, solver)
        self.attempts += 1
        return self.chain.project(np.where(self.free, q, self.q_given)), xok

    def attempt_newton(self, q_init, q_ref):
        """The fast path (:mod:`flexdrake.ik.newton`) from a seed, checked as every attempt
        (an approach too: the projection keeps no axis, the check does)."""
        from flexdrake.ik.newton import newton_project
        from flexdrake.ik.program import _posture_hessian

        prob = Problem(q_init=q_init, free=self.free, q_ref=q_ref)
        H, g = _posture_hessian(self.chain, self.cfg, prob)
        W = H + 1e-6 * np.eye(self.chain.nq)
        q, _ = newton_project(
            self.chain,
            q_init,
            self.free,
            self.target,
            W,
            g if self.cfg.newton_optimise else None,
            max_iter=self.cfg.newton_iterations,
        )
        self.attempts += 1
        return self.check(q, True, "newton")

    def _hook(self, ik):
        """Constraints learnt from colliding attempts, then the caller's hook."""
        from flexdrake.ik.free import add_avoidance

        add_avoidance(self.chain, ik, self.cfg, self.avoid_self, self.avoid_floor)
        q = ik.q()
        for g, lb in self.cuts:
            ik.get_mutable_prog().AddLinearConstraint(g[None, :], [lb], [np.inf], q)
        return list(self.extra(ik) or []) if self.extra is not None else []

    def add_cuts(self, q) -> bool:
        """Linearise the world's clearance lower bounds (room and robot-robot parts, each with
        its gradient, ``world.clearance_gradient``) at the colliding posture q: the next
        solve keeps ``c(q) + g (q' - q) >= margin + 1 cm``. False when nothing to cut."""
        cg = self.world.clearance_gradient(q)
        target = float(self.world.margin_m) + 0.01
        added = False
        for c, g in (
            (cg.env_clearance_m, cg.env_gradient),
            (cg.self_clearance_m, cg.self_gradient),
        ):
            g = np.asarray(g, dtype=float) * self.free
            if np.isfinite(c) and c < target and np.linalg.norm(g) > 1e-9:
                self.cuts.append((g, float(g @ q + target - c)))
                added = True
        return added

    def learn(self, verdict) -> None:
        """After a colliding attempt: constrain what collided in the next attempts (without a
        world: the robot's own signed distance, the floor points of the shapes found low)."""
        if self.world is not None:
            return
        self.avoid_self |= set(verdict.self_pairs)
        self.avoid_floor |= set(verdict.floor_hits)

    def score(self, q):
        chain = self.chain
        chain.set_q(q)
        X = chain.tcp_frame.CalcPoseInWorld(chain.context)
        err = float(np.linalg.norm(X.translation() - self.target))
        aerr = _angle(X.rotation().matrix()[:, 2], self.app) if self.app is not None else 0.0
        return err, aerr

    def attempt(self, q_init, q_ref, solver):
        """One solve and its checks: the verdict (ok / colliding / failed) and the posture."""
        q, xok = self.program(q_init, q_ref, solver)
        out = self.check(q, xok, solver)
        if out[0] is not Status.COLLIDING:
            return out
        if self.world is None:
            # Re-solve from the colliding posture with what collided constrained (learnt in
            # check), while new shape pairs or low shapes turn up.
            for _ in range(3):
                known = (len(self.avoid_self), len(self.avoid_floor))
                q, xok = self.program(out[1], q_ref, solver)
                out = self.check(q, xok, solver)
                if out[0] is not Status.COLLIDING:
                    break
                if (len(self.avoid_self), len(self.avoid_floor)) == known:
                    break
            return out
        # In a world: push the posture out along the clearance gradient (cutting planes).
        self.cuts = []
        for _ in range(self.cfg.world_cut_iterations):
            if not self.add_cuts(out[1]):
                break
            q, xok = self.program(out[1], q_ref, solver)
            out = self.check(q, xok, solver)
            if out[0] is not Status.COLLIDING:
                break
        self.cuts = []
        return out

    def check(self, q, xok, solver):
        """The verdict of a candidate posture: reached, within the box, free."""
        err, aerr = self.score(q)
        reached = err <= self.cfg.tcp_tol_m and aerr <= self.app_tol + 1e-4 and xok
        if not reached:
            why = [f"tcp error {err:.2e} m"] if err > self.cfg.tcp_tol_m else []
            if aerr > self.app_tol + 1e-4:
                why.append(f"approach off by {np.rad2deg(aerr):.2f} deg")
            if not xok:
                why.append("extra constraints not met")
            key = (not xok, err + aerr)  # prefer postures that keep the caller's constraints
            if self.best_fail is None or key < self.best_fail[0]:
                self.best_fail = (key, q, err, aerr, solver, ", ".join(why))
            return Status.FAILED, q, err, aerr, None
        verdict = free_check(self.chain, q, self.cfg, self.world)
        if not verdict.free:
            self.colliding.append((verdict.clearance_m, q, err, aerr, solver, verdict))
            self.learn(verdict)
            return Status.COLLIDING, q, err, aerr, verdict
        return Status.OK, q, err, aerr, verdict

    def seed_sequence(self):
        """(name, q_init, q_ref) of every attempt: warm, geometric, random (deterministic)."""
        cfg, chain = self.cfg, self.chain
        newton = self.extra is None and cfg.newton_first
        if self.warm:
            if newton:
                yield "warm-newton", self.q_given, self.q_given
            yield "warm", seeds.unstraighten(chain, chain.project(self.q_given), 0.05), self.q_given
        geo = seeds.geometric_seed(chain, self.q_cold, self.target, self.free, cfg)
        if newton:
            yield "cold-newton", geo, self.q_cold
        yield "geometric", geo, self.q_cold
        rng = np.random.default_rng(cfg.random_seed)
        k = 0
        while True:
            aimed = k % 3 != 2
            yield (
                "random",
                seeds.random_seed(chain, self.q_cold, self.free, rng, self.target, aimed),
                self.q_cold,
            )
            k += 1

    def polish(self, q, q_ref, verdict):
        """A Newton answer whose arm strays from its fitted curve by more than
        ``cfg.polish_rms_m`` is polished: the program from it (a feasible start, so few
        iterations), kept when still ok and closer to its curve.

        Returns (q, err, aerr, verdict, solver, (curve, rms))."""
        fit = fit_result_curve(self.chain, q, self.cfg)
        err, aerr = self.score(q)
        out = (q, err, aerr, verdict, "newton", fit)
        if fit[1] <= self.cfg.polish_rms_m:
            return out
        status, q2, err2, aerr2, verdict2 = self.attempt(q, q_ref, self.cfg.solver)
        if status is Status.OK:
            fit2 = fit_result_curve(self.chain, q2, self.cfg)
            if fit2[1] < fit[1]:
                return q2, err2, aerr2, verdict2, self.cfg.solver, fit2
        return out

    def result(self, status, q, err, aerr, solver, reason, t0, verdict=None, fit=None, **kw):
        curve, rms = fit if fit is not None else fit_result_curve(self.chain, q, self.cfg)
        return IkResult(
            status=status,
            reason=reason,
            q={n: float(v) for n, v in zip(self.chain.names, q, strict=True)},
            q_vector=q,
            tcp_error_m=err,
            curve=curve,
            curve_fit_rms_m=rms,
            solve_time_s=time.perf_counter() - t0,
            approach_error_rad=aerr,
            solver=solver,
            attempts=self.attempts,
            limit_violation=self.chain.limit_violation(q),
            clearance_m=None if verdict is None else _finite(verdict.clearance_m),
            contacts=[] if verdict is None else list(verdict.contacts),
            **kw,
        )


def _finite(v):
    return float(v) if np.isfinite(v) else None


def _config(config, approach_tol_deg) -> IkConfig:
    cfg = config or IkConfig()
    if approach_tol_deg is not None:
        cfg = dataclasses.replace(cfg, approach_tol_deg=float(approach_tol_deg))
    cfg.validate()
    return cfg


def _unreachable(task: _Task, bound, excess, t0) -> IkResult:
    """The proven verdict, with the nearest tcp position a distance-minimising program finds
    (from the geometric seed; it lies inside the bound, so at least ``excess`` away)."""
    chain, cfg = task.chain, task.cfg
    seed = seeds.geometric_seed(chain, task.q_cold, task.target, task.free, cfg)
    prob = Problem(
        q_init=seed,
        free=task.free,
        q_ref=task.q_cold,
        target_p_W=task.target,
        approach=task.app,
        approach_tol_rad=task.app_tol,
        tcp_as_cost=True,
        smooth=False,
        extra=task.extra,
    )
    q, _, _ = solve_program(chain, cfg, prob, cfg.solver)
    task.attempts += 1
    q = chain.project(np.where(task.free, q, task.q_given))
    err, aerr = task.score(q)
    p_near = chain.p_WTcp(q)
    reason = (
        f"target lies {excess:.4f} m outside an outer bound of the free joints' reach "
        f"({bound.describe()}); nearest tcp found {err:.4f} m away"
    )
    return task.result(
        Status.UNREACHABLE,
        q,
        err,
        aerr,
        cfg.solver,
        reason,
        t0,
        nearest_p_W=p_near,
        remaining_distance_m=err,
        reach_excess_m=float(excess),
    )


def solve(
    robot,
    target_p_W,
    approach=None,
    q_seed=None,
    config: IkConfig | None = None,
    extra_constraints=None,
    world=None,
    *,
    approach_tol_deg: float | None = None,
) -> IkResult:
    """Planner mode: reach a tcp target with the arm on a curve of few controllers.

    Parameters
    ----------
    robot : flexdrake.robot.Robot
    target_p_W : (3,) float, metres, tcp target in world
    approach : (3,) float, optional, direction the gripper axis (tcp +z) should point along,
        within ``approach_tol_deg`` (default ``config.approach_tol_deg``)
    q_seed : (nq,) float or dict, optional, a warm start (say the solution of a nearby
        target); joints not free keep its values (default ``robot.q_default()``)
    config : IkConfig, optional
    extra_constraints : callable(ik), optional, adds costs or constraints to each program's
        ``pydrake.multibody.inverse_kinematics.InverseKinematics`` and returns the bindings
        that decide success (the context is the robot's diagram: geometry queries work)
    world : flexdrake.world.World, optional; the posture must be free in it
        (``world.check(q)``). Without one: free of self-collision and above the floor plane.

    Returns
    -------
    IkResult (status ok, unreachable, colliding or failed; see the module docstring)
    """
    t0 = time.perf_counter()
    cfg = _config(config, approach_tol_deg)
    task = _Task(robot, target_p_W, approach, q_seed, cfg, world, extra_constraints)
    bound = reach_bound(task.chain, task.free, task.q_given)
    excess = bound.excess(task.target)
    if excess > _REACH_TOL_M:
        return _unreachable(task, bound, excess, t0)
    n_cold = 0
    reset = False
    for name, q_init, q_ref in task.seed_sequence():
        if not name.startswith("warm") and not reset:
            # the cold sequence, exactly as a cold solve runs it
            task.avoid_self, task.avoid_floor, reset = set(), set(), True
        if name in ("geometric", "random"):
            if n_cold >= cfg.max_attempts:
                break
            n_cold += 1
        last = n_cold == cfg.max_attempts
        solver = cfg.fallback_solver if (last and cfg.fallback_solver) else cfg.solver
        if name.endswith("newton"):
            status, q, err, aerr, verdict = task.attempt_newton(q_init, q_ref)
            solver = "newton"
        else:
            status, q, err, aerr, verdict = task.attempt(q_init, q_ref, solver)
        if status is Status.OK:
            fit = None
            if solver == "newton":
                q, err, aerr, verdict, solver, fit = task.polish(q, q_ref, verdict)
            if cfg.refine_on_curve:
                q, err, aerr = _refine(task, q, err, aerr, solver)
                fit = None
            return task.result(
                Status.OK,
                q,
                err,
                aerr,
                solver,
                "",
                t0,
                verdict,
                fit=fit,
                reach_excess_m=float(excess),
                warm=name.startswith("warm"),
            )
    return _not_found(task, excess, t0)


def _not_found(task: _Task, excess, t0) -> IkResult:
    if task.colliding:
        _, q, err, aerr, solver, verdict = max(task.colliding, key=lambda c: c[0])
        reason = (
            f"{len(task.colliding)} posture(s) reach the target, none free after "
            f"{task.attempts} attempts; the clearest: {verdict.reason}"
        )
        return task.result(
            Status.COLLIDING,
            q,
            err,
            aerr,
            solver,
            reason,
            t0,
            verdict,
            remaining_distance_m=0.0,
            reach_excess_m=float(excess),
        )
    _, q, err, aerr, solver, why = task.best_fail
    reason = (
        f"no posture found after {task.attempts} attempts from diverse seeds ({why}); the "
        f"target lies inside the outer reach bound, so it is not proven unreachable"
    )
    return task.result(
        Status.FAILED,
        q,
        err,
        aerr,
        solver,
        reason,
        t0,
        remaining_distance_m=err,
        reach_excess_m=float(excess),
    )


def _refine(task: _Task, q, err, aerr, solver):
    """Re-pose the arm with its joint origins on the fitted curve (kept when still ok and the
    fit is no worse)."""
    chain, cfg = task.chain, task.cfg
    curve, rms = fit_curve(chain, q, cfg.n_controllers, cfg.curve_degree)
    prob = Problem(
        q_init=q,
        free=task.free,
        q_ref=q,
        target_p_W=task.target,
        approach=task.app,
        approach_tol_rad=task.app_tol,
        point_targets=curve.point_at_length(chain.arc),
        smooth=False,
        extra=task.extra,
    )
    q2, _, xok = solve_program(chain, cfg, prob, solver)
    task.attempts += 1
    q2 = chain.project(np.where(task.free, q2, task.q_given))
    err2, aerr2 = task.score(q2)
    ok = err2 <= cfg.tcp_tol_m and aerr2 <= task.app_tol + 1e-4 and xok
    if ok and free_check(chain, q2, cfg, task.world).free:
        _, rms2 = fit_curve(chain, q2, cfg.n_controllers, cfg.curve_degree)
        if rms2 <= rms:
            return q2, err2, aerr2
    return q, err, aerr


def solve_candidates(
    robot,
    target_p_W,
    *,
    approach=None,
    approach_tol_deg: float | None = None,
    q_seed,
    world=None,
    n: int = 4,
    config: IkConfig | None = None,
    min_separation_rad: float = 0.1,
    max_attempts: int | None = None,
) -> list[IkResult]:
    """Up to ``n`` distinct ok postures for one target, nearest ``q_seed`` first.

    Seeds: ``q_seed`` (warm), the geometric seed, then random seeds, as :func:`solve`, for up
    to ``max_attempts`` solves (default ``3 n + config.max_attempts``). Two postures are
    distinct when some free position differs by more than ``min_separation_rad`` (rad, or m
    for lengths). Distance to ``q_seed``: Euclidean over the free positions.

    Returns
    -------
    list[IkResult], every one ok (free in ``world``, or self- and floor-free without one);
    empty when none was found (:func:`solve` gives the verdict and its reason)
    """
    t0 = time.perf_counter()
    cfg = _config(config, approach_tol_deg)
    if not isinstance(n, int) or n < 1:
        raise InputError(f"n: expected a positive integer, got {n!r}")
    task = _Task(robot, target_p_W, approach, q_seed, cfg, world, None)
    bound = reach_bound(task.chain, task.free, task.q_given)
    excess = bound.excess(task.target)
    if excess > _REACH_TOL_M:
        return []
    budget = max_attempts if max_attempts is not None else 3 * n + cfg.max_attempts
    found: list[IkResult] = []
    free = task.free
    for name, q_init, q_ref in task.seed_sequence():
        if task.attempts >= budget or len(found) >= n:
            break
        if name.endswith("newton"):
            status, q, err, aerr, verdict = task.attempt_newton(q_init, q_ref)
        else:
            status, q, err, aerr, verdict = task.attempt(q_init, q_ref, cfg.solver)
        if status is not Status.OK:
            continue
        if any(np.max(np.abs(q[free] - r.q_vector[free])) <= min_separation_rad for r in found):
            continue
        found.append(
            task.result(
                Status.OK,
                q,
                err,
                aerr,
                "newton" if name.endswith("newton") else cfg.solver,
                "",
                t0,
                verdict,
                reach_excess_m=float(excess),
                warm=name.startswith("warm"),
            )
        )
    d = [float(np.linalg.norm(r.q_vector[free] - task.q_given[free])) for r in found]
    return [found[i] for i in np.argsort(d, kind="stable")]
