"""Dense IK along a task path: the tool point on every sample, the tool axis along the path's
axis, optionally the roll (a reference direction of the tool along the path's ``ref``).

Each sample is solved from the previous one (a warm start): damped least-change Newton steps
``dq = -W^-1 J^T (J W^-1 J^T + mu I)^-1 e`` on the stacked error (tool point 3, axis 2, roll
1), positions at a limit pinned there. Continuity is part of the answer, not a hope: a sample
whose solution moves any position more than ``max_step_rad`` / ``max_step_m`` from the previous
one (a branch jump, or a singularity) ends the track there, as does a sample the Newton steps
do not bring within the tolerances. The result names the sample, its arc length and why.

Errors are measured by Drake's forward kinematics of the tool frame (the tcp frame with the
tool point ``p_T`` and axis ``a_T`` in it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Track:
    """q (k, nq): the solved samples (k <= n: up to the first that failed); ok: all n;
    index: the first failed sample (-1 when ok); reason; pos_err_m (k,), ang_err_rad (k,)
    (axis), roll_err_rad (k,); max_step (k,): the largest position change from the previous
    sample (rad or m)."""

    q: np.ndarray
    ok: bool
    index: int
    reason: str
    pos_err_m: np.ndarray
    ang_err_rad: np.ndarray
    roll_err_rad: np.ndarray
    max_step: np.ndarray


class Tracker:
    """Dense IK of one robot (its own plant context).

    robot : flexdrake.robot.Robot; free : (nq,) bool, the positions that may move
    p_T (3,), a_T (3,) unit, b_T (3,) unit: the tool point, tool axis and roll reference in
    the tcp frame."""

    def __init__(self, robot, free, p_T=(0, 0, 0), a_T=(0, 0, 1), b_T=(0, 1, 0)):
        self.robot = robot
        self.plant = robot.plant
        self.ctx = self.plant.CreateDefaultContext()
        self.frame = robot.tcp_frame
        self.world = self.plant.world_frame()
        self.free = np.asarray(free, bool)
        self.p_T = np.asarray(p_T, float)
        self.a_T = np.asarray(a_T, float) / np.linalg.norm(a_T)
        self.b_T = np.asarray(b_T, float) / np.linalg.norm(b_T)
        # kept a hair (1e-4 rad or m) inside the limits: a path through samples stays within
        self.lower = np.asarray(robot.q_lower, float) + 1e-4
        self.upper = np.asarray(robot.q_upper, float) - 1e-4
        self.angular = robot.angular_mask()
        # the least-change metric: lengths weighted as angles of 1 rad per 0.2 m
        w = np.where(self.angular, 1.0, 25.0)
        self.w = w

    def pose(self, q):
        """(tool point (3,), tool axis (3,), roll reference (3,)) in world at q."""
        self.plant.SetPositions(self.ctx, np.asarray(q, float))
        X = self.frame.CalcPoseInWorld(self.ctx)
        R = X.rotation().matrix()
        return X.translation() + R @ self.p_T, R @ self.a_T, R @ self.b_T

    def poses(self, Q):
        """(P (m, 3), A (m, 3), B (m, 3)) for rows of Q."""
        out = [self.pose(q) for q in np.atleast_2d(Q)]
        return tuple(np.array([o[k] for o in out]) for k in range(3))

    def _jac(self):
        from pydrake.multibody.tree import JacobianWrtVariable

        J = self.plant.CalcJacobianSpatialVelocity(
            self.ctx, JacobianWrtVariable.kQDot, self.frame, self.p_T, self.world, self.world
        )
        return J[:3], J[3:]

    def solve(self, q, p, a, b=None, iters: int = 12, tol_m: float = 1e-6, tol_rad: float = 1e-6):
        """(q, pos err m, axis err rad, roll err rad, converged) of one target from q: tool
        point on p (3,), tool axis along a (3,), and with b (3,) the roll reference along
        +-b (the nearer of the two)."""
        x = np.asarray(q, float).copy()
        if b is not None and self.pose(x)[2] @ b < 0:
            b = -b  # the jaws are a pair: the roll is up to a half turn
        t1 = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(t1) < 0.1:
            t1 = np.cross(a, [0.0, 1.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(a, t1)
        w_roll = None if b is None else np.cross(a, b)
        ep = ea = er = math.inf
        for _ in range(iters):
            P, A, B = self.pose(x)
            e_p = P - p
            ep = float(np.linalg.norm(e_p))
            ea = math.atan2(float(np.linalg.norm(np.cross(A, a))), float(A @ a))
            rows = [e_p, [t1 @ A, t2 @ A]]
            if w_roll is not None:
                # roll error: the angle of B about the axis from b (B projected)
                Bp = B - (B @ a) * a
                er = math.atan2(float(w_roll @ Bp), float(b @ Bp))
                rows.append([er])
            else:
                er = 0.0
            if ep < tol_m and ea < tol_rad and abs(er) < tol_rad:
                return x, ep, ea, abs(er), True
            Jw, Jv = self._jac()
            Jrows = [Jv, np.array([np.cross(A, t1) @ Jw, np.cross(A, t2) @ Jw])]
            if w_roll is not None:
                Jrows.append((a @ Jw)[None])  # d(roll)/dq: the rotation about the axis
            J = np.vstack(Jrows)
            e = np.concatenate([np.ravel(r) for r in rows])
            active = self.free.copy()
            for _pin in range(3):
                Ja = J[:, active]
                Winv = 1.0 / self.w[active]
                JW = Ja * Winv
                A_ = JW @ Ja.T + 1e-10 * np.eye(len(e))
                lam = np.linalg.solve(A_, e)
                dx = -(JW.T @ lam)
                used = active.copy()
                xn = x.copy()
                xn[active] += dx
                hit = ((xn < self.lower) | (xn > self.upper)) & active
                if not hit.any():
                    break
                active &= ~hit
            big = float(np.max(np.abs(dx))) if len(dx) else 0.0
            if big > 0.2:
                xn = x.copy()
                xn[used] += dx * (0.2 / big)
            x = np.clip(xn, self.lower, self.upper)
        return x, ep, ea, abs(er), False

    def track(
        self,
        q0,
        P,
        A,
        B=None,
        tol_m: float = 1e-4,
        tol_rad: float = 1e-4,
        max_step_rad: float = 0.02,
        max_step_m: float = 0.01,
        s=None,
    ) -> Track:
        """Solve every sample of P (n, 3), A (n, 3) (B (n, 3) or None) from q0, each from the
        previous solution. ``s`` (n,): arc lengths for the reasons (m)."""
        n = len(P)
        nq = len(q0)
        Q = np.empty((n, nq))
        pe, ae, re, st = (np.zeros(n) for _ in range(4))
        x = np.asarray(q0, float)
        x_prev = None
        step_lim = np.where(self.angular, max_step_rad, max_step_m)
        names = self.robot.position_names
        for k in range(n):
            # the warm start: the previous solution, moved on by its last change (a first-
            # order predictor; Newton then corrects a second-order error)
            guess = x if x_prev is None else np.clip(2.0 * x - x_prev, self.lower, self.upper)
            xn, ep, ea, er, _conv = self.solve(
                guess,
                P[k],
                A[k],
                None if B is None else B[k],
                tol_m=tol_m * 0.01,
                tol_rad=tol_rad * 0.01,
            )
            d = np.abs(xn - x)
            where = f"sample {k}" + (f" (s = {s[k]:.3f} m)" if s is not None else "")
            reason = ""
            if not (ep <= tol_m and ea <= tol_rad and er <= tol_rad):
                lim = [
                    names[i]
                    for i in np.flatnonzero(self.free)
                    if xn[i] <= self.lower[i] + 1e-9 or xn[i] >= self.upper[i] - 1e-9
                ]
                reason = (
                    f"{where}: the tool cannot follow the path (error {ep * 1000:.2f} mm, "
                    f"{math.degrees(max(ea, er)):.2f} deg"
                    + (f"; at the limit: {', '.join(lim)}" if lim else "")
                    + ")"
                )
            elif k > 0 and (d > step_lim).any():
                i = int(np.argmax(d / step_lim))
                reason = (
                    f"{where}: {names[i]} would jump by {d[i]:.4g} "
                    f"{'rad' if self.angular[i] else 'm'} between samples (a branch change)"
                )
            if reason:
                return Track(Q[:k], False, k, reason, pe[:k], ae[:k], re[:k], st[:k])
            Q[k], pe[k], ae[k], re[k] = xn, ep, ea, er
            st[k] = float(d.max()) if k else 0.0
            x_prev, x = (x if k else None), xn
        return Track(Q, True, -1, "", pe, ae, re, st)
