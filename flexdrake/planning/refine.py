"""Stage 3, time-optimal refinement of a non-straight path with Drake's
``KinematicTrajectoryOptimization`` (KTO).

The shortcut path (rest at every corner when timed as it is) is the initial guess: a clamped
cubic B-spline through samples of it. The program minimises the duration under
``AddVelocityBounds``, ``AddAccelerationBounds`` and ``AddPositionBounds`` (joint limits), rest
at both ends, and keeps the clearance through one
``pydrake.solvers.MinimumValueLowerBoundConstraint`` over the environment clearance at
``n_samples`` values of s (evaluated in Python: ``World.check_many`` for the values,
``World.env_gradients`` for the gradients of those within the influence distance, in one
batch).

The optimised curve is then timed again by toppra under the rates, the accelerations and the
pump flow, and checked with ``World.check_path``; it is used only when it is free and faster
than the shortcut path; otherwise the planner keeps the shortcut path (the fall-back).
"""

from __future__ import annotations

import math
import time

import numpy as np

from flexdrake.planning.recheck import check_path as _fast_check_path
from flexdrake.results import Status


class _OutOfTime(Exception):
    """The refinement's wall-time budget is spent."""


def _polyline(W: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points (m, nq) at normalised arc-length parameters s (m,) of the polyline W (k, nq)."""
    d = np.linalg.norm(np.diff(W, axis=0), axis=1)
    u = np.concatenate([[0.0], np.cumsum(d)])
    u = u / max(u[-1], 1e-12)
    return np.column_stack([np.interp(s, u, W[:, j]) for j in range(W.shape[1])])


def _corner_guess(W: np.ndarray, n_control: int) -> np.ndarray | None:
    """Control points (n_control, nq) of a clamped cubic B-spline that runs along the
    polyline W (k, nq) itself: each inner corner three times (the curve passes it, at rest),
    each end twice (rest at both ends), the others spread along the segments by their
    length (on them: four collinear control points keep the curve on their line). The KTO's
    first guess is then the checked path, free. None when n_control is too small."""
    k = len(W)
    spare = n_control - 4 - 3 * (k - 2)
    if k < 2 or spare < 0:
        return None
    d = np.linalg.norm(np.diff(W, axis=0), axis=1)
    share = spare * d / max(d.sum(), 1e-12)
    m = np.floor(share).astype(int)
    for i in np.argsort(-(share - m))[: spare - int(m.sum())]:
        m[i] += 1
    pts = [W[0], W[0]]
    for i in range(k - 1):
        for j in range(1, m[i] + 1):
            pts.append(W[i] + j / (m[i] + 1) * (W[i + 1] - W[i]))
        pts += [W[i + 1]] * (3 if i < k - 2 else 2)
    return np.array(pts)


def refine_path(
    world,
    W,
    base_duration: float,
    time_fn,
    n_control: int = 12,
    n_samples: int = 30,
    iterations: int = 100,
    budget_s: float = 4.0,
):
    """(TimedPath, "") faster than the path ``W`` (k, nq) timed in ``base_duration`` s and
    free at the path check's samples, or (None, why not): KTO did not converge, the curve
    touches the room or leaves the limits, toppra failed on it, or it is not faster. Where
    SNOPT stops (its time budget, no convergence), the last iterate clear of the room at
    every clearance sample with its ends in place is judged the same way (TimedPath, and
    why SNOPT stopped).

    ``time_fn(waypoints=None, path=None) -> TimedPath``: the timing (toppra under the rates,
    the accelerations and the pump) of waypoints (k, nq) or of a toppra path."""
    from pydrake.math import BsplineBasis, KnotVectorType
    from pydrake.planning import KinematicTrajectoryOptimization
    from pydrake.solvers import MinimumValueLowerBoundConstraint, SnoptSolver, SolverOptions
    from pydrake.trajectories import BsplineTrajectory

    robot = world.robot
    W = np.asarray(W, float)
    q0, q1 = W[0], W[-1]
    idx = np.flatnonzero(np.ptp(W, axis=0) > 1e-9)
    if len(idx) == 0 or len(W) < 3:
        return None, "a straight path: nothing to refine"
    n = len(idx)
    T0 = max(float(base_duration), 1e-3)
    # room for the corners (three control points each) and one more per segment, at most 24
    n_control = max(n_control, min(4 + 3 * (len(W) - 2) + (len(W) - 1), 24))
    basis = BsplineBasis(4, n_control, KnotVectorType.kClampedUniform, 0.0, T0)
    knots = np.asarray(basis.knots())
    greville = np.array([knots[i + 1 : i + 4].mean() for i in range(n_control)]) / T0
    # the first guess: along the path itself (free), or through it at the Greville points
    C0 = _corner_guess(W[:, idx], n_control)
    if C0 is None:
        C0 = _polyline(W[:, idx], greville)  # (K, n)
    guess = BsplineTrajectory(basis, [C0[j].reshape(n, 1) for j in range(n_control)])
    kto = KinematicTrajectoryOptimization(guess)
    prog = kto.get_mutable_prog()
    v = robot.v_max[idx] * 0.98
    a = robot.a_max[idx] * 0.98
    kto.AddDurationCost(1.0)
    kto.AddPositionBounds(robot.q_lower[idx], robot.q_upper[idx])
    kto.AddVelocityBounds(-v, v)
    kto.AddAccelerationBounds(-a, a)
    kto.AddDurationConstraint(0.05, 2.0 * T0)
    kto.AddPathPositionConstraint(q0[idx], q0[idx], 0.0)
    kto.AddPathPositionConstraint(q1[idx], q1[idx], 1.0)
    z = np.zeros(n)
    kto.AddPathVelocityConstraint(z, z, 0.0)
    kto.AddPathVelocityConstraint(z, z, 1.0)
    # q(s_k) = sum_j M[k, j] C_j (the basis on the normalised parameter)
    s = np.linspace(0.0, 1.0, n_samples)[1:-1]
    nb = BsplineBasis(4, n_control, KnotVectorType.kClampedUniform, 0.0, 1.0)
    M = np.array([[nb.EvaluateBasisFunctionI(j, float(sk)) for j in range(n_control)] for sk in s])
    cps = kto.control_points()  # (n, K) variables
    xvars = np.asarray(cps).reshape(-1)  # index i * K + j
    margin = world.margin_m
    lower = margin + 0.005
    influence = 0.05

    def configs(x):
        C = np.asarray(x, float).reshape(n, n_control)
        Q = np.tile(q0, (len(s), 1))
        Q[:, idx] = M @ C.T
        return Q

    t_start = time.perf_counter()

    # the last iterate clear of the room (by the margin) at every sample (SNOPT's linear
    # constraints - the ends, rest at both ends, the rates on the control points - hold once
    # it is feasible): where SNOPT stops, that curve is timed and re-checked like a solution
    last_clear: dict = {}

    def values(x):
        if time.perf_counter() - t_start > budget_s:
            raise _OutOfTime  # SNOPT stops (a RuntimeError from the callback)
        Q = configs(x)
        vals = np.asarray(world.check_many(Q).env_clearance_m, float)
        if len(vals) and vals.min() >= margin:  # the re-checks judge it at every step
            last_clear["x"] = np.array(x, float)
        return vals, Q

    def iterate_curve():
        """(200, nq) samples of the last clear iterate's curve, or None (none, or its ends
        are not yet at q0 and q1)."""
        if "x" not in last_clear:
            return None
        C = last_clear["x"].reshape(n, n_control)
        if max(np.abs(C[:, 0] - q0[idx]).max(), np.abs(C[:, -1] - q1[idx]).max()) > 1e-6:
            return None
        us = np.linspace(0.0, 1.0, 200)
        B = np.array(
            [[nb.EvaluateBasisFunctionI(j, float(u)) for j in range(n_control)] for u in us]
        )
        Qs = np.tile(q0, (len(us), 1))
        Qs[:, idx] = B @ C.T
        return Qs

    def value_double(x, v_influence):
        vals, _ = values(x)
        return np.minimum(vals, v_influence + 1.0)

    def value_autodiff(x, v_influence):
        from pydrake.autodiffutils import AutoDiffXd, ExtractGradient, ExtractValue

        xv = ExtractValue(x).reshape(-1)
        vals, Q = values(xv)
        # x's own derivatives (SNOPT passes the identity), read once for every sample
        dx = np.atleast_2d(ExtractGradient(np.asarray(x).reshape(-1)))
        G = np.zeros((len(vals), n * n_control))
        near = np.flatnonzero(vals < v_influence)
        if len(near):  # one batch: the environment gradients of the samples that count
            _, g_near = world.env_gradients(Q[near])
            for j, k in enumerate(near):
                G[k] = np.outer(g_near[j, idx], M[k]).reshape(-1)
        # einsum, not a BLAS product: that costs 10 ms at this size on a busy machine
        D = np.einsum("kj,ji->ki", G, dx) if dx.size else G
        out = [AutoDiffXd(float(min(val, v_influence + 1.0)), D[k]) for k, val in enumerate(vals)]
        return np.array(out, dtype=object)

    con = MinimumValueLowerBoundConstraint(
        len(xvars), lower, influence, len(s), value_autodiff, value_double
    )
    prog.AddConstraint(con, xvars)
    opts = SolverOptions()
    snopt = SnoptSolver()
    opts.SetOption(snopt.solver_id(), "Major iterations limit", iterations)
    opts.SetOption(snopt.solver_id(), "Time limit", float(budget_s))
    try:
        result = snopt.Solve(prog, None, opts)
    except (RuntimeError, _OutOfTime) as err:
        result, why = (
            None,
            (
                f"KTO stopped at its time budget ({budget_s:.1f} s)"
                if time.perf_counter() - t_start > budget_s
                else f"SNOPT failed: {str(err).splitlines()[0][:120]}"
            ),
        )
    if result is not None and not result.is_success():
        info = result.get_solver_details().info
        result, why = (
            None,
            (
                f"KTO did not converge (SNOPT info {info}, {iterations} major iterations / "
                f"{budget_s:.1f} s)"
            ),
        )
    if result is None:  # the last clear iterate, if any, timed and re-checked as a solution
        Qs = iterate_curve()
        if Qs is None:
            return None, why
        out, why_not = _finish(world, Qs, q0, q1, time_fn, base_duration)
        if out is None:
            return None, f"{why}; its last clear iterate: {why_not}"
        return out, f"{why}: its last clear iterate was used (re-timed by toppra, re-checked)"
    traj = kto.ReconstructTrajectory(result)
    ts = np.linspace(traj.start_time(), traj.end_time(), 200)
    Qs = np.tile(q0, (len(ts), 1))
    Qs[:, idx] = np.array([traj.value(t).reshape(-1) for t in ts])
    return _finish(world, Qs, q0, q1, time_fn, base_duration)


def _finish(world, Qs, q0, q1, time_fn, base_duration):
    """(TimedPath, "") of the curve sampled as Qs (200, nq), within the limits, free at the
    path check's samples, timed by toppra and faster than ``base_duration``; else (None, why
    not)."""
    robot = world.robot
    Qs = np.array(Qs, float)
    Qs[0], Qs[-1] = q0, q1
    ts = np.linspace(0.0, 1.0, len(Qs))
    if robot.limit_violation(Qs).max() > 1e-9:
        return None, "the KTO curve leaves the joint limits between its samples"
    rep = _fast_check_path(world, Qs)
    if not rep.free:
        return None, f"the KTO curve touches something between its clearance samples ({rep.reason})"
    import toppra as ta

    # toppra path: the KTO curve itself, by its own (normalised) time parameter
    path = ta.SplineInterpolator((ts - ts[0]) / (ts[-1] - ts[0]), Qs, bc_type="clamped")
    timed = time_fn(path=path)
    if not Status(timed.status).ok:
        # toppra can fail on the curve's own parameter (its speed vanishes at both ends):
        # the same samples by arc length instead
        timed = time_fn(Qs)
    if not Status(timed.status).ok or not math.isfinite(timed.duration):
        return None, "toppra found no timing of the KTO curve"
    if timed.duration >= base_duration:
        return (
            None,
            f"the KTO curve is not faster ({timed.duration:.2f} s vs {base_duration:.2f} s)",
        )
    return timed, ""
