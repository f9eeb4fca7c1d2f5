"""Time-optimal timing of a geometric path with toppra (TOPP-RA), under the joint velocity and
acceleration limits and the pump's flow (:mod:`flexdrake.robot.hydraulics`).

The pump bound along a path, ``c(s) s' <= Q``, is a bound on ``x = s'^2`` at each grid point,
the same form as toppra's ``JointVelocityConstraint``: :class:`PumpFlowConstraint` is a
toppra ``LinearConstraint`` that returns only that ``xbound``. Like the velocity constraint it
holds at the grid points; with 400 points and limits shaved by 0.5 % the sampled trajectory
stays within the limits (and :func:`time_path` checks that, and slows the whole trajectory
down uniformly in the rare case it does not). Drake's own Toppra is not used (drake#20619).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from flexdrake.results import Status

N_GRID = 400
SHAVE = 0.995


def trapezoid_time(distance, v_max, a_max) -> np.ndarray:
    """Rest-to-rest time (s) of a move over ``distance`` at rate ``v_max`` and acceleration
    ``a_max`` (elementwise): triangle when the rate is never reached."""
    d = np.abs(np.asarray(distance, float))
    v = np.asarray(v_max, float)
    a = np.asarray(a_max, float)
    tri = d <= v * v / a
    return np.where(tri, 2.0 * np.sqrt(d / a), d / v + v / a)


def trapezoid_profile(t, distance: float, v_max: float, a_max: float):
    """(s (m,), s' (m,), s'' (m,)) of the rest-to-rest trapezoid over ``distance`` >= 0 at
    times t (m,), s from 0 to distance."""
    t = np.asarray(t, float)
    d = abs(float(distance))
    if d == 0:
        z = np.zeros_like(t)
        return z, z, z
    T = float(trapezoid_time(d, v_max, a_max))
    ta = min(v_max / a_max, T / 2)
    vp = a_max * ta
    tc = T - 2 * ta
    s = np.empty_like(t)
    sd = np.empty_like(t)
    sdd = np.empty_like(t)
    t = np.clip(t, 0.0, T)
    a = t < ta
    c = (t >= ta) & (t <= ta + tc)
    b = t > ta + tc
    s[a] = 0.5 * a_max * t[a] ** 2
    sd[a] = a_max * t[a]
    sdd[a] = a_max
    s[c] = 0.5 * a_max * ta**2 + vp * (t[c] - ta)
    sd[c] = vp
    sdd[c] = 0.0
    tr = T - t[b]
    s[b] = d - 0.5 * a_max * tr**2
    sd[b] = a_max * tr
    sdd[b] = -a_max
    return s, sd, sdd


def trapezoid_stroke(t, distance: float, v_max: float, a_max: float) -> np.ndarray:
    """(m,) the signed distance travelled at times t (m,) (s after the start) of the
    rest-to-rest trapezoid over ``distance`` (signed) at ``v_max``, ``a_max``."""
    s = trapezoid_profile(np.atleast_1d(np.asarray(t, float)), distance, v_max, a_max)[0]
    return np.sign(distance) * np.minimum(s, abs(float(distance)))


def trapezoid_distance(duration: float, v_max: float, a_max: float) -> float:
    """The distance (>= 0) of a rest-to-rest trapezoid that lasts ``duration`` s: ramp up,
    cruise, ramp down within it (the inverse of :func:`trapezoid_time`)."""
    if duration >= 2.0 * v_max / a_max:
        return v_max * (duration - v_max / a_max)
    return a_max * duration * duration / 4.0


def limit_constraints(v_max, a_max, flow_model, pump_m3_s, shave: float = SHAVE) -> list:
    """THE toppra constraints of the robot's limits, each shaved by ``shave``: the joint rates
    v_max (nq,) and accelerations a_max (nq,), SI, and (with a flow model) the pump's flow
    ``pump_m3_s`` m^3/s."""
    import toppra.constraint as tc

    v = np.asarray(v_max, float) * shave
    a = np.asarray(a_max, float) * shave
    cons = [
        tc.JointVelocityConstraint(np.column_stack([-v, v])),
        tc.JointAccelerationConstraint(
            np.column_stack([-a, a]), discretization_scheme=tc.DiscretizationType.Interpolation
        ),
    ]
    if flow_model is not None and pump_m3_s is not None:
        cons.append(PumpFlowConstraint.make(flow_model, pump_m3_s * shave))
    return cons


class PumpFlowConstraint:
    """toppra constraint ``c(s) s' <= Q`` (Q: the pump flow, m^3/s); built lazily so that toppra
    is imported only when used. ``make(flow_model, pump_m3_s)`` returns the instance."""

    @staticmethod
    def make(flow_model, pump_m3_s: float):
        import toppra.constraint as tc

        class _Pump(tc.LinearConstraint):
            def __init__(self):
                super().__init__()
                self.dof = flow_model.nq
                self.flow_model = flow_model
                self.pump = float(pump_m3_s)
                self._format_string = f"    Pump flow <= {pump_m3_s * 60000:.3g} l/min\n"

            def compute_constraint_params(self, path, gridpoints):
                q = path(gridpoints)
                dq = path(gridpoints, 1)
                c = self.flow_model.path_coefficient(q, dq)
                ub = np.where(c > 1e-15, (self.pump / np.maximum(c, 1e-15)) ** 2, np.inf)
                ub = np.minimum(ub, 1e12)
                xbound = np.column_stack([np.zeros(len(gridpoints)), ub])
                return None, None, None, None, None, None, xbound

        return _Pump()


@dataclass
class TimedPath:
    """A timed trajectory: ``duration`` (s), and callables ``q(t)``, ``qd(t)``, ``qdd(t)`` for
    t (m,) in [0, duration] giving (m, nq). ``status`` (:class:`Status`) ok | failed,
    ``reason``;
    ``slowdown``: the uniform time scaling applied after toppra (1: none)."""

    duration: float
    q: object
    qd: object
    qdd: object
    status: Status = Status.OK
    reason: str = ""
    slowdown: float = 1.0

    def sample(self, dt: float = 0.01):
        """(t (m,), Q (m, nq)) every dt from 0, with the end point."""
        t = np.arange(0.0, self.duration, dt)
        t = np.append(t, self.duration) if len(t) == 0 or t[-1] < self.duration else t
        return t, self.q(t)


def constant_path(q) -> TimedPath:
    q = np.asarray(q, float)

    def pos(t):
        return np.tile(q, (len(np.atleast_1d(t)), 1))

    def zero(t):
        return np.zeros((len(np.atleast_1d(t)), len(q)))

    return TimedPath(0.0, pos, zero, zero)


def hold_path(q, seconds: float) -> TimedPath:
    tp = constant_path(q)
    tp.duration = float(seconds)
    return tp


def along_line(q0, q1, distance: float, v: float, a: float, scale: np.ndarray | None = None):
    """A rest-to-rest trapezoid from q0 to q1 (nq,) where the progress is ``distance`` (the
    driven length or the turned angle) at rate v and acceleration a."""
    q0 = np.asarray(q0, float)
    dq = np.asarray(q1, float) - q0
    d = abs(float(distance))
    T = float(trapezoid_time(d, v, a)) if d > 0 else 0.0

    def frac(t):
        s, sd, sdd = trapezoid_profile(np.atleast_1d(t), d, v, a)
        return (s / d, sd / d, sdd / d) if d > 0 else (s, sd, sdd)

    return TimedPath(
        T,
        lambda t: q0 + frac(t)[0][:, None] * dq,
        lambda t: frac(t)[1][:, None] * dq,
        lambda t: frac(t)[2][:, None] * dq,
    )


def concatenate(parts: list[TimedPath]) -> TimedPath:
    """One TimedPath running ``parts`` one after the other."""
    parts = [p for p in parts if p.duration > 0] or parts[:1]
    starts = np.cumsum([0.0] + [p.duration for p in parts])

    def piece(fn_name):
        def f(t):
            t = np.atleast_1d(np.asarray(t, float))
            k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(parts) - 1)
            out = None
            for i in np.unique(k):
                sel = k == i
                v = getattr(parts[i], fn_name)(np.clip(t[sel] - starts[i], 0, parts[i].duration))
                if out is None:
                    out = np.empty((len(t), v.shape[1]))
                out[sel] = v
            return out

        return f

    status = Status.OK if all(Status(p.status).ok for p in parts) else Status.FAILED
    reason = "; ".join(p.reason for p in parts if p.reason)
    return TimedPath(
        float(starts[-1]),
        piece("q"),
        piece("qd"),
        piece("qdd"),
        status,
        reason,
        max(p.slowdown for p in parts),
    )


class ToppraPath:
    """What toppra asks of a geometric path, for paths of our own: a subclass sets
    ``_dof`` and ``_s`` (the parameter interval) and defines ``__call__(ss, order)``."""

    _dof: int
    _s: tuple[float, float]

    def __call__(self, ss, order: int = 0):
        raise NotImplementedError

    @property
    def dof(self) -> int:
        return self._dof

    @property
    def path_interval(self):
        return np.array(self._s)

    @property
    def waypoints(self):
        return None

    def eval(self, ss):
        return self(ss, 0)

    def evald(self, ss):
        return self(ss, 1)

    def evaldd(self, ss):
        return self(ss, 2)


class _PchipPath(ToppraPath):
    """A toppra geometric path through waypoints by scipy's PCHIP (shape preserving: between
    two waypoints every position stays within their range, so never beyond the limits)."""

    def __init__(self, s, W):
        from scipy.interpolate import PchipInterpolator

        self._f = PchipInterpolator(s, W, axis=0)
        self._d = [self._f, self._f.derivative(1), self._f.derivative(2)]
        self._s = (float(s[0]), float(s[-1]))
        self._dof = W.shape[1]

    def __call__(self, ss, order: int = 0):
        return self._d[order](ss)


def _geometric_path(waypoints: np.ndarray, lower=None, upper=None):
    """toppra path through ``waypoints`` (k, nq): a line for two points, else a cubic spline
    (chord-length parameter, clamped: rest at both ends); PCHIP instead when the spline would
    leave the limits (lower, upper (nq,)) or swing far past the waypoints."""
    import toppra as ta

    W = np.asarray(waypoints, float)
    if len(W) == 2:
        return ta.SplineInterpolator([0.0, 1.0], W)
    d = np.linalg.norm(np.diff(W, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(np.maximum(d, 1e-9))])
    s = s / s[-1]
    spline = ta.SplineInterpolator(s, W, bc_type="clamped")
    X = spline(np.linspace(0.0, 1.0, 40 * len(W)))
    lo = W.min(axis=0) if lower is None else np.minimum(W.min(axis=0), lower)
    hi = W.max(axis=0) if upper is None else np.maximum(W.max(axis=0), upper)
    if (X < lo - 1e-12).any() or (X > hi + 1e-12).any():
        return _PchipPath(s, W)
    return spline


def time_path(
    waypoints,
    v_max,
    a_max,
    flow_model=None,
    pump_m3_s: float | None = None,
    n_grid: int = N_GRID,
    shave: float = SHAVE,
    path=None,
    lower=None,
    upper=None,
) -> TimedPath:
    """Time-optimal, rest-to-rest timing of the path through ``waypoints`` (k, nq) (or a
    given toppra ``path``) under |v| <= v_max, |a| <= a_max (nq,) and, with a flow model, the
    pump flow <= pump_m3_s; lower, upper (nq,): the position limits the path through the
    waypoints must keep. Returns a :class:`TimedPath` (status failed when toppra fails)."""
    import toppra.algorithm as algo

    # toppra's own failure messages are not for the user: a failed timing comes back as a
    # TimedPath with status failed and its reason (and the planner falls back or reports)
    logging.getLogger("toppra").setLevel(logging.ERROR)
    if path is None:
        W = np.asarray(waypoints, float)
        if np.max(np.abs(W[-1] - W[0])) < 1e-12 and len(W) <= 2:
            return constant_path(W[0])
        path = _geometric_path(W, lower, upper)
    cons = limit_constraints(v_max, a_max, flow_model, pump_m3_s, shave)
    lo, hi = path.path_interval
    grid = np.linspace(lo, hi, n_grid)
    inst = algo.TOPPRA(cons, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory(0.0, 0.0)
    if traj is None:
        return TimedPath(
            math.nan, None, None, None, Status.FAILED, "toppra found no parameterisation"
        )
    T = float(traj.duration)

    def mk(order, k=1.0):
        def f(t):
            tt = np.clip(np.atleast_1d(np.asarray(t, float)) * (1.0 / k), 0.0, T)
            return np.asarray(traj(tt, order), float) / (k**order)

        return f

    # check the sampled trajectory; slow down uniformly if toppra overshot (between grid pts)
    ts = np.linspace(0.0, T, max(200, int(T / 0.005)))
    ratio = 1.0
    vd = np.abs(np.asarray(traj(ts, 1)))
    ad = np.abs(np.asarray(traj(ts, 2)))
    vm, am = np.asarray(v_max, float), np.asarray(a_max, float)
    ratio = max(ratio, float((vd / vm).max()), math.sqrt(float((ad / am).max())))
    if flow_model is not None and pump_m3_s is not None:
        f = flow_model.flow(np.asarray(traj(ts)), vd * np.sign(np.asarray(traj(ts, 1))))
        ratio = max(ratio, float(f.max() / pump_m3_s))
    k = ratio * 1.0005 if ratio > 1.0 else 1.0
    return TimedPath(T * k, mk(0, k), mk(1, k), mk(2, k), slowdown=k)
