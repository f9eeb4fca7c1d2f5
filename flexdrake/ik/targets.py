"""What every IK mode reads from its caller: targets, approach directions, seed postures.

Shared by :mod:`.solver` (planner mode) and :mod:`.spline` (spline mode), below both, so that
neither imports the other for them.
"""

from __future__ import annotations

import numpy as np

from flexdrake.errors import InputError


def _vec3(x, name: str) -> np.ndarray:
    """``x`` as a finite (3,) float vector (metres); InputError naming ``name`` otherwise."""
    v = np.asarray(x, dtype=float).reshape(-1)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InputError(f"{name}: expected 3 finite numbers (metres), got {x!r}")
    return v


def unit_approach(approach) -> np.ndarray | None:
    """The approach direction as a unit (3,) vector, or None; InputError when zero."""
    if approach is None:
        return None
    app = _vec3(approach, "approach")
    norm = np.linalg.norm(app)
    if norm < 1e-9:
        raise InputError("approach: must be a non-zero direction")
    return app / norm


def q_start(robot, chain, q_seed) -> np.ndarray:
    """The seed posture (nq,) from None (the default pose), a dict or a vector."""
    if q_seed is None:
        return np.asarray(robot.q_default(), dtype=float)
    if isinstance(q_seed, dict):
        q = np.asarray(robot.q_default(), dtype=float)
        for k, v in q_seed.items():
            if k not in chain.names:
                raise InputError(f"q_seed: unknown position name {k!r}")
            q[chain.names.index(k)] = float(v)
        return q
    q = np.asarray(q_seed, dtype=float).reshape(-1)
    if q.shape != (chain.nq,) or not np.all(np.isfinite(q)):
        raise InputError(f"q_seed: expected {chain.nq} finite values, got shape {q.shape}")
    return q.copy()


def _angle(a, b) -> float:
    """The angle (rad) between two non-zero (3,) vectors."""
    c = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
