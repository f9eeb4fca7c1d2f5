"""Spline IK: the flexible arm follows a NURBS curve.

Two modes:

* :func:`solve` (planner mode): given a tcp target (and optionally an approach direction),
  find a curve with few controllers (3 to 5 control points) and the posture that follows it.
  A geometric seed (a constant-curvature arc aimed at the target, walked joint by joint) avoids
  the straight arm's singularity; a first program reaches the target with a smooth bend; the
  curve is fitted to the joint origins; a second program places every joint origin on the
  curve at its arc length, warm-started, with the target still a hard constraint.
* :func:`follow` (interactive mode): given the controllers a user moved, the arm follows the
  curve (joint origins at their arc lengths), optionally with a tcp target as well.

A target out of reach is a result (``status="unreachable"``) with the nearest reachable tcp
position and the distance left, not an exception.
"""

from __future__ import annotations

import time

import numpy as np

from flexdrake.errors import InputError
from flexdrake.ik.chain import ArmChain, arm_chain
from flexdrake.ik.config import SOLVERS, IkConfig, IkResult
from flexdrake.ik.program import Problem, solve_program
from flexdrake.nurbs import NurbsCurve


def _vec3(x, name: str) -> np.ndarray:
    v = np.asarray(x, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name}: expected 3 finite numbers (metres), got {x!r}")
    return v


def _unit_approach(approach) -> np.ndarray | None:
    """The approach direction as a unit (3,) vector, or None; InputError when zero."""
    if approach is None:
        return None
    app = _vec3(approach, "approach")
    norm = np.linalg.norm(app)
    if norm < 1e-9:
        raise InputError("approach: must be a non-zero direction")
    return app / norm


def _check_config(cfg: IkConfig) -> None:
    if cfg.solver not in SOLVERS:
        raise InputError(f"IkConfig.solver: expected one of {SOLVERS}, got {cfg.solver!r}")
    if cfg.fallback_solver not in (*SOLVERS, ""):
        raise InputError(
            f"IkConfig.fallback_solver: expected one of {SOLVERS} or '', "
            f"got {cfg.fallback_solver!r}"
        )
    if not 3 <= cfg.n_controllers <= 8:
        raise InputError(f"IkConfig.n_controllers: expected 3..8, got {cfg.n_controllers}")
    if cfg.max_attempts < 1:
        raise InputError(f"IkConfig.max_attempts: expected >= 1, got {cfg.max_attempts}")
    if not cfg.tcp_tol_m > 0:
        raise InputError(f"IkConfig.tcp_tol_m: expected > 0, got {cfg.tcp_tol_m}")


def _q_start(robot, chain: ArmChain, q_seed) -> np.ndarray:
    if q_seed is None:
        return np.asarray(robot.q_default(), dtype=float)
    if isinstance(q_seed, dict):
        q = np.asarray(robot.q_default(), dtype=float)
        for k, v in q_seed.items():
            if k not in chain.names:
                raise InputError(f"q_seed: unknown position name {k!r}")
            q[chain.names.index(k)] = float(v)
        return q
    q = np.asarray(q_seed, dtype=float).reshape(-1)
    if q.shape != (chain.nq,) or not np.all(np.isfinite(q)):
        raise InputError(f"q_seed: expected {chain.nq} finite values, got shape {q.shape}")
    return q.copy()


# -- seeds ------------------------------------------------------------------------------------
def arc_curve(p0, t0, toward, length: float, kappa: float, n_controllers: int, degree: int):
    """A constant-curvature arc of ``length`` from p0, tangent t0, bending toward ``toward``,
    as a NurbsCurve with ``n_controllers`` control points (least squares on 40 samples)."""
    t0 = t0 / np.linalg.norm(t0)
    n = toward - np.dot(toward, t0) * t0
    nn = np.linalg.norm(n)
    n = n / nn if nn > 1e-9 else _any_perpendicular(t0)
    s = np.linspace(0.0, length, 40)
    if abs(kappa) < 1e-9:
        pts = p0 + s[:, None] * t0
    else:
        pts = (
            p0
            + (np.sin(kappa * s) / kappa)[:, None] * t0
            + ((1 - np.cos(kappa * s)) / kappa)[:, None] * n
        )
    return NurbsCurve.fit(pts, n_controllers, degree=degree, params=s / length)


def _any_perpendicular(t):
    a = np.array([0.0, 0.0, 1.0]) if abs(t[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    v = np.cross(t, a)
    return v / np.linalg.norm(v)


def _arc_seed(chain: ArmChain, q: np.ndarray, target: np.ndarray, cfg: IkConfig) -> np.ndarray:
    """Bend the arm along the arc (in the plane of the root axis and the target) whose
    continuation by the wrist lands nearest the target, then walk it joint by joint."""
    origins = chain.origins_W(q)
    p0, tip = origins[0], origins[-1]
    t0 = chain.root_axis_W(q)
    L = chain.arc[-1]
    reach = np.linalg.norm(chain.p_WTcp(q) - tip)  # wrist + gripper length as posed
    toward = target - p0
    n = toward - np.dot(toward, t0) * t0
    n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-9 else _any_perpendicular(t0)
    k_max = sum(lim for _, lim in chain.sets) / L
    ks = np.linspace(0.0, k_max, 61)
    th = ks * L
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(ks > 0, np.sin(th) / ks, L)
        b = np.where(ks > 0, (1 - np.cos(th)) / ks, 0.0)
    ends = p0 + a[:, None] * t0 + b[:, None] * n
    tans = np.cos(th)[:, None] * t0 + np.sin(th)[:, None] * n
    tcp = ends + reach * tans
    k = ks[int(np.argmin(np.linalg.norm(tcp - target, axis=1)))]
    k = max(k, cfg.seed_bend_rad * len(chain.qx) / L)  # never exactly straight
    deg = min(cfg.curve_degree, cfg.n_controllers - 1)
    curve = arc_curve(p0, t0, target - p0, L, k, max(cfg.n_controllers, 4), max(deg, 3))
    return chain.seed_from_curve(curve, q)


def _unstraighten(chain: ArmChain, q: np.ndarray, bend: float) -> np.ndarray:
    """An exactly straight arm is a singular start for SNOPT: bend it slightly."""
    q = q.copy()
    if np.all(np.abs(q[chain.qx]) < 1e-6) and np.all(np.abs(q[chain.qy]) < 1e-6):
        q[chain.qy] = bend
    return chain.project(q)


def _random_seed(chain: ArmChain, q: np.ndarray, free: np.ndarray, rng) -> np.ndarray:
    lo = np.where(np.isfinite(chain.lower), chain.lower, q - 1.0)
    hi = np.where(np.isfinite(chain.upper), chain.upper, q + 1.0)
    r = q + 0.5 * (rng.uniform(lo, hi) - q)  # halfway toward a random in-limit posture
    return chain.project(np.where(free, r, q))


# -- checks ---------------------------------------------------------------------------------
def _angle(a, b) -> float:
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def _score(chain, q, target, approach, approach_tol):
    """(tcp error m, approach error rad) of a candidate posture, by forward kinematics."""
    err = float(np.linalg.norm(chain.p_WTcp(q) - target)) if target is not None else 0.0
    aerr = _angle(chain.tcp_axis_W(q), approach) if approach is not None else 0.0
    return err, aerr


def fit_curve(chain: ArmChain, q, n_controllers: int, degree: int, iterations: int = 1):
    """Fit a NurbsCurve with ``n_controllers`` control points to the arm's joint origins, so
    that the curve point at each joint's arc length lies nearest that joint.

    Returns
    -------
    curve : NurbsCurve, starting exactly at the arm root
    rms : float, metres, RMS distance of the origins to the curve at their arc lengths
    """
    P = chain.origins_W(q)
    s = chain.arc
    n_controllers = min(n_controllers, len(s))
    degree = min(degree, n_controllers - 1)
    curve = NurbsCurve.fit(P, n_controllers, degree=degree, params=s / s[-1])
    for _ in range(iterations):
        # Re-parametrise the origins by the fitted curve's own arc length.
        u = np.clip(curve.u_at_length(s), 0.0, 1.0)
        curve = NurbsCurve.fit(P, n_controllers, degree=degree, params=u)
    C = points_at_arc(curve, s)
    rms = float(np.sqrt(np.mean(np.sum((P - C) ** 2, axis=1))))
    return curve, rms


def curve_rms(chain: ArmChain, q, curve: NurbsCurve) -> float:
    """RMS distance, metres, of the joint origins to the curve points at their arc lengths."""
    P = chain.origins_W(q)
    C = points_at_arc(curve, chain.arc)
    return float(np.sqrt(np.mean(np.sum((P - C) ** 2, axis=1))))


def points_at_arc(curve: NurbsCurve, s) -> np.ndarray:
    """Curve points at arc lengths ``s`` (m,) from its start; beyond the curve's end, along
    its end tangent (a curve shorter than the arm leaves the rest of the arm straight).

    Returns
    -------
    points : (m, 3) float, metres
    """
    s = np.asarray(s, dtype=float)
    L = curve.length()
    pts = curve.point_at_length(np.minimum(s, L))
    over = s > L
    if over.any():
        t = curve.derivative(np.array([curve.domain[1]]))[0]
        t = t / max(np.linalg.norm(t), 1e-12)
        pts[over] += (s[over] - L)[:, None] * t[None, :]
    return pts


# -- the two modes --------------------------------------------------------------------------
def solve(
    robot,
    target_p_W,
    approach=None,
    q_seed=None,
    config: IkConfig | None = None,
    extra_constraints=None,
) -> IkResult:
    """Planner mode: reach a tcp target with the arm on a curve of few controllers.

    Parameters
    ----------
    robot : flexdrake.robot.Robot
    target_p_W : (3,) float, metres, tcp target in world
    approach : (3,) float, optional, direction the gripper axis (tcp +z) should point along,
        within ``config.approach_tol_deg``
    q_seed : (nq,) float or dict, optional, seed posture; joints not free keep its values
        (default ``robot.q_default()``)
    config : IkConfig, optional
    extra_constraints : callable(ik), optional, adds costs or constraints to each program's
        ``pydrake.multibody.inverse_kinematics.InverseKinematics`` (say a minimum distance to
        the environment); the context is the robot's diagram, so geometry queries work

    Returns
    -------
    IkResult
    """
    t_start = time.perf_counter()
    cfg = config or IkConfig()
    _check_config(cfg)
    chain = arm_chain(robot)
    target = _vec3(target_p_W, "target_p_W")
    app = _unit_approach(approach)
    app_tol = np.deg2rad(cfg.approach_tol_deg)
    q0 = _q_start(robot, chain, q_seed)
    free = chain.free_mask(cfg.free_joints, cfg.move_base)
    rng = np.random.default_rng(cfg.random_seed)

    def run(q_init, solver, **kw):
        prob = Problem(
            q_init=q_init,
            free=free,
            q_ref=q0,
            target_p_W=target,
            approach=app,
            approach_tol_rad=app_tol,
            extra=extra_constraints,
            **kw,
        )
        q, _, extra_ok = solve_program(chain, cfg, prob, solver)
        q = chain.project(np.where(free, q, q0))
        err, aerr = _score(chain, q, target, app, app_tol)
        return q, err, aerr, extra_ok

    def good(err, aerr, extra_ok=True):
        return err <= cfg.tcp_tol_m and aerr <= app_tol + 1e-4 and extra_ok

    def far(cand):
        """A nearest-point answer that meets the approach (and any extra constraints) but
        stays clearly off target."""
        return cand[1] > 10.0 * cfg.tcp_tol_m and cand[2] <= app_tol + 1e-4 and cand[3]

    # Seeds, built when needed: the given posture (warm start), the geometric arc seed, then
    # random in-limit postures.
    seeds = [lambda: _arc_seed(chain, chain.project(q0), target, cfg)]
    if q_seed is not None:
        seeds.insert(0, lambda: _unstraighten(chain, chain.project(q0), cfg.seed_bend_rad))
    best = None  # (q, err, aerr, solver)
    attempts = 0
    nearest = None
    while attempts < cfg.max_attempts:
        if seeds:
            seed = seeds.pop(0)()
        else:
            seed = _random_seed(chain, q0, free, rng)
        last = attempts == cfg.max_attempts - 1
        solver = cfg.fallback_solver if (last and cfg.fallback_solver) else cfg.solver
        attempts += 1
        q, err, aerr, xok = run(seed, solver)
        if good(err, aerr, xok):
            best = (q, err, aerr, solver, xok)
            break
        if best is None or (xok, -err - aerr) > (best[4], -best[1] - best[2]):
            best = (q, err, aerr, solver, xok)
        if nearest is None:
            # Is the target reachable at all? Minimise the distance instead (feasible unless
            # the approach is), from this seed and one random one.
            nearest = run(seed, cfg.solver, tcp_as_cost=True, smooth=False)
            if far(nearest):
                qr = _random_seed(chain, q0, free, rng)
                other = run(qr, cfg.solver, tcp_as_cost=True, smooth=False)
                if (
                    other[2] <= app_tol + 1e-4
                    and other[3]
                    and (other[1] < nearest[1] or not far(nearest))
                ):
                    nearest = other
                if far(nearest):
                    break
            seeds.insert(0, lambda q=nearest[0]: q)
    q, err, aerr, solver, xok = best
    deg = min(cfg.curve_degree, cfg.n_controllers - 1)
    if not good(err, aerr, xok):
        if nearest is not None and far(nearest):
            if aerr <= app_tol + 1e-4 and xok and err < nearest[1]:
                nearest = (q, err, aerr, xok)
            qn = nearest[0]
            p_near = chain.p_WTcp(qn)
            curve, rms = fit_curve(chain, qn, cfg.n_controllers, deg)
            return IkResult(
                status="unreachable",
                reason=f"target is {nearest[1]:.4f} m beyond the reach of the free joints"
                + ("" if app is None else f" with the approach within {cfg.approach_tol_deg} deg"),
                q=_qdict(chain, qn),
                q_vector=qn,
                tcp_error_m=float(nearest[1]),
                curve=curve,
                curve_fit_rms_m=rms,
                solve_time_s=time.perf_counter() - t_start,
                nearest_p_W=p_near,
                remaining_distance_m=float(nearest[1]),
                approach_error_rad=float(nearest[2]),
                solver=cfg.solver,
                attempts=attempts,
            )
        curve, rms = fit_curve(chain, q, cfg.n_controllers, deg)
        why = [f"tcp error {err:.2e} m"] if err > cfg.tcp_tol_m else []
        if aerr > app_tol + 1e-4:
            why.append(f"approach off by {np.rad2deg(aerr):.2f} deg")
        if not xok:
            why.append("extra constraints not met")
        why = ", ".join(why)
        return IkResult(
            status="failed",
            reason=f"no solution after {attempts} attempts ({why})",
            q=_qdict(chain, q),
            q_vector=q,
            tcp_error_m=err,
            curve=curve,
            curve_fit_rms_m=rms,
            solve_time_s=time.perf_counter() - t_start,
            approach_error_rad=aerr,
            solver=solver,
            attempts=attempts,
        )
    curve, rms = fit_curve(chain, q, cfg.n_controllers, deg)
    if cfg.refine_on_curve:
        targets = curve.point_at_length(chain.arc)
        q2, err2, aerr2, xok2 = run(q, solver, point_targets=targets, smooth=False)
        attempts += 1
        if good(err2, aerr2, xok2):
            # The controllers of the final posture: refit, so the curve starts at its root.
            curve2, rms2 = fit_curve(chain, q2, cfg.n_controllers, deg)
            if rms2 <= rms:
                q, err, aerr, rms, curve = q2, err2, aerr2, rms2, curve2
    return IkResult(
        status="solved",
        reason="",
        q=_qdict(chain, q),
        q_vector=q,
        tcp_error_m=err,
        curve=curve,
        curve_fit_rms_m=rms,
        solve_time_s=time.perf_counter() - t_start,
        approach_error_rad=aerr,
        solver=solver,
        attempts=attempts,
    )


def _qdict(chain: ArmChain, q) -> dict[str, float]:
    return {n: float(v) for n, v in zip(chain.names, q, strict=True)}


def follow(
    robot,
    curve,
    q_seed=None,
    target_p_W=None,
    approach=None,
    config: IkConfig | None = None,
    extra_constraints=None,
) -> IkResult:
    """Interactive mode: the arm follows the curve whose controllers a user moved.

    Parameters
    ----------
    robot : flexdrake.robot.Robot
    curve : NurbsCurve, or (k, 3) control points (a clamped cubic B-spline, or lower degree
        for fewer points), world frame, starting at the arm root
    q_seed : (nq,) float or dict, optional, the current posture
    target_p_W : (3,) float, optional, also constrain the tcp to this position
    approach : (3,) float, optional, gripper axis direction (needs ``config.approach_tol_deg``)
    config : IkConfig, optional
    extra_constraints : callable(ik), optional, as in :func:`solve`

    Returns
    -------
    IkResult, with ``curve`` the given curve and ``curve_fit_rms_m`` the RMS distance of the
    joint origins to it at their arc lengths
    """
    t_start = time.perf_counter()
    cfg = config or IkConfig()
    _check_config(cfg)
    chain = arm_chain(robot)
    if not isinstance(curve, NurbsCurve):
        P = np.asarray(curve, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
            raise InputError(f"curve: expected (k, 3) control points, got shape {P.shape}")
        curve = NurbsCurve(P, degree=min(3, P.shape[0] - 1))
    target = None if target_p_W is None else _vec3(target_p_W, "target_p_W")
    app = _unit_approach(approach)
    app_tol = np.deg2rad(cfg.approach_tol_deg)
    q0 = _q_start(robot, chain, q_seed)
    free = chain.free_mask(cfg.free_joints, cfg.move_base)
    seed = chain.seed_from_curve(curve, chain.project(q0))
    targets = points_at_arc(curve, chain.arc)
    prob = Problem(
        q_init=seed,
        free=free,
        q_ref=q0,
        target_p_W=target,
        approach=app,
        approach_tol_rad=app_tol,
        point_targets=targets,
        smooth=False,
        extra=extra_constraints,
    )
    q, _, extra_ok = solve_program(chain, cfg, prob, cfg.solver)
    q = chain.project(np.where(free, q, q0))
    err, aerr = _score(chain, q, target, app, app_tol)
    rms = curve_rms(chain, q, curve)
    ok = (target is None or err <= cfg.tcp_tol_m) and (app is None or aerr <= app_tol + 1e-4)
    reason = "" if ok else f"tcp error {err:.2e} m, approach error {np.rad2deg(aerr):.2f} deg"
    if not extra_ok:
        ok = False
        reason = (reason + "; " if reason else "") + "extra constraints not met"
    return IkResult(
        status="solved" if ok else "failed",
        reason=reason,
        q=_qdict(chain, q),
        q_vector=q,
        tcp_error_m=err,
        curve=curve,
        curve_fit_rms_m=rms,
        solve_time_s=time.perf_counter() - t_start,
        approach_error_rad=aerr,
        solver=cfg.solver,
        attempts=1,
    )
