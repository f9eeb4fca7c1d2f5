"""The pump's flow budget: every cylinder and motor draws from one pump.

Each actuator i has a stroke coordinate y_i(q): the four pistons of every flexible joint
(:func:`flexdrake.robot.pistons.piston_strokes`), a cylinder on a joint (``lever * q``) or a
motor (``q``, with its displacement per radian). At (q, v) the pump must deliver

    flow(q, v) = sum_i A_i |y'_i| / eta,   y'_i = grad y_i(q) . v

with A_i the piston side when the cylinder extends (y'_i > 0) and the annulus when it
retracts (a motor: its displacement either way), and eta the volumetric efficiency. Along a
path q(s) this is ``flow = c(s) s'`` with ``c(s) = sum_i A_i(sign) |grad y_i . q'(s)| / eta``,
so the pump bound Q gives ``s' <= Q / c(s)``.
"""

from __future__ import annotations

import math

import numpy as np

from flexdrake.errors import SpecError
from flexdrake.robot.pistons import PISTON_ORDER, piston_strokes

M3S_TO_L_MIN = 60_000.0


class FlowModel:
    """The flow model of a robot (see the module docstring).

    robot : flexdrake.robot.Robot; hydraulics : HydraulicsSpec (default: the robot spec's)
    names : (n_act,) actuator names; A_ext, A_ret : (n_act,) m^2 (motors: m^3/rad)
    """

    def __init__(self, robot, hydraulics=None):
        spec = robot.spec
        hyd = hydraulics if hydraulics is not None else spec.hydraulics
        self.hydraulics = hyd
        self.nq = robot.nq
        self.eta = float(hyd.volumetric_efficiency)
        names, a_ext, a_ret = [], [], []
        # linear actuators: y = lever * q[index]
        self._lin_idx, self._lin_gain = [], []
        for a in hyd.actuators:
            if a.position not in robot.position_names:
                raise SpecError(
                    f"hydraulics.actuators: position {a.position!r} unknown; expected one of "
                    f"{', '.join(robot.position_names)}"
                )
            self._lin_idx.append(robot.index(a.position))
            if a.kind == "motor":
                self._lin_gain.append(1.0)
                a_ext.append(a.displacement_m3_rad)
                a_ret.append(a.displacement_m3_rad)
            else:
                self._lin_gain.append(a.lever_m_rad)
                ap = math.pi * (0.5 * a.bore_m) ** 2
                a_ext.append(ap)
                a_ret.append(ap - math.pi * (0.5 * a.rod_m) ** 2)
            names.append(f"{a.kind}:{a.position}")
        self._lin_idx = np.array(self._lin_idx, int)
        self._lin_gain = np.array(self._lin_gain, float)
        # flexible joints: four pistons each
        self._arm = []
        ap = math.pi * (0.5 * hyd.arm_piston_bore_m) ** 2
        aa = ap - math.pi * (0.5 * hyd.arm_piston_rod_m) ** 2
        for i in range(spec.arm.n_joints):
            ix, iy = robot.index(f"arm{i}_qx"), robot.index(f"arm{i}_qy")
            self._arm.append((ix, iy))
            for p in PISTON_ORDER:
                names.append(f"piston:arm{i}_{p}")
                a_ext.append(ap)
                a_ret.append(aa)
        self.r = float(spec.arm.piston_offset_m)
        self.h = float(spec.arm.piston_span_m)
        self.names = names
        self.A_ext = np.array(a_ext, float)
        self.A_ret = np.array(a_ret, float)
        self.n_act = len(names)

    # -- strokes ---------------------------------------------------------------------------
    def strokes(self, Q) -> np.ndarray:
        """(m, n_act) stroke coordinates y(q) of Q (m, nq): metres (motors: rad)."""
        Q = np.atleast_2d(np.asarray(Q, float))
        parts = [Q[:, self._lin_idx] * self._lin_gain]
        for ix, iy in self._arm:
            parts.append(piston_strokes(Q[:, ix], Q[:, iy], self.r, self.h))
        return np.concatenate(parts, axis=1)

    def stroke_rates(self, Q, V, eps: float = 1e-6) -> np.ndarray:
        """(m, n_act) y' = grad y(q) . v for rows of Q, V (m, nq) (central differences for the
        pistons, exact for the rest)."""
        Q = np.atleast_2d(np.asarray(Q, float))
        V = np.atleast_2d(np.asarray(V, float))
        parts = [V[:, self._lin_idx] * self._lin_gain]
        for ix, iy in self._arm:
            vx, vy = V[:, ix : ix + 1], V[:, iy : iy + 1]
            n = np.maximum(np.hypot(vx, vy), 1e-300)
            e = eps / n  # a step of eps rad along v
            qx, qy = Q[:, ix : ix + 1], Q[:, iy : iy + 1]
            yp = piston_strokes(qx + e * vx, qy + e * vy, self.r, self.h)[:, 0]
            ym = piston_strokes(qx - e * vx, qy - e * vy, self.r, self.h)[:, 0]
            parts.append((yp - ym) / (2 * e))
        return np.concatenate(parts, axis=1)

    def _areas(self, rates: np.ndarray) -> np.ndarray:
        return np.where(rates > 0, self.A_ext, self.A_ret)

    # -- flow ------------------------------------------------------------------------------
    def flow(self, Q, V) -> np.ndarray:
        """(m,) pump flow, m^3/s, at rows of Q, V (m, nq)."""
        y = self.stroke_rates(Q, V)
        return (self._areas(y) * np.abs(y)).sum(axis=1) / self.eta

    def flow_l_min(self, Q, V) -> np.ndarray:
        return self.flow(Q, V) * M3S_TO_L_MIN

    def path_coefficient(self, Q, dQ) -> np.ndarray:
        """(m,) c(s) (m^3 per unit of s): flow = c(s) s' along a path with q'(s) = dQ."""
        return self.flow(Q, dQ)

    def volume(self, q0, q1) -> float:
        """Displaced volume (m^3, drawn from the pump) no motion from q0 to q1 can beat:
        sum_i A_i |y_i(q1) - y_i(q0)| / eta (the area of the direction of travel)."""
        return float(self.volumes(q0, q1)[0])

    def volumes(self, Q0, Q1) -> np.ndarray:
        """(m,) m^3: :meth:`volume` of each row pair of Q0, Q1 (m, nq), in one pass."""
        dy = self.strokes(Q1) - self.strokes(Q0)
        return (self._areas(dy) * np.abs(dy)).sum(axis=1) / self.eta

    def max_rate_flow(self, v_max) -> float:
        """An upper bound (m^3/s) on the flow at any q with every |v_i| <= v_max[i]: the sum of
        the rate-limited flows. For a piston, |dy/dq| <= sqrt(r^2 + h^2 / 4) per axis."""
        v = np.asarray(v_max, float)
        total = float((self.A_ext * 0).sum())
        lin = np.maximum(self.A_ext[: len(self._lin_idx)], self.A_ret[: len(self._lin_idx)])
        total += float((lin * np.abs(self._lin_gain) * v[self._lin_idx]).sum())
        g = math.sqrt(self.r**2 + 0.25 * self.h**2)
        k = len(self._lin_idx)
        for j, (ix, iy) in enumerate(self._arm):
            a = np.maximum(
                self.A_ext[k + 4 * j : k + 4 * j + 4], self.A_ret[k + 4 * j : k + 4 * j + 4]
            )
            total += float(a.sum() * g * (v[ix] + v[iy]))
        return total / self.eta
