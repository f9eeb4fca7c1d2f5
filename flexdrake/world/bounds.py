"""Where the robot and the environment are, for warnings a careful user would want.

A robot 1000 km from the room is "free", truthfully, and says nothing about the room; a scan
whose centre lies 10 km from the origin is in survey coordinates or a wrong unit. Neither is
an error, both deserve a word:

- :func:`far_part_warnings`: an environment part whose bounding-box centre lies more than
  ``FAR_M`` (10 km) from the origin;
- :class:`Reach`: an upper bound on how far any point of the robot can be from the crawler's
  origin (every joint at any position within its limits), so that a configuration whose reach
  ball misses the environment's bounding box is named (:meth:`Reach.outside_warning`).
"""

from __future__ import annotations

import numpy as np

#: an environment part whose centre lies farther than this from the origin is named (m)
FAR_M = 10_000.0


def environment_box(parts) -> tuple[np.ndarray, np.ndarray] | None:
    """(lo (3,), hi (3,)) bounding box of every part's mesh (m), or None without parts."""
    if not parts:
        return None
    b = np.array([np.asarray(p.mesh.bounds, float) for p in parts])
    return b[:, 0].min(axis=0), b[:, 1].max(axis=0)


def far_part_warnings(parts, far_m: float = FAR_M) -> list[str]:
    """One line per part whose bounding-box centre lies more than ``far_m`` from the origin."""
    out = []
    for p in parts:
        lo, hi = np.asarray(p.mesh.bounds, float)
        c = 0.5 * (lo + hi)
        d = float(np.linalg.norm(c))
        if d > far_m:
            out.append(
                f"environment part {p.name!r}: its centre ({c[0]:.6g}, {c[1]:.6g}, {c[2]:.6g}) m "
                f"lies {d / 1000:.4g} km from the origin (> {far_m / 1000:.4g} km): survey "
                "coordinates or a wrong unit? Pass --unit, or move it into the robot's frame"
            )
    return out


class Reach:
    """Upper bound on the distance from the crawler's origin to any point of the robot.

    For every link, the chain length from the crawler (sum of the joint offsets at q = 0,
    plus each prismatic joint's largest travel) plus the farthest point of its root spheres
    from its origin bounds how far that link's geometry can be: rotations keep lengths.
    Links that do not move with the crawler (the anchor) are left out.
    """

    def __init__(self, robot, kin, tree):
        base = kin.planar_children[0] if kin.planar_children else None
        self.base_link = kin.link_index(base) if base is not None else -1
        n = len(kin.link_names)
        chain = np.full(n, np.nan)
        if self.base_link >= 0:
            chain[self.base_link] = 0.0
        q_hi = np.abs(np.asarray(robot.q_upper, float))
        q_lo = np.abs(np.asarray(robot.q_lower, float))
        for s in kin.steps:
            if s.parent < 0 or np.isnan(chain[s.parent]):
                continue
            extra = 0.0
            if s.type == "prismatic":
                extra = float(max(q_hi[s.qi[0]], q_lo[s.qi[0]]))
                extra = extra if np.isfinite(extra) else np.inf
            chain[s.link] = chain[s.parent] + float(np.linalg.norm(s.p0)) + extra
        reach = 0.0
        for r in tree.roots:
            c = chain[tree.link[r]]
            if not np.isnan(c):
                reach = max(reach, c + float(np.linalg.norm(tree.centre_L[r])) + tree.radius[r])
        self.radius_m = float(reach)

    def gap_m(self, p_base: np.ndarray, box) -> np.ndarray:
        """(m,) how far the reach balls about the crawler origins p_base (m, 3) stay from the
        box (lo, hi); 0 where they touch or overlap it."""
        lo, hi = box
        p = np.atleast_2d(np.asarray(p_base, float))
        gap = np.maximum(np.maximum(lo - p, p - hi), 0.0)
        return np.maximum(np.linalg.norm(gap, axis=1) - self.radius_m, 0.0)

    def outside_warning(self, p_base: np.ndarray, box, gap_m: float | None = None) -> str:
        """A line naming the crawler position and the box, for a reach ball outside it."""
        if gap_m is None:
            gap_m = float(self.gap_m(p_base, box)[0])
        lo, hi = box
        x, y, z = (float(v) for v in np.asarray(p_base, float).reshape(3))
        return (
            f"the robot's reach ({self.radius_m:.2f} m about the crawler at "
            f"({x:.6g}, {y:.6g}, {z:.6g}) m) lies {gap_m:.6g} m outside the environment's "
            f"bounds [{lo[0]:.4g}, {lo[1]:.4g}, {lo[2]:.4g}] .. [{hi[0]:.4g}, {hi[1]:.4g}, "
            f"{hi[2]:.4g}] m: its clearance says nothing about this room (check the crawler "
            "pose, --unit and the scan's transform)"
        )
