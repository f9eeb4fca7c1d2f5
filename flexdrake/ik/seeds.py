"""Seeds for the spline IK: the geometric seed (the column turned toward the target, the arm
bent along a constant-curvature arc whose continuation by the wrist lands nearest the
target) and diverse random seeds within the plant's limits."""

from __future__ import annotations

import numpy as np

from flexdrake.ik.reach import tcp_path


def _any_perpendicular(t):
    a = np.array([0.0, 0.0, 1.0]) if abs(t[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    v = np.cross(t, a)
    return v / np.linalg.norm(v)


def root_revolute(chain, free):
    """The root-most free revolute joint on the tcp's path (turn1 by default), or None."""
    path = tcp_path(chain)
    for e in reversed(path.joints or []):
        if e["type"] == "revolute" and free[e["positions"]].all():
            return e
    return None


def aim(chain, q, target, free) -> np.ndarray:
    """Turn the root-most free revolute joint so that the tcp's azimuth about its axis is the
    target's (within the joint's limits)."""
    e = root_revolute(chain, free)
    q = q.copy()
    if e is None:
        return q
    chain.set_q(q)
    X_WF = e["joint"].frame_on_parent().CalcPoseInWorld(chain.context)
    a = X_WF.rotation().matrix() @ e["axis"]
    o = X_WF.translation()
    u = chain.tcp_frame.CalcPoseInWorld(chain.context).translation() - o
    v = np.asarray(target, float) - o
    u = u - (u @ a) * a
    v = v - (v @ a) * a
    if np.linalg.norm(u) < 1e-9 or np.linalg.norm(v) < 1e-9:
        return q
    ang = np.arctan2(np.cross(u, v) @ a, u @ v)
    i = int(e["positions"][0])
    lo, hi = chain.lower[i], chain.upper[i]
    x = q[i] + ang
    for cand in (x, x - 2 * np.pi, x + 2 * np.pi):
        if lo <= cand <= hi:
            q[i] = cand
            return q
    q[i] = np.clip(x, lo, hi)
    return q


def bend_arc(chain, q, n_W, kappa: float) -> np.ndarray:
    """Bend every arm joint in the plane of the arm's root axis and ``n_W`` so that the joint
    origins lie on an arc of curvature ``kappa`` (1/m), within the box limits."""
    q = q.copy()
    seg = chain.seg
    beta = kappa * np.concatenate([[0.5 * seg[0]], 0.5 * (seg[:-1] + seg[1:])])
    chain.set_q(q)
    z0 = chain.parent_frames[0].CalcPoseInWorld(chain.context).rotation().matrix()[:, 2]
    b = np.cross(z0, n_W)
    nb = np.linalg.norm(b)
    b = b / nb if nb > 1e-9 else _any_perpendicular(z0)
    for i in range(len(chain.qx)):
        chain.set_q(q)
        R_WF = chain.parent_frames[i].CalcPoseInWorld(chain.context).rotation().matrix()
        z = R_WF[:, 2]
        d_W = np.cos(beta[i]) * z + np.sin(beta[i]) * np.cross(b, z)
        d_F = R_WF.T @ d_W
        # Rx(a) Ry(b) e_z = (sin b, -sin a cos b, cos a cos b)
        q[chain.qy[i]] = np.arcsin(np.clip(d_F[0], -1.0, 1.0))
        q[chain.qx[i]] = np.arctan2(-d_F[1], d_F[2])
        q = chain.project(q)
    return q


def geometric_seed(chain, q, target, free, cfg) -> np.ndarray:
    """The column aimed at the target and the arm on the arc (in the plane of the root axis
    and the target) whose continuation by the wrist lands nearest the target."""
    q = aim(chain, chain.project(q), target, free)
    if not free[chain.qx].all():
        return unstraighten(chain, q, cfg.seed_bend_rad)
    chain.set_q(q)
    p0 = chain.origin_frames[0].CalcPoseInWorld(chain.context).translation()
    t0 = chain.parent_frames[0].CalcPoseInWorld(chain.context).rotation().matrix()[:, 2]
    tip = chain.origin_frames[-1].CalcPoseInWorld(chain.context).translation()
    reach = np.linalg.norm(chain.tcp_frame.CalcPoseInWorld(chain.context).translation() - tip)
    toward = np.asarray(target, float) - p0
    n = toward - (toward @ t0) * t0
    n = n / np.linalg.norm(n) if np.linalg.norm(n) > 1e-9 else _any_perpendicular(t0)
    L = chain.arc[-1]
    ks = np.linspace(0.0, len(chain.qx) * chain.bend / L, 41)
    th = ks * L
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(ks > 0, np.sin(th) / ks, L)
        b = np.where(ks > 0, (1 - np.cos(th)) / ks, 0.0)
    ends = p0 + a[:, None] * t0 + b[:, None] * n
    tans = np.cos(th)[:, None] * t0 + np.sin(th)[:, None] * n
    k = ks[int(np.argmin(np.linalg.norm(ends + reach * tans - target, axis=1)))]
    k = max(k, cfg.seed_bend_rad / L)  # never exactly straight
    return bend_arc(chain, q, n, k)


def unstraighten(chain, q: np.ndarray, bend: float) -> np.ndarray:
    """An exactly straight arm is a singular start for SNOPT: bend it slightly."""
    q = q.copy()
    if np.all(np.abs(q[chain.qx]) < 1e-6) and np.all(np.abs(q[chain.qy]) < 1e-6):
        q[chain.qy] = bend / max(len(chain.qy), 1)
    return chain.project(q)


def random_seed(chain, q, free, rng, target=None, aimed: bool = True) -> np.ndarray:
    """A random posture within the limits for the free positions (halfway from ``q`` toward a
    uniform sample; unbounded positions within 1 of q), the column aimed when ``aimed``."""
    lo = np.where(np.isfinite(chain.lower), chain.lower, q - 1.0)
    hi = np.where(np.isfinite(chain.upper), chain.upper, q + 1.0)
    r = q + 0.5 * (rng.uniform(lo, hi) - q)
    r = chain.project(np.where(free, r, q))
    if aimed and target is not None:
        r = aim(chain, r, target, free)
        e = root_revolute(chain, free)
        if e is not None:  # scatter about the aimed azimuth
            i = int(e["positions"][0])
            r[i] = np.clip(r[i] + rng.normal(0.0, 0.3), chain.lower[i], chain.upper[i])
    return unstraighten(chain, r, 0.05)
