"""Fast least-squares fit of a clamped, uniform, non-rational B-spline to the arm's joint
origins, and exact arc lengths on it, for the IK's inner loop.

The same mathematics as :meth:`flexdrake.nurbs.NurbsCurve.fit`, ``u_at_length`` and
``point_at_length`` (a test checks they agree to 1e-9 m), specialised: the basis of a
clamped uniform knot vector is precomputed once per (control points, degree) as per-span
polynomial coefficients, so a fit is a few small matrix products instead of general NURBS
evaluation (about 10 times faster).
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


class _Basis:
    """Per-span power-basis coefficients of the B-spline basis: on span i (u in
    [b_i, b_{i+1}]) with t = u - b_i, N(u) = sum_j t^j C[i, j] (n,)."""

    def __init__(self, n: int, degree: int):
        from flexdrake.nurbs import _basis, clamped_uniform_knots

        self.n, self.p = n, degree
        self.knots = clamped_uniform_knots(n, degree)
        self.breaks = np.unique(self.knots)
        ns = len(self.breaks) - 1
        self.C = np.zeros((ns, degree + 1, n))
        for i in range(ns):
            a, b = self.breaks[i], self.breaks[i + 1]
            t = np.linspace(0.0, b - a, degree + 1)
            u = a + t
            u[-1] = b - 1e-12 * (b - a)  # stay inside the span
            t[-1] = u[-1] - a
            span, N = _basis(self.knots, degree, n, u)
            M = np.zeros((degree + 1, n))
            cols = span[:, None] - degree + np.arange(degree + 1)[None, :]
            M[np.arange(degree + 1)[:, None], cols] = N
            V = np.vander(t, degree + 1, increasing=True)
            self.C[i] = np.linalg.solve(V, M)
        j = np.arange(1, degree + 1, dtype=float)
        self.D = self.C[:, 1:, :] * j[None, :, None]  # derivative coefficients
        # Arc-length table: cells of each span, 8 Gauss-Legendre nodes per cell.
        sub = 16 * max(1, degree)
        self.cells = []
        for i in range(ns):
            edges = np.linspace(self.breaks[i], self.breaks[i + 1], sub + 1)
            for a, b in itertools.pairwise(edges):
                self.cells.append((i, a, b))
        ca = np.array([c[1] for c in self.cells])
        cb = np.array([c[2] for c in self.cells])
        self.cell_a, self.cell_b = ca, cb
        self.cell_span = np.array([c[0] for c in self.cells])
        x = ca[:, None] + (cb - ca)[:, None] * _GL_X[None, :]
        # GL nodes of every cell, then the cell edges (the right edge as a left limit)
        edges = np.concatenate([ca, cb[-1:]])
        espan = np.concatenate([self.cell_span, self.cell_span[-1:]])
        self.n_edges = len(edges)
        self.Dgrid = np.vstack(
            [
                self.deriv_matrix(x.reshape(-1), np.repeat(self.cell_span, 8)),
                self.deriv_matrix(edges, espan),
            ]
        )

    def _locate(self, u):
        i = np.searchsorted(self.breaks, u, side="right") - 1
        return np.clip(i, 0, len(self.breaks) - 2)

    def value_matrix(self, u, span=None) -> np.ndarray:
        """(m, n) basis values at parameters u (m,)."""
        i = self._locate(u) if span is None else span
        t = u - self.breaks[i]
        T = t[:, None] ** np.arange(self.p + 1)[None, :]
        return np.einsum("mj,mjn->mn", T, self.C[i])

    def deriv_matrix(self, u, span=None) -> np.ndarray:
        """(m, n) basis derivatives at parameters u (m,)."""
        i = self._locate(u) if span is None else span
        t = u - self.breaks[i]
        T = t[:, None] ** np.arange(self.p)[None, :]
        return np.einsum("mj,mjn->mn", T, self.D[i])


@lru_cache(maxsize=32)
def basis(n: int, degree: int) -> _Basis:
    return _Basis(n, degree)


def arc_table(B: _Basis, P: np.ndarray):
    """(cumulative arc length (cells + 1,) at the cell edges, speeds (cells + 1,) there) of
    the curve with control points P."""
    speed = np.linalg.norm(B.Dgrid @ P, axis=1)
    seg = (speed[: -B.n_edges].reshape(-1, 8) @ _GL_W) * (B.cell_b - B.cell_a)
    return np.concatenate([[0.0], np.cumsum(seg)]), speed[-B.n_edges :]


def u_at_length(B: _Basis, P: np.ndarray, table, s: np.ndarray) -> np.ndarray:
    """Parameters at arc lengths s (m,), clipped to the curve: cubic Hermite interpolation of
    u(s) in the table cell (du/ds = 1 / speed), then one Newton step with the exact partial
    Gauss-Legendre integral (error ~1e-12 m)."""
    cum, sp_edges = table
    s = np.clip(s, 0.0, cum[-1])
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(B.cell_a) - 1)
    a, b = B.cell_a[k], B.cell_b[k]
    h = cum[k + 1] - cum[k]
    ok = (h > 0) & (sp_edges[k] > 0) & (sp_edges[k + 1] > 0)
    hs = np.where(ok, h, 1.0)
    t = np.where(ok, (s - cum[k]) / hs, 0.0)
    m0 = np.where(ok, hs / np.where(ok, sp_edges[k], 1.0), b - a)
    m1 = np.where(ok, hs / np.where(ok, sp_edges[k + 1], 1.0), b - a)
    t2, t3 = t * t, t * t * t
    u = (2 * t3 - 3 * t2 + 1) * a + (t3 - 2 * t2 + t) * m0 + (-2 * t3 + 3 * t2) * b + (t3 - t2) * m1
    u = np.clip(u, a, b)
    span = B.cell_span[k]
    x = np.concatenate([(a[:, None] + (u - a)[:, None] * _GL_X[None, :]).reshape(-1), u])
    d = np.linalg.norm(B.deriv_matrix(x, np.concatenate([np.repeat(span, 8), span])) @ P, axis=1)
    m = len(u)
    f = cum[k] + (d[: 8 * m].reshape(m, 8) @ _GL_W) * (u - a)
    v = d[8 * m :]
    step = np.where(v > 0, (f - s) / np.where(v > 0, v, 1.0), 0.0)
    return np.clip(u - step, a, b)


def _lstsq_fixed_start(A: np.ndarray, X: np.ndarray) -> np.ndarray:
    R = X - A[:, :1] * X[0][None, :]
    M = A[:, 1:]
    rest = np.linalg.solve(M.T @ M, M.T @ R)
    return np.vstack([X[0], rest])


def fit_points(X: np.ndarray, s: np.ndarray, n_control: int, degree: int, iterations: int = 1):
    """Fit to points X (m, 3) at arc lengths s (m,) (s[0] = 0), the start fixed at X[0].

    Returns (control points (n, 3), knots, rms m): the RMS distance of X to the curve points
    at the arc lengths s (beyond the curve's end: along its end tangent).
    """
    B = basis(n_control, degree)
    A = B.value_matrix(np.clip(s / s[-1], 0.0, 1.0))
    P = _lstsq_fixed_start(A, X)
    for _ in range(iterations):
        table = arc_table(B, P)
        u = np.clip(u_at_length(B, P, table, s), 0.0, 1.0)
        P = _lstsq_fixed_start(B.value_matrix(u), X)
    table = arc_table(B, P)
    L = table[0][-1]
    u = u_at_length(B, P, table, np.minimum(s, L))
    C = B.value_matrix(u) @ P
    over = s > L
    if over.any():
        t = (B.deriv_matrix(np.array([1.0])) @ P)[0]
        t = t / max(np.linalg.norm(t), 1e-12)
        C[over] += (s[over] - L)[:, None] * t[None, :]
    rms = float(np.sqrt(np.mean(np.sum((X - C) ** 2, axis=1))))
    return P, B.knots, rms
