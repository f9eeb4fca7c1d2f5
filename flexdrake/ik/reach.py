"""An outer bound of the tcp's reach, from the geometry: the proof behind ``unreachable``.

Walk the kinematic path from the tcp to the world. Below each joint the tcp lies in a ball
(a centre fixed in the joint's child body, a radius). Crossing a joint:

* a fixed joint (not free, or a weld) moves the ball rigidly (its pose at the seed);
* a free universal joint (rotations about axes through its origin): the centre moves to the
  origin, the radius grows by the centre's distance from it;
* a free revolute joint: the centre moves to its foot on the axis, the radius grows by the
  centre's distance from the axis;
* a free prismatic joint: the centre moves to the middle of its stroke, the radius grows by
  half the stroke;
* a free planar joint (the crawler): what lies below is bounded in height only, a slab.

Joint limits are ignored, so every bound contains the true reachable set (triangle
inequality). At the root-most free joint the bound is tightened without loss: a free
revolute joint sweeps the ball about its axis exactly, a torus-like solid (the points within
R of a circle). A target outside it is unreachable, proven; a target inside proves nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ReachBound:
    """The outer bound for one set of free positions and fixed values.

    kind : "ball" (|p - centre| <= radius), "circle" (distance to the circle of
        ``circle_radius`` about ``axis`` through ``centre`` at height ``height`` <= radius),
        "slab" (|axis . (p - centre)| <= radius) or "none" (no bound: everything may be
        reachable)
    joint : the root-most free joint the bound is built about
    """

    kind: str
    centre: np.ndarray
    radius: float
    axis: np.ndarray | None = None
    circle_radius: float = 0.0
    height: float = 0.0
    joint: str = ""

    def excess(self, p_W) -> float:
        """Metres by which ``p_W`` (3,) lies outside the bound (<= 0 inside)."""
        p = np.asarray(p_W, dtype=float) - self.centre
        if self.kind == "none" or not np.isfinite(self.radius):
            return -np.inf
        if self.kind == "ball":
            return float(np.linalg.norm(p) - self.radius)
        if self.kind == "slab":
            return float(abs(self.axis @ p) - self.radius)
        h = float(self.axis @ p)
        r = float(np.linalg.norm(p - h * self.axis))
        return float(np.hypot(r - self.circle_radius, h - self.height) - self.radius)

    def describe(self) -> str:
        if self.kind == "ball":
            return f"a ball of radius {self.radius:.3f} m about the {self.joint} joint"
        if self.kind == "slab":
            return f"heights within {self.radius:.3f} m of the {self.joint} joint's plane"
        if self.kind == "circle" and self.circle_radius < 1e-9:
            return f"a ball of radius {self.radius:.3f} m about a point on the {self.joint} axis"
        if self.kind == "circle":
            return (
                f"points within {self.radius:.3f} m of a circle of radius "
                f"{self.circle_radius:.3f} m about the {self.joint} axis"
            )
        return "no bound"


def _rt(X) -> tuple[np.ndarray, np.ndarray]:
    return X.rotation().matrix(), X.translation()


class _Path:
    """The joints from the tcp body to the world, read once per plant."""

    def __init__(self, chain):
        plant = chain.plant
        self.chain = chain
        by_child = {}
        for index in plant.GetJointIndices():
            j = plant.get_joint(index)
            by_child[int(j.child_body().index())] = j
        body = chain.tcp_frame.body()
        self.p_B_tcp = chain.tcp_frame.GetFixedPoseInBodyFrame().translation().copy()
        self.joints = []
        world = int(plant.world_body().index())
        while int(body.index()) != world:
            j = by_child.get(int(body.index()))
            if j is None:  # a free-floating body: no bound
                self.joints = None
                return
            R_PF, p_PF = _rt(j.frame_on_parent().GetFixedPoseInBodyFrame())
            R_CM, p_CM = _rt(j.frame_on_child().GetFixedPoseInBodyFrame())
            start, n = j.position_start(), j.num_positions()
            typ = j.type_name()
            entry = {
                "joint": j,
                "name": j.name(),
                "type": typ,
                "positions": np.arange(start, start + n),
                "R_PF": R_PF,
                "p_PF": p_PF,
                "R_CM": R_CM,
                "p_CM": p_CM,
            }
            if typ == "revolute":
                entry["axis"] = np.asarray(j.revolute_axis(), float)
            elif typ == "prismatic":
                entry["axis"] = np.asarray(j.translation_axis(), float)
                entry["range"] = (
                    float(j.position_lower_limits()[0]),
                    float(j.position_upper_limits()[0]),
                )
            self.joints.append(entry)
            body = j.parent_body()


def tcp_path(chain) -> _Path:
    """The chain's (cached) :class:`_Path`."""
    path = chain.__dict__.get("_tcp_path")
    if path is None:
        path = chain.__dict__["_tcp_path"] = _Path(chain)
    return path


def reach_bound(chain, free: np.ndarray, q: np.ndarray) -> ReachBound:
    """The outer bound of the tcp's reach when the positions ``free`` (nq,) bool move and the
    others keep their values in ``q`` (nq,). See the module docstring."""
    q = np.asarray(q, dtype=float)
    cache = chain.__dict__.setdefault("_reach_cache", {})
    key = (free.tobytes(), np.where(free, 0.0, q).tobytes())
    hit = cache.get(key)
    if hit is None:
        if len(cache) > 256:
            cache.clear()
        hit = cache[key] = _reach_bound(chain, free, q)
    return hit


def _reach_bound(chain, free: np.ndarray, q: np.ndarray) -> ReachBound:
    path = tcp_path(chain)
    if path.joints is None:
        return ReachBound("none", np.zeros(3), np.inf)
    chain.set_q(q)
    ctx = chain.context
    c = path.p_B_tcp.copy()  # ball centre in the current body frame
    R = 0.0
    last_free = None  # (index in path, centre in F before crossing, radius below)
    for k, e in enumerate(path.joints):
        c_M = e["R_CM"].T @ (c - e["p_CM"])
        moving = bool(free[e["positions"]].any()) if len(e["positions"]) else False
        if moving:
            last_free = (k, c_M.copy(), R)
            typ = e["type"]
            if typ == "universal":
                R += float(np.linalg.norm(c_M))
                c_F = np.zeros(3)
            elif typ == "revolute":
                a = e["axis"]
                foot = (c_M @ a) * a
                R += float(np.linalg.norm(c_M - foot))
                c_F = foot
            elif typ == "prismatic":
                lo, hi = e["range"]
                if not (np.isfinite(lo) and np.isfinite(hi)):
                    return ReachBound("none", np.zeros(3), np.inf, joint=e["name"])
                a = e["axis"]
                c_F = c_M + 0.5 * (lo + hi) * a
                R += 0.5 * (hi - lo) * float(np.linalg.norm(a))
            else:  # planar (or anything else): handled below as the root-most free joint
                c_F = c_M
                R = np.inf
        else:
            X_FM = e["joint"].frame_on_child().CalcPose(ctx, e["joint"].frame_on_parent())
            c_F = X_FM.rotation().matrix() @ c_M + X_FM.translation()
        c = e["R_PF"] @ c_F + e["p_PF"]
    if last_free is None:  # nothing moves: the tcp is where it is
        return ReachBound("ball", chain.p_WTcp(q), 0.0, joint="(none free)")
    k, c_M, R_below = last_free
    e = path.joints[k]
    # Every joint above the root-most free one is fixed: its F frame sits still in world.
    X_WF = e["joint"].frame_on_parent().CalcPoseInWorld(ctx)
    R_WF, p_WF = _rt(X_WF)
    typ = e["type"]
    if typ == "revolute":
        a = e["axis"]
        h = float(c_M @ a)
        r0 = float(np.linalg.norm(c_M - h * a))
        return ReachBound("circle", p_WF.copy(), R_below, R_WF @ a, r0, h, e["name"])
    if typ == "planar":
        # Planar joints move in F's x-y plane and turn about its z: heights are kept.
        z = R_WF[:, 2]
        centre = p_WF + R_WF @ np.array([0.0, 0.0, c_M[2]])
        others = [x for x in path.joints[k + 1 :] if free[x["positions"]].any()]
        if others:
            return ReachBound("none", np.zeros(3), np.inf, joint=e["name"])
        return ReachBound("slab", centre, R_below, z, joint=e["name"])
    if not np.isfinite(R):
        return ReachBound("none", np.zeros(3), np.inf, joint=e["name"])
    # A universal or prismatic root-most free joint: the ball, carried rigidly to world by
    # the fixed joints above it (the walk ended in the world frame).
    return ReachBound("ball", c, R, joint=e["name"])
