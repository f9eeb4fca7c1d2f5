"""Compiled (numba) forward kinematics: :meth:`Kinematics.poses` for one configuration in
microseconds (numpy pays about 30 calls per joint whatever the batch size, Drake's body
poses about 30 us per configuration through its Python binding).

The same chain and the same formulas as :class:`flexdrake.world.kinematics.Kinematics`
(which stays the reference: tested equal to Drake's ``CalcPoseInWorld``): for a joint from
parent P to child C, ``X_WC = X_WP X_PC(0) J(q)``, J revolute ``Rot(axis, q)`` (Rodrigues,
from the precomputed ``R0 K`` and ``R0 K K``), prismatic ``Trans(axis q)``, universal
``Rx(qx) Ry(qy)``, planar ``Trans(x, y, 0) Rz(yaw)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TYPES = {"fixed": 0, "revolute": 1, "prismatic": 2, "universal": 3, "planar": 4}


@njit(cache=True, nogil=True)
def _fk_one(q, link, parent, typ, R0, p0, qi, A, T, R, p):
    """Link poses at q (nq,) into R (nl, 3, 3), p (nl, 3); the steps' arrays as
    :class:`CompiledKinematics` holds them (parents before children)."""
    Rpc = np.empty((3, 3))
    M = np.empty((3, 3))
    ppc = np.empty(3)
    for s in range(link.shape[0]):
        k = link[s]
        t = typ[s]
        if parent[s] < 0:
            for i in range(3):
                p[k, i] = p0[s, i]
                for j in range(3):
                    R[k, i, j] = R0[s, i, j]
            continue
        for i in range(3):
            ppc[i] = p0[s, i]
            for j in range(3):
                Rpc[i, j] = R0[s, i, j]
        if t == 1 or t == 4:  # revolute; planar's yaw: R0 + sin a R0 K + (1 - cos a) R0 K K
            a = q[qi[s, 2]] if t == 4 else q[qi[s, 0]]
            sa, ca = math.sin(a), 1.0 - math.cos(a)
            for i in range(3):
                for j in range(3):
                    Rpc[i, j] = R0[s, i, j] + sa * T[s, 0, i, j] + ca * T[s, 1, i, j]
            if t == 4:  # ppc = p0 + R0 (x, y, 0)
                x, y = q[qi[s, 0]], q[qi[s, 1]]
                for i in range(3):
                    ppc[i] = p0[s, i] + R0[s, i, 0] * x + R0[s, i, 1] * y
        elif t == 2:  # ppc = p0 + q (R0 axis)
            v = q[qi[s, 0]]
            for i in range(3):
                ppc[i] = p0[s, i] + v * A[s, i]
        elif t == 3:  # R0 (Rx Ry), Rx = I + sin K_x + (1 - cos) K_x K_x (T[s, 0], T[s, 1])
            ax, ay = q[qi[s, 0]], q[qi[s, 1]]
            sx, cx = math.sin(ax), 1.0 - math.cos(ax)
            sy, cy = math.sin(ay), 1.0 - math.cos(ay)
            for i in range(3):
                for j in range(3):
                    acc = 0.0
                    for m in range(3):
                        ex = 1.0 if i == m else 0.0
                        ey = 1.0 if m == j else 0.0
                        rx = ex + sx * T[s, 0, i, m] + cx * T[s, 1, i, m]
                        ry = ey + sy * T[s, 2, m, j] + cy * T[s, 3, m, j]
                        acc += rx * ry
                    M[i, j] = acc
            for i in range(3):
                for j in range(3):
                    Rpc[i, j] = (
                        R0[s, i, 0] * M[0, j] + R0[s, i, 1] * M[1, j] + R0[s, i, 2] * M[2, j]
                    )
        b = parent[s]
        for i in range(3):
            p[k, i] = p[b, i] + R[b, i, 0] * ppc[0] + R[b, i, 1] * ppc[1] + R[b, i, 2] * ppc[2]
            for j in range(3):
                R[k, i, j] = (
                    R[b, i, 0] * Rpc[0, j] + R[b, i, 1] * Rpc[1, j] + R[b, i, 2] * Rpc[2, j]
                )


@njit(cache=True, nogil=True)
def _fk_many(Q, link, parent, typ, R0, p0, qi, A, T, R, p):
    for m in range(Q.shape[0]):
        _fk_one(Q[m], link, parent, typ, R0, p0, qi, A, T, R[m], p[m])


class CompiledKinematics:
    """The compiled link poses of a :class:`Kinematics` (its steps as arrays)."""

    def __init__(self, kin):
        steps = kin.steps
        n = len(steps)
        self.n_links = len(kin.link_names)
        self.link = np.array([s.link for s in steps], np.int64)
        self.parent = np.array([s.parent for s in steps], np.int64)
        unknown = [s.type for s in steps if s.type not in _TYPES]
        if unknown:
            raise NotImplementedError(f"joint type {unknown[0]!r}")
        self.typ = np.array([_TYPES[s.type] for s in steps], np.int64)
        self.R0 = np.array([s.R0 for s in steps], float).reshape(n, 3, 3)
        self.p0 = np.array([s.p0 for s in steps], float).reshape(n, 3)
        self.qi = np.zeros((n, 3), np.int64)
        self.A = np.zeros((n, 3))
        self.T = np.zeros((n, 4, 3, 3))
        for k, s in enumerate(steps):
            self.qi[k, : len(s.qi)] = s.qi
            if s.type == "prismatic":
                self.A[k] = s.R0 @ s.axes[0]
            for j, (K, KK) in enumerate(s.terms):
                self.T[k, 2 * j], self.T[k, 2 * j + 1] = K, KK
        self.args = (self.link, self.parent, self.typ, self.R0, self.p0, self.qi, self.A, self.T)

    def one(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (1, nl, 3, 3), p (1, nl, 3)) at q (nq,), as :meth:`Kinematics.poses`."""
        R = np.empty((1, self.n_links, 3, 3))
        p = np.empty((1, self.n_links, 3))
        _fk_one(np.asarray(q, float), *self.args, R[0], p[0])
        return R, p

    def many(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(R (m, nl, 3, 3), p (m, nl, 3)) of every row of Q (m, nq)."""
        Q = np.ascontiguousarray(Q, float)
        R = np.empty((len(Q), self.n_links, 3, 3))
        p = np.empty((len(Q), self.n_links, 3))
        _fk_many(Q, *self.args, R, p)
        return R, p
