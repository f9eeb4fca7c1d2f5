"""Keyframes for Meshcat animations: which frames of a pose sequence three.js needs.

Meshcat's animation player interpolates between keyframes (positions linearly, rotations by
slerp), so a frame that the interpolation of its neighbours already reproduces is left out.
The rule is exact, not a guess: a frame is dropped only when every dropped frame between two
kept ones lies within ``tol_m`` (position) and ``tol_rad`` (rotation) of the interpolation
three.js will compute. A crawler standing still, or an arm waiting, costs two keyframes.
"""

from __future__ import annotations

import numpy as np


def quaternions(R: np.ndarray) -> np.ndarray:
    """(m, 4) unit quaternions (w, x, y, z) of rotation matrices R (m, 3, 3), signs made
    continuous (each within 90 deg of the previous, as slerp takes the short way)."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(R).as_quat()
    q = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    for k in range(1, len(q)):
        if np.dot(q[k], q[k - 1]) < 0:
            q[k] = -q[k]
    return q


def _slerp(qa: np.ndarray, qb: np.ndarray, s: np.ndarray) -> np.ndarray:
    d = float(np.clip(np.dot(qa, qb), -1.0, 1.0))
    if d < 0:
        qb, d = -qb, -d
    theta = np.arccos(d)
    if theta < 1e-9:
        return np.broadcast_to(qa, (len(s), 4))
    a = np.sin((1.0 - s) * theta) / np.sin(theta)
    b = np.sin(s * theta) / np.sin(theta)
    return a[:, None] * qa + b[:, None] * qb


def _segment_ok(P, Qn, i, j, tol_m, tol_rad) -> bool:
    if j - i < 2:
        return True
    k = np.arange(i + 1, j)
    s = (k - i) / (j - i)
    Pi = P[i] + s[:, None] * (P[j] - P[i])
    if np.max(np.linalg.norm(Pi - P[k], axis=1)) > tol_m:
        return False
    Qi = _slerp(Qn[i], Qn[j], s)
    d = np.abs(np.sum(Qi * Qn[k], axis=1)) / np.linalg.norm(Qi, axis=1)
    return bool(np.max(2.0 * np.arccos(np.clip(d, -1.0, 1.0))) <= tol_rad)


def keep_frames(
    P: np.ndarray,
    Qn: np.ndarray,
    tol_m: float = 5e-4,
    tol_rad: float = 5e-4,
    max_gap: int = 600,
) -> np.ndarray:
    """Indices (k,) int of the frames to keep, the first and last always.

    P : (m, 3) positions, metres; Qn : (m, 4) quaternions (continuous signs)
    max_gap : most frames between two keyframes
    """
    m = len(P)
    if m <= 2:
        return np.arange(m)
    keep = [0]
    i = 0
    while i < m - 1:
        # grow the segment by doubling, then bisect to its longest valid end
        good, step = i + 1, 1
        bad = None
        while True:
            j = min(i + step * 2, m - 1, i + max_gap)
            if j == good:
                break
            if _segment_ok(P, Qn, i, j, tol_m, tol_rad):
                good = j
                step *= 2
                if j >= m - 1 or j >= i + max_gap:
                    break
            else:
                bad = j
                break
        if bad is not None:
            lo, hi = good, bad
            while hi - lo > 1:
                mid = (lo + hi) // 2
                if _segment_ok(P, Qn, i, mid, tol_m, tol_rad):
                    lo = mid
                else:
                    hi = mid
            good = lo
        keep.append(good)
        i = good
    return np.asarray(keep, dtype=int)


def change_frames(values: np.ndarray) -> np.ndarray:
    """Indices (k,) of frame 0 and of every frame whose value differs from the previous one
    (for discrete tracks such as ``visible``)."""
    v = np.asarray(values)
    if len(v) == 0:
        return np.zeros(0, int)
    return np.flatnonzero(np.r_[True, v[1:] != v[:-1]])
