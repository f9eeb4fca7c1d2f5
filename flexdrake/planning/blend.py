"""Corner blends of a checked joint polyline, so that a detour need not stop at every corner
(issue 20 §1).

A shortened path is a polyline W (k, nq) whose straight legs were checked. Resting at each
corner (``Planner.time_segments``) follows it exactly; a cubic spline through the corners
(``timing.time_path``) is smooth but swings wide of long legs, and can be slower than
resting. :class:`BlendedPolyline` keeps every leg straight and rounds each interior corner
with a quadratic Bezier curve from ``d`` before it to ``d`` after it, ``d`` a fraction of
the shorter adjacent leg: the path is tangent-continuous, moves at unit speed in its
parameter at every junction (so the timed velocity is continuous), and stays within the
triangle of each corner (so within the waypoints' box, the joint limits kept). The timed
result is re-checked by the planner like every other timing.
"""

from __future__ import annotations

import numpy as np

from flexdrake.planning.timing import ToppraPath


class BlendedPolyline(ToppraPath):
    """A toppra geometric path (``__call__(s, order)``, ``dof``, ``path_interval``): the
    polyline ``W`` (k, nq) with each interior corner replaced by a quadratic Bezier curve
    from ``frac`` x the shorter adjacent leg before the corner to as far after it
    (``frac`` <= 0.5: the blends of one leg never overlap). Parameter: arc length along the
    legs (joint-space Euclidean, rad and m alike), twice the blend distance over a blend."""

    def __init__(self, W: np.ndarray, frac: float = 0.25):
        W = np.asarray(W, float)
        if len(W) < 2:
            raise ValueError("a blended polyline needs at least two waypoints")
        frac = float(np.clip(frac, 0.0, 0.5))
        L = np.linalg.norm(np.diff(W, axis=0), axis=1)
        keep = np.r_[True, L > 1e-12]  # repeated waypoints dropped
        W = W[keep]
        L = np.linalg.norm(np.diff(W, axis=0), axis=1)
        self._dof = W.shape[1]
        if len(W) < 2:  # one posture: a constant path of length 1
            self._pieces = [("line", 0.0, 1.0, W[0], np.zeros(self._dof))]
            self._ends = np.array([0.0, 1.0])
            self._s = (0.0, 1.0)
            return
        u = np.diff(W, axis=0) / L[:, None]  # unit directions of the legs
        d = np.zeros(len(W))  # blend distance at each waypoint (0 at the ends)
        for i in range(1, len(W) - 1):
            d[i] = frac * min(L[i - 1], L[i])
        pieces = []
        s = 0.0
        for i in range(len(W) - 1):
            a = W[i] + d[i] * u[i]  # the leg's straight part: from after one blend ...
            b = W[i + 1] - d[i + 1] * u[i]  # ... to before the next
            n = float(np.linalg.norm(b - a))
            if n > 1e-12:
                pieces.append(("line", s, s + n, a, (b - a) / n))
                s += n
            if i + 1 < len(W) - 1 and d[i + 1] > 1e-12:
                P0, P1 = b, W[i + 1]
                P2 = W[i + 1] + d[i + 1] * u[i + 1]
                span = 2.0 * d[i + 1]
                pieces.append(("bezier", s, s + span, (P0, P1, P2), span))
                s += span
        self._pieces = pieces
        self._ends = np.array([p[1] for p in pieces] + [pieces[-1][2]])
        self._s = (float(self._ends[0]), float(self._ends[-1]))

    def __call__(self, ss, order: int = 0):
        ss = np.atleast_1d(np.asarray(ss, float))
        out = np.zeros((len(ss), self._dof))
        k = np.clip(np.searchsorted(self._ends, ss, side="right") - 1, 0, len(self._pieces) - 1)
        for j in np.unique(k):
            sel = k == j
            kind, s0, s1, A, B = self._pieces[j]
            t = np.clip(ss[sel], s0, s1) - s0
            if kind == "line":
                if order == 0:
                    out[sel] = A + t[:, None] * B
                elif order == 1:
                    out[sel] = B
            else:
                P0, P1, P2 = A
                span = B
                v = (t / span)[:, None]
                if order == 0:
                    out[sel] = (1 - v) ** 2 * P0 + 2 * v * (1 - v) * P1 + v**2 * P2
                elif order == 1:
                    out[sel] = (2 * (1 - v) * (P1 - P0) + 2 * v * (P2 - P1)) / span
                else:
                    out[sel] = 2 * (P2 - 2 * P1 + P0) / span**2
        return out


def tighten_corners(W: np.ndarray, f: float = 0.15) -> np.ndarray:
    """W (k, nq) with two more points on each segment next to every interior corner (at the
    fraction ``f`` from it): a spline through them keeps closer to the checked polyline."""
    out = [W[0]]
    for i in range(1, len(W)):
        a, b = W[i - 1], W[i]
        if i > 1:
            out.append(a + f * (b - a))
        if i < len(W) - 1:
            out.append(b - f * (b - a))
        out.append(b)
    return np.array(out)
