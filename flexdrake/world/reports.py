"""Result objects of the collision world (``status`` and ``reason``, never a bare None)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


def _num(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


@dataclass
class Contact:
    """A robot link within the margin of something.

    link : robot link name; other : environment part name or the other link's name
    kind : ``environment`` or ``self``
    distance_m : signed distance (negative: penetration); for the fast path a lower bound
    point_W : (3,) world point on the environment (or on ``link`` for self pairs), metres
    """

    link: str
    other: str
    kind: str
    distance_m: float
    point_W: np.ndarray

    def to_json(self) -> dict:
        return {
            "link": self.link,
            "other": self.other,
            "kind": self.kind,
            "distance_m": _num(self.distance_m),
            "point_W": [float(v) for v in self.point_W],
        }


@dataclass
class CollisionReport:
    """colliding : min_clearance_m < margin_m
    min_clearance_m : a lower bound on the true clearance (robot-environment and robot-robot);
        within ``deviation_m`` of the truth when below the world's clearance horizon
    contacts : one per (link, other) within the margin
    """

    colliding: bool
    min_clearance_m: float
    contacts: list[Contact]
    margin_m: float
    deviation_m: float
    status: str = "ok"
    reason: str = ""
    exact: bool = False
    env_clearance_m: float = math.inf
    self_clearance_m: float = math.inf

    def to_json(self) -> dict:
        return {
            "status": self.status,
            "reason": self.reason,
            "colliding": bool(self.colliding),
            "min_clearance_m": _num(self.min_clearance_m),
            "env_clearance_m": _num(self.env_clearance_m),
            "self_clearance_m": _num(self.self_clearance_m),
            "margin_m": self.margin_m,
            "deviation_m": self.deviation_m,
            "exact": self.exact,
            "contacts": [c.to_json() for c in self.contacts],
        }


@dataclass
class ManyReport:
    """colliding (m,) bool, min_clearance_m (m,) float (lower bounds), per configuration."""

    colliding: np.ndarray
    min_clearance_m: np.ndarray
    env_clearance_m: np.ndarray
    self_clearance_m: np.ndarray
    status: str = "ok"
    reason: str = ""


@dataclass
class PathReport:
    """status: ``free`` or ``colliding``; index: the segment (qs[index] -> qs[index + 1]) of
    the first contact, t in [0, 1] along it, s in [0, 1] along the whole path; q the first
    colliding configuration and report its CollisionReport; n_checked configurations."""

    status: str
    reason: str
    index: int = -1
    t: float = math.nan
    s: float = math.nan
    q: np.ndarray | None = None
    report: CollisionReport | None = None
    n_checked: int = 0
    max_displacement_m: float = 0.0
    clearances_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def colliding(self) -> bool:
        return self.status == "colliding"
