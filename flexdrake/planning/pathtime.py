"""Timing of a joint path that follows a task path: toppra with the path speed (the feed, or
the handle's rate on a rim) as a constraint beside the joint rates, the accelerations and the
pump flow (:mod:`flexdrake.planning.timing`).

The geometric path is the cubic spline through the dense IK samples ``Q`` (n, nq) at the task
path's arc lengths ``s`` (n,) (so the path parameter is the tool point's arc length, up to the
IK's error). The path speed enters as bounds on ``x = s'^2`` at each grid point:
``[v_lo^2, v_hi^2]``. With ``ParametrizeConstAccel`` ``x`` is linear in ``s`` between grid
points, so the bounds hold between them too.

Before toppra, :func:`feed_limits` tells where a constant feed cannot be held: at constant
``s'`` = f the joint rates are ``q'(s) f``, the accelerations ``q''(s) f^2`` and the pump flow
``c(s) f`` (exact at constant speed), so any grid point where one of them exceeds its limit
is a proof that the feed cannot be held there; the reason names the arc length and the
position (or the pump).
"""

from __future__ import annotations

import logging
import math

import numpy as np

from flexdrake.planning.timing import TimedPath, limit_constraints


def joint_spline(s: np.ndarray, Q: np.ndarray):
    """toppra's cubic spline through Q (n, nq) at s (n,) (natural ends: the path's shape; the
    rest at both ends comes from toppra's boundary speeds)."""
    import toppra as ta

    return ta.SplineInterpolator(np.asarray(s, float), np.asarray(Q, float), bc_type="natural")


def _speed_constraint(lo2: np.ndarray, hi2: np.ndarray, grid: np.ndarray, dof: int):
    import toppra.constraint as tc

    class _Speed(tc.LinearConstraint):
        def __init__(self):
            super().__init__()
            self.dof = dof
            self._format_string = "    path speed bounds\n"

        def compute_constraint_params(self, path, gridpoints):
            lo = np.interp(gridpoints, grid, lo2)
            hi = np.interp(gridpoints, grid, hi2)
            xbound = np.column_stack([lo, hi])
            return None, None, None, None, None, None, xbound

    return _Speed()


def feed_limits(path, grid, speed, v_max, a_max, flow_model, pump_m3_s, names, shave=0.995):
    """Where a constant path speed ``speed`` (k,) at grid points (k,) breaks a limit: a list of
    (s, text) (empty: none does)."""
    dq = np.asarray(path(grid, 1))
    ddq = np.asarray(path(grid, 2))
    q = np.asarray(path(grid))
    v = np.asarray(v_max, float) * shave
    a = np.asarray(a_max, float) * shave
    out = []
    f = np.asarray(speed, float)
    rate = np.abs(dq) * f[:, None] / v
    acc = np.abs(ddq) * (f * f)[:, None] / a
    for k in np.flatnonzero((rate > 1.0).any(axis=1) | (acc > 1.0).any(axis=1)):
        i = int(np.argmax(np.maximum(rate[k], acc[k])))
        if rate[k, i] >= acc[k, i]:
            why = f"{names[i]} would move at {rate[k, i]:.2f} x its rate limit"
        else:
            why = f"{names[i]} would accelerate at {acc[k, i]:.2f} x its limit"
        out.append((float(grid[k]), why))
    if flow_model is not None:
        flow = flow_model.flow(q, dq * f[:, None])
        for k in np.flatnonzero(flow > pump_m3_s * shave):
            out.append(
                (
                    float(grid[k]),
                    f"the pump would have to give {flow[k] * 6e4:.1f} l/min "
                    f"(it gives {pump_m3_s * 6e4:.1f})",
                )
            )
    return sorted(out)


def _grid(a: float, b: float, n: int) -> np.ndarray:
    """n uniform grid points on [a, b], refined geometrically towards both ends (from 1/64 of
    a cell): the speed rises from rest to the bounds within a few micrometres."""
    g = np.linspace(a, b, n)
    if n < 4:
        return g
    h = (b - a) / (n - 1)
    fine = h * 2.0 ** -np.arange(1, 7)
    return np.unique(np.concatenate([g, a + fine, b - fine]))


def time_task_path(
    s,
    Q,
    v_lo,
    v_hi,
    v_max,
    a_max,
    flow_model=None,
    pump_m3_s=None,
    n_grid: int | None = None,
    shave: float = 0.995,
    ramp_m: float = 0.0,
    lower=None,
    upper=None,
) -> TimedPath:
    """Rest-to-rest, time-optimal timing of the joint path through Q (n, nq) at the task arc
    lengths s (n,), with the path speed in [v_lo(s), v_hi(s)] (callables of s (k,) -> (k,),
    m/s; v_hi may be inf; no lower bound within ``ramp_m`` of the ends, where the speed rises
    from rest). Returns a TimedPath (status failed with the reason when toppra
    finds no parameterisation)."""
    import toppra.algorithm as algo

    logging.getLogger("toppra").setLevel(logging.ERROR)
    Q = np.asarray(Q, float)
    path = joint_spline(s, Q)
    if lower is not None and upper is not None:
        # a spline through samples at a limit may swing past it: shape-preserving PCHIP then
        X = path(np.linspace(float(s[0]), float(s[-1]), 8 * len(s)))
        if (X < np.asarray(lower) - 1e-12).any() or (X > np.asarray(upper) + 1e-12).any():
            from flexdrake.planning.timing import _PchipPath

            path = _PchipPath(np.asarray(s, float), Q)
    L = float(s[-1] - s[0])
    if n_grid is None:
        n_grid = int(min(3000, max(400, L / 0.002)))
    grid = _grid(float(s[0]), float(s[-1]), n_grid)
    lo = np.asarray(v_lo(grid), float)
    hi = np.asarray(v_hi(grid), float)
    hi2 = np.where(np.isfinite(hi), hi * hi, 1e12)
    lo2 = np.minimum(lo * lo, hi2)
    # rest at both ends: no lower bound within ramp_m of them
    lo2[(grid < grid[0] + ramp_m) | (grid > grid[-1] - ramp_m)] = 0.0
    lo2[0] = lo2[-1] = 0.0
    cons = limit_constraints(v_max, a_max, flow_model, pump_m3_s, shave)
    cons.insert(2, _speed_constraint(lo2, hi2, grid, Q.shape[1]))
    inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0.0, 0.0)
    if traj is None:
        return TimedPath(math.nan, None, None, None, "failed", "toppra found no parameterisation")
    T = float(traj.duration)

    def mk(order):
        def f(t):
            tt = np.clip(np.atleast_1d(np.asarray(t, float)), 0.0, T)
            return np.asarray(traj(tt, order), float)

        return f

    return TimedPath(T, mk(0), mk(1), mk(2))


def time_free_path(pl, s: np.ndarray, Q: np.ndarray, v_hi: float = math.inf) -> TimedPath:
    """:func:`time_task_path` of the samples s (m,) m, Q (m, nq) with the path speed free in
    [0, ``v_hi``] m/s (a lead, a connection, a rim arc), under the planner ``pl``'s robot's
    rates, accelerations, position limits and pump."""
    r = pl.robot
    return time_task_path(
        s,
        Q,
        lambda g: np.zeros(len(g)),
        lambda g: np.full(len(g), v_hi),
        r.v_max,
        r.a_max,
        pl.flow,
        pl.pump,
        lower=r.q_lower,
        upper=r.q_upper,
    )


def ramp_length(s, Q, speed: float, a_max, shave: float = 0.995) -> float:
    """The arc length (m) in which the path speed can rise from rest to ``speed`` under the
    joint accelerations at half their limits (a generous margin for the curvature terms):
    speed^2 / (2 a), a = min_i a_i / max |dq_i/ds|."""
    dq = np.abs(np.diff(np.asarray(Q, float), axis=0)) / np.maximum(np.diff(s), 1e-12)[:, None]
    big = dq.max(axis=0)
    a = np.asarray(a_max, float) * shave * 0.5
    with np.errstate(divide="ignore"):
        acc = float(np.min(np.where(big > 1e-12, a / big, np.inf)))
    if not np.isfinite(acc):
        return 0.0
    return float(speed * speed / (2.0 * acc))
