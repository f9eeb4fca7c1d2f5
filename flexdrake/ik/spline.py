"""Spline IK: the flexible arm follows a NURBS curve.

Two modes:

* :func:`flexdrake.ik.solve` (planner mode, :mod:`flexdrake.ik.solver`): given a tcp target
  (and optionally an approach direction), find a posture whose arm follows a curve with few
  controllers (3 to 8 control points, fitted to the joint origins).
* :func:`follow` (interactive mode, here): given the controllers a user moved, the arm
  follows the curve (joint origins at their arc lengths), optionally with a tcp target too.

This module also holds the curve helpers both modes share.
"""

from __future__ import annotations

import time

import numpy as np

from flexdrake.errors import InputError
from flexdrake.ik.chain import ArmChain, arm_chain
from flexdrake.ik.config import IkConfig, IkResult
from flexdrake.ik.program import Problem, solve_program
from flexdrake.ik.targets import _angle, _vec3, q_start, unit_approach
from flexdrake.nurbs import NurbsCurve
from flexdrake.results import Status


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


# -- the interactive mode ------------------------------------------------------------------
def follow(
    robot,
    curve,
    q_seed=None,
    target_p_W=None,
    approach=None,
    config: IkConfig | None = None,
    extra_constraints=None,
    world=None,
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
    extra_constraints : callable(ik), optional, as in :func:`flexdrake.ik.solve`
    world : flexdrake.world.World, optional: the posture is checked in it (else against the
        robot itself and the floor plane); not free gives ``colliding``

    Returns
    -------
    IkResult (ok, colliding or failed), with ``curve`` the given curve and
    ``curve_fit_rms_m`` the RMS distance of the joint origins to it at their arc lengths
    """
    from flexdrake.ik.free import free_check

    t_start = time.perf_counter()
    cfg = config or IkConfig()
    cfg.validate()
    chain = arm_chain(robot)
    if not isinstance(curve, NurbsCurve):
        P = np.asarray(curve, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2 or not np.isfinite(P).all():
            raise InputError(f"curve: expected (k, 3) finite control points, got shape {P.shape}")
        curve = NurbsCurve(P, degree=min(3, P.shape[0] - 1))
    target = None if target_p_W is None else _vec3(target_p_W, "target_p_W")
    app = unit_approach(approach)
    app_tol = np.deg2rad(cfg.approach_tol_deg)
    q0 = q_start(robot, chain, q_seed)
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
    err = float(np.linalg.norm(chain.p_WTcp(q) - target)) if target is not None else 0.0
    aerr = _angle(chain.tcp_axis_W(q), app) if app is not None else 0.0
    rms = curve_rms(chain, q, curve)
    ok = (target is None or err <= cfg.tcp_tol_m) and (app is None or aerr <= app_tol + 1e-4)
    reason = "" if ok else f"tcp error {err:.2e} m, approach error {np.rad2deg(aerr):.2f} deg"
    if not extra_ok:
        ok = False
        reason = (reason + "; " if reason else "") + "extra constraints not met"
    status = Status.OK if ok else Status.FAILED
    verdict = free_check(chain, q, cfg, world)
    if ok and not verdict.free:
        status, reason = Status.COLLIDING, verdict.reason
    return IkResult(
        status=status,
        reason=reason,
        q={n: float(v) for n, v in zip(chain.names, q, strict=True)},
        q_vector=q,
        tcp_error_m=err,
        curve=curve,
        curve_fit_rms_m=rms,
        solve_time_s=time.perf_counter() - t_start,
        approach_error_rad=aerr,
        solver=cfg.solver,
        attempts=1,
        limit_violation=chain.limit_violation(q),
        clearance_m=float(verdict.clearance_m) if np.isfinite(verdict.clearance_m) else None,
        contacts=list(verdict.contacts),
    )
