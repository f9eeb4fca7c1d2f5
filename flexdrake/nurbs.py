"""Exact, vectorized NURBS curves in 3-D (our own; Drake's B-splines carry no rational weights).

A NURBS curve of degree ``p`` with control points ``P_i`` (n, 3), weights ``w_i`` (n,) and a
knot vector ``U`` (n + p + 1,) is

    C(u) = sum_i N_{i,p}(u) w_i P_i / sum_i N_{i,p}(u) w_i,      u in [U[p], U[n]].

It is evaluated as a 4-row homogeneous B-spline ``(w P, w)`` followed by a divide. Basis
functions come from the Cox-de Boor recurrence (The NURBS Book, algorithm A2.2), vectorized
over the parameters; derivatives from the derivative B-splines of the homogeneous curve and
the quotient rule (The NURBS Book, eq. 4.8).

Arc length uses Gauss-Legendre quadrature on a fine table, and its inverse a few Newton steps
from that table, so :meth:`NurbsCurve.point_at_length` is exact to ~1e-9 of the length.
"""

from __future__ import annotations

import math
from math import comb

import numpy as np

from flexdrake.errors import InputError

__all__ = ["NurbsCurve", "clamped_uniform_knots"]

# 8-point Gauss-Legendre nodes and weights on [0, 1].
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_GL_X = 0.5 * (_GL_X + 1.0)
_GL_W = 0.5 * _GL_W


def clamped_uniform_knots(n: int, degree: int) -> np.ndarray:
    """Clamped, uniform knots on [0, 1] for ``n`` control points.

    Returns
    -------
    knots : (n + degree + 1,) float
    """
    inner = np.linspace(0.0, 1.0, n - degree + 1)
    return np.concatenate([np.zeros(degree), inner, np.ones(degree)])


def _basis(knots: np.ndarray, degree: int, n: int, u: np.ndarray):
    """Non-zero basis functions at parameters ``u``.

    Returns
    -------
    span : (m,) int, the knot span index i with U[i] <= u < U[i+1] (last span at the end)
    N : (m, degree + 1) float, N[:, r] = N_{span - degree + r, degree}(u)
    """
    # Last non-empty span inside the domain handles u == U[n].
    span = np.searchsorted(knots, u, side="right") - 1
    span = np.clip(span, degree, n - 1)
    # Skip back over empty spans so that U[span] < U[span + 1] always holds.
    while True:
        empty = knots[span + 1] <= knots[span]
        if not empty.any():
            break
        span = np.where(empty, span - 1, span)
    m = u.shape[0]
    N = np.zeros((m, degree + 1))
    N[:, 0] = 1.0
    left = np.zeros((m, degree + 1))
    right = np.zeros((m, degree + 1))
    for j in range(1, degree + 1):
        left[:, j] = u - knots[span + 1 - j]
        right[:, j] = knots[span + j] - u
        saved = np.zeros(m)
        for r in range(j):
            temp = N[:, r] / (right[:, r + 1] + left[:, j - r])
            N[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        N[:, j] = saved
    return span, N


class NurbsCurve:
    """A rational B-spline curve in 3-D.

    Parameters
    ----------
    control_points : (n, 3) float, metres
    weights : (n,) float > 0, optional (default all 1: a plain B-spline)
    degree : int, 1 <= degree <= n - 1 (default 3)
    knots : (n + degree + 1,) float, non-decreasing, optional (default clamped and uniform on
        [0, 1]). The parameter domain is [knots[degree], knots[n]].
    """

    def __init__(self, control_points, weights=None, degree: int = 3, knots=None):
        P = np.asarray(control_points, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
            raise InputError(
                f"control_points: expected an (n, 3) array with n >= 2, got shape {P.shape}"
            )
        if not np.all(np.isfinite(P)):
            raise InputError("control_points: all values must be finite")
        n = P.shape[0]
        if isinstance(degree, bool) or int(degree) != degree or degree < 1:
            raise InputError(f"degree: expected an integer >= 1, got {degree!r}")
        degree = int(degree)
        if degree > n - 1:
            raise InputError(
                f"degree: {degree} is too high for {n} control points (expected degree <= {n - 1})"
            )
        if weights is None:
            w = np.ones(n)
        else:
            w = np.asarray(weights, dtype=float).reshape(-1)
            if w.shape[0] != n:
                raise InputError(
                    f"weights: expected {n} values (one per control point), got {w.shape[0]}"
                )
            if not np.all(np.isfinite(w)) or np.any(w <= 0.0):
                raise InputError(f"weights: all must be finite and > 0, got min {w.min()!r}")
        if knots is None:
            U = clamped_uniform_knots(n, degree)
        else:
            U = np.asarray(knots, dtype=float).reshape(-1)
            if U.shape[0] != n + degree + 1:
                raise InputError(
                    f"knots: expected n + degree + 1 = {n + degree + 1} values for {n} control "
                    f"points of degree {degree}, got {U.shape[0]}"
                )
            if not np.all(np.isfinite(U)):
                raise InputError("knots: all values must be finite")
            if np.any(np.diff(U) < 0.0):
                raise InputError("knots: must be non-decreasing")
            if not U[n] > U[degree]:
                raise InputError(
                    f"knots: empty domain, knots[{degree}] = {U[degree]} must be < "
                    f"knots[{n}] = {U[n]}"
                )
            inner = U[degree + 1 : n]
            inner = inner[(inner > U[degree]) & (inner < U[n])]
            if inner.size:
                _, counts = np.unique(inner, return_counts=True)
                if counts.max() > degree:
                    raise InputError(
                        f"knots: an interior knot repeats {counts.max()} times, more than the "
                        f"degree {degree} (the curve would be discontinuous)"
                    )
        self._P = P
        self._w = w
        self._p = degree
        self._U = U
        self._n = n
        self._Pw = np.hstack([P * w[:, None], w[:, None]])  # (n, 4) homogeneous
        self._derivs: list[tuple[np.ndarray, np.ndarray, int]] = [(self._Pw, U, degree)]
        self._table = None
        self._breaks = np.unique(U[degree : n + 1])
        self._coef = None
        db = np.diff(self._breaks)
        self._uniform = bool(np.all(np.abs(db - db.mean()) <= 1e-12 * db.mean()))

    # -- properties -------------------------------------------------------------------------
    @property
    def control_points(self) -> np.ndarray:
        """(n, 3) float, metres (a copy)."""
        return self._P.copy()

    @property
    def weights(self) -> np.ndarray:
        """(n,) float (a copy)."""
        return self._w.copy()

    @property
    def degree(self) -> int:
        return self._p

    @property
    def knots(self) -> np.ndarray:
        """(n + degree + 1,) float (a copy)."""
        return self._U.copy()

    @property
    def domain(self) -> tuple[float, float]:
        """(u_start, u_end): the parameter domain."""
        return float(self._U[self._p]), float(self._U[self._n])

    def __repr__(self) -> str:
        return f"NurbsCurve(n={self._n}, degree={self._p}, domain={self.domain})"

    # -- evaluation -------------------------------------------------------------------------
    def _params(self, u) -> np.ndarray:
        u = np.asarray(u, dtype=float)
        if u.ndim != 1:
            raise InputError(f"u: expected a (m,) array of parameters, got shape {u.shape}")
        a, b = self.domain
        tol = 1e-12 * max(1.0, abs(a), abs(b))
        if u.size and (u.min() < a - tol or u.max() > b + tol or not np.all(np.isfinite(u))):
            raise InputError(f"u: parameters must lie in the domain [{a}, {b}]")
        return np.clip(u, a, b)

    def _homogeneous_derivative(self, k: int):
        """Control points, knots and degree of the k-th derivative of the homogeneous curve."""
        k = min(k, self._p)
        while len(self._derivs) <= k:
            Q, U, p = self._derivs[-1]
            denom = U[p + 1 : p + Q.shape[0]] - U[1 : Q.shape[0]]
            diff = Q[1:] - Q[:-1]
            with np.errstate(divide="ignore", invalid="ignore"):
                Qd = np.where(denom[:, None] > 0.0, p * diff / denom[:, None], 0.0)
            self._derivs.append((Qd, U[1:-1], p - 1))
        return self._derivs[k]

    def _de_boor_h(self, u: np.ndarray, k: int) -> np.ndarray:
        """The k-th derivative of the homogeneous curve at u by Cox-de Boor: (m, 4)."""
        if k > self._p:
            return np.zeros((u.shape[0], 4))
        Q, U, p = self._homogeneous_derivative(k)
        span, N = _basis(U, p, Q.shape[0], u)
        idx = span[:, None] - p + np.arange(p + 1)[None, :]
        return np.einsum("mr,mrc->mc", N, Q[idx])

    def _taylor(self, k: int) -> np.ndarray:
        """Per knot span, Taylor coefficients of the k-th derivative of the homogeneous curve
        about the span start, laid out for Horner: (p + 1 - k, 4, n_spans)."""
        if self._coef is None:
            a = self._breaks[:-1]
            fact = np.cumprod([1.0, *range(1, self._p + 1)])
            H = [self._de_boor_h(a, j).T / fact[j] for j in range(self._p + 1)]
            self._coef = [np.ascontiguousarray(np.stack(H, axis=0))]
        while len(self._coef) <= min(k, self._p):
            c = self._coef[-1]
            mult = np.arange(1, c.shape[0], dtype=float)[:, None, None]
            self._coef.append(np.ascontiguousarray(c[1:] * mult))
        return self._coef[k]

    def _locate(self, u: np.ndarray):
        """Span index of each parameter and the local parameter from the span start."""
        b = self._breaks
        last = b.shape[0] - 2
        if self._uniform:
            i = np.floor((u - b[0]) * (last + 1) / (b[-1] - b[0])).astype(np.intp)
        elif last < 16:  # few spans: counting comparisons beats a binary search
            i = np.zeros(u.shape[0], dtype=np.intp)
            for bj in b[1:-1]:
                i += u >= bj
        else:
            i = np.searchsorted(b, u, side="right") - 1
        np.clip(i, 0, last, out=i)
        return i, u - b.take(i)

    def _eval_h(self, loc, k: int) -> np.ndarray:
        """The k-th derivative of the homogeneous curve (Horner on each span's Taylor
        polynomial): (4, m)."""
        i, t = loc
        if k > self._p:
            return np.zeros((4, i.shape[0]))
        c = self._taylor(k)
        out = np.empty((4, i.shape[0]))
        for r in range(4):  # row by row: 1-D takes and in-place ops are the fastest numpy path
            acc = c[-1, r].take(i)
            for j in range(c.shape[0] - 2, -1, -1):
                acc *= t
                acc += c[j, r].take(i)
            out[r] = acc
        return out

    def evaluate(self, u) -> np.ndarray:
        """Points on the curve.

        Parameters
        ----------
        u : (m,) float, parameters in :attr:`domain`

        Returns
        -------
        points : (m, 3) float, metres
        """
        H = self._eval_h(self._locate(self._params(u)), 0)
        H[:3] /= H[3]
        return H[:3].T

    def derivative(self, u, order: int = 1) -> np.ndarray:
        """The ``order``-th derivative dC^k/du^k.

        Parameters
        ----------
        u : (m,) float, parameters in :attr:`domain`
        order : int >= 0

        Returns
        -------
        d : (m, 3) float, metres per unit parameter^order
        """
        if isinstance(order, bool) or int(order) != order or order < 0:
            raise InputError(f"order: expected an integer >= 0, got {order!r}")
        order = int(order)
        loc = self._locate(self._params(u))
        H = [self._eval_h(loc, k) for k in range(order + 1)]
        w0 = H[0][3]
        C = [H[0][:3] / w0]
        for k in range(1, order + 1):
            v = H[k][:3]
            for i in range(1, k + 1):
                v -= comb(k, i) * H[i][3] * C[k - i]
            v /= w0
            C.append(v)
        return C[order].T

    # -- arc length -------------------------------------------------------------------------
    def _speed(self, u: np.ndarray) -> np.ndarray:
        return np.linalg.norm(self.derivative(u, 1), axis=1)

    def _arc_table(self):
        """(u_grid, s_grid, speed_grid): cumulative arc length, and the speed |dC/du|, at a
        fine grid inside every knot span."""
        if self._table is None:
            breaks = self._breaks
            sub = 16 * max(1, self._p)
            grid = [
                np.linspace(breaks[i], breaks[i + 1], sub + 1)[:-1] for i in range(len(breaks) - 1)
            ]
            ug = np.concatenate([*grid, breaks[-1:]])
            a, b = ug[:-1], ug[1:]
            x = a[:, None] + (b - a)[:, None] * _GL_X[None, :]
            # Speeds at each cell's two ends; the right end as a left limit (the speed may
            # jump at a knot of a C0 curve).
            b_left = b - 1e-13 * (b - a)
            sp = self._speed(np.concatenate([x.reshape(-1), a, b_left]))
            seg = (sp[: x.size].reshape(x.shape) * _GL_W[None, :]).sum(axis=1) * (b - a)
            ends = sp[x.size :].reshape(2, -1)
            self._table = (ug, np.concatenate([[0.0], np.cumsum(seg)]), ends)
        return self._table

    def length(self) -> float:
        """Total arc length, metres."""
        return float(self._arc_table()[1][-1])

    def _length_and_speed(self, u: np.ndarray):
        """Arc length to u and the speed at u, from one evaluation."""
        ug, sg, _ = self._arc_table()
        k = np.clip(np.searchsorted(ug, u, side="right") - 1, 0, len(ug) - 2)
        a = ug[k]
        x = a[:, None] + (u - a)[:, None] * _GL_X[None, :]
        sp = self._speed(np.concatenate([x.reshape(-1), u]))
        s = sg[k] + (sp[: x.size].reshape(x.shape) * _GL_W[None, :]).sum(axis=1) * (u - a)
        return s, sp[x.size :]

    def length_at(self, u) -> np.ndarray:
        """Arc length from the start of the domain to each parameter.

        Parameters
        ----------
        u : (m,) float

        Returns
        -------
        s : (m,) float, metres
        """
        return self._length_and_speed(self._params(u))[0]

    def u_at_length(self, s, newton_steps: int = 2) -> np.ndarray:
        """Parameters at given arc lengths from the start (the inverse of :meth:`length_at`):
        cubic Hermite interpolation of u(s) in the arc table (du/ds = 1 / speed), then Newton.

        Parameters
        ----------
        s : (m,) float, metres, clipped to [0, length()]

        Returns
        -------
        u : (m,) float
        """
        s = np.asarray(s, dtype=float)
        if s.ndim != 1 or not np.all(np.isfinite(s)):
            raise InputError(f"s: expected a finite (m,) array of arc lengths, got shape {s.shape}")
        ug, sg, spg = self._arc_table()
        s = np.clip(s, 0.0, sg[-1])
        k = np.clip(np.searchsorted(sg, s, side="right") - 1, 0, len(ug) - 2)
        lo, hi = ug[k], ug[k + 1]
        h = sg[k + 1] - sg[k]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(h > 0.0, (s - sg[k]) / h, 0.0)
            sp0, sp1 = spg[0, k], spg[1, k]
            ok = (sp0 > 0.0) & (sp1 > 0.0)
            m0 = np.where(ok, h / sp0, hi - lo)
            m1 = np.where(ok, h / sp1, hi - lo)
        t2, t3 = t * t, t * t * t
        u = (
            (2 * t3 - 3 * t2 + 1) * lo
            + (t3 - 2 * t2 + t) * m0
            + (-2 * t3 + 3 * t2) * hi
            + (t3 - t2) * m1
        )
        u = np.clip(u, lo, hi)
        for _ in range(newton_steps):
            f, sp = self._length_and_speed(u)
            with np.errstate(divide="ignore", invalid="ignore"):
                step = np.where(sp > 0.0, (f - s) / sp, 0.0)
            u = np.clip(u - step, lo, hi)  # s is monotone, the root stays in its table cell
        return u

    def point_at_length(self, s) -> np.ndarray:
        """Points at given arc lengths from the start.

        Parameters
        ----------
        s : (m,) float, metres, clipped to [0, length()]

        Returns
        -------
        points : (m, 3) float, metres
        """
        return self.evaluate(self.u_at_length(s))

    # -- construction -----------------------------------------------------------------------
    @classmethod
    def fit(
        cls,
        points,
        n_control: int,
        degree: int = 3,
        params=None,
        fix_start: bool = True,
        start_tangent=None,
    ) -> NurbsCurve:
        """Least-squares B-spline (weights 1) with clamped uniform knots through ``points``.

        Parameters
        ----------
        points : (m, 3) float, metres, in order along the curve, m >= n_control
        n_control : int, number of control points, >= degree + 1
        degree : int
        params : (m,) float in [0, 1], optional (default: chord-length parameters)
        fix_start : bool, the curve starts exactly at points[0]
        start_tangent : (3,) float, optional; with ``fix_start``, the second control point is
            constrained to the line from points[0] along this direction (a tangent start)

        Returns
        -------
        curve : NurbsCurve
        """
        X = np.asarray(points, dtype=float)
        if X.ndim != 2 or X.shape[1] != 3:
            raise InputError(f"points: expected an (m, 3) array, got shape {X.shape}")
        if n_control < degree + 1 or X.shape[0] < n_control:
            raise InputError(
                f"n_control: need degree + 1 <= n_control <= len(points), got {n_control} "
                f"for degree {degree} and {X.shape[0]} points"
            )
        if params is None:
            d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(X, axis=0), axis=1))])
            if d[-1] <= 0.0:
                raise InputError("points: all points coincide, cannot fit a curve")
            params = d / d[-1]
        t = np.asarray(params, dtype=float)
        U = clamped_uniform_knots(n_control, degree)
        span, N = _basis(U, degree, n_control, np.clip(t, 0.0, 1.0))
        A = np.zeros((X.shape[0], n_control))
        rows = np.arange(X.shape[0])[:, None]
        A[rows, span[:, None] - degree + np.arange(degree + 1)[None, :]] = N
        if not fix_start:
            P = np.linalg.lstsq(A, X, rcond=None)[0]
            return cls(P, degree=degree, knots=U)
        P0 = X[0]
        R = X - A[:, :1] * P0[None, :]
        if start_tangent is None:
            rest = np.linalg.lstsq(A[:, 1:], R, rcond=None)[0]
            return cls(np.vstack([P0, rest]), degree=degree, knots=U)
        # P1 = P0 + a * tangent: unknowns a (1) and P2.. (n-2, 3), solved jointly.
        tan = np.asarray(start_tangent, dtype=float)
        tan = tan / np.linalg.norm(tan)
        R = R - A[:, 1:2] * P0[None, :]
        m, k = X.shape[0], n_control - 2
        M = np.zeros((3 * m, 1 + 3 * k))
        for c in range(3):
            M[c::3, 0] = A[:, 1] * tan[c]
            M[c::3, 1 + c :: 3] = A[:, 2:]
        sol = np.linalg.lstsq(M, R.reshape(-1), rcond=None)[0]
        P1 = P0 + max(sol[0], 0.0) * tan
        rest = sol[1:].reshape(k, 3)
        return cls(np.vstack([P0, P1, rest]), degree=degree, knots=U)


def resample_polyline(P: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """(s (m,), points (m, 3)): the polyline P (k, 3) resampled every <= ``spacing`` m along
    its length, its vertices kept; s is the arc length (m) of each point."""
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    pts = [P[:1]]
    ss = [np.zeros(1)]
    s0 = 0.0
    for i, L in enumerate(seg):
        if L <= 0:
            continue
        k = max(1, math.ceil(L / spacing - 1e-9))
        u = np.arange(1, k + 1) / k
        pts.append(P[i] + u[:, None] * (P[i + 1] - P[i]))
        ss.append(s0 + u * L)
        s0 += L
    return np.concatenate(ss), np.vstack(pts)
