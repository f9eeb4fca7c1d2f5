"""Piston strokes of a flexible-arm ball joint, from the bend angles, and the inverse.

Each universal joint (frames F on the parent, M on the child, ``R_FM = Rx(qx) Ry(qy)`` as in
Drake's UniversalJoint) is spanned by four pistons at distance ``r`` from the arm axis (the
frame's z), attached ``h/2`` before and after the joint centre. Directions in F: up = -x,
down = +x, left = +y, right = -y. A piston's *stroke* is its length minus its length when the
joint is straight (``h``); bending towards a piston shortens it.

For the unit directions ``u`` the attachment points are ``a_F = (r u, -h/2)`` and
``a_M = (r u, +h/2)``; the length is ``|R_FM a_M - a_F|``.
"""

from __future__ import annotations

import numpy as np

from flexdrake.errors import InputError

# Order of the last axis of every stroke array.
PISTON_ORDER = ("up", "down", "left", "right")
_U = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def _rotation(qx, qy):
    cx, sx, cy, sy = np.cos(qx), np.sin(qx), np.cos(qy), np.sin(qy)
    z = np.zeros_like(cx)
    # Rx(qx) @ Ry(qy), shape (..., 3, 3)
    return np.stack(
        [
            np.stack([cy, z, sy], -1),
            np.stack([sx * sy, cx, -sx * cy], -1),
            np.stack([-cx * sy, sx, cx * cy], -1),
        ],
        -2,
    )


def piston_strokes(qx, qy, offset_m: float, span_m: float) -> np.ndarray:
    """Strokes of the four pistons of one joint.

    qx, qy : float or (...,) array, rad; the joint's bend angles
    offset_m : float, piston line's distance r from the arm axis, m
    span_m : float, attachment distance h across the joint, m

    Returns (..., 4) float, m, in :data:`PISTON_ORDER` (up, down, left, right); 0 when straight.
    """
    qx, qy = np.broadcast_arrays(np.asarray(qx, float), np.asarray(qy, float))
    R = _rotation(qx, qy)
    r, h = float(offset_m), float(span_m)
    a_F = np.concatenate([r * _U, np.full((4, 1), -0.5 * h)], axis=1)  # (4, 3)
    a_M = np.concatenate([r * _U, np.full((4, 1), 0.5 * h)], axis=1)
    p = np.einsum("...ij,kj->...ki", R, a_M) - a_F  # (..., 4, 3)
    return np.linalg.norm(p, axis=-1) - h


def bend_from_strokes(strokes, offset_m: float, span_m: float, tol: float = 1e-13):
    """The bend angles (qx, qy) of one joint from its four piston strokes.

    strokes : (..., 4) float, m, in :data:`PISTON_ORDER`
    Returns (qx, qy), each (...,) float, rad. Uses the two opposed pairs: with ``d_k`` the dot
    products from the lengths, ``d_down - d_up = r h sin(qy)(1 + cos qx)`` and
    ``d_left - d_right = -r h sin(qx)(1 + cos qy)``, solved by Newton's method.
    Raises InputError when the strokes do not belong to any bend within +-90 degrees.
    """
    s = np.asarray(strokes, float)
    if s.shape[-1:] != (4,):
        raise InputError(f"strokes: expected shape (..., 4) (up, down, left, right), got {s.shape}")
    r, h = float(offset_m), float(span_m)
    length = s + h
    dot = (2.0 * (r * r + 0.25 * h * h) - length**2) / 2.0
    bx = (dot[..., 1] - dot[..., 0]) / (r * h)  # sin(qy)(1 + cos qx)
    by = -(dot[..., 2] - dot[..., 3]) / (r * h)  # sin(qx)(1 + cos qy)
    qy = np.arcsin(np.clip(bx / 2, -1, 1))
    qx = np.arcsin(np.clip(by / 2, -1, 1))
    for _ in range(50):
        cx, sx, cy, sy = np.cos(qx), np.sin(qx), np.cos(qy), np.sin(qy)
        f1 = sy * (1 + cx) - bx
        f2 = sx * (1 + cy) - by
        # Jacobian of (f1, f2) with respect to (qx, qy).
        j11, j12 = -sy * sx, cy * (1 + cx)
        j21, j22 = cx * (1 + cy), -sx * sy
        det = j11 * j22 - j12 * j21
        dqx = (j22 * f1 - j12 * f2) / det
        dqy = (-j21 * f1 + j11 * f2) / det
        qx, qy = qx - dqx, qy - dqy
        if np.all(np.abs(dqx) + np.abs(dqy) < tol):
            break
    check = piston_strokes(qx, qy, r, h)
    if not np.all(np.abs(check - s) < 1e-6 * max(1.0, h)) or np.any(np.abs(qx) > np.pi / 2):
        raise InputError("strokes: inconsistent piston strokes (no bend within +-90 deg fits them)")
    return qx, qy
