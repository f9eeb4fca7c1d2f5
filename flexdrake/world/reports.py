"""Result objects of the collision world, in the one result shape (:mod:`flexdrake.results`).

Statuses: ``ok`` (free: clear of the room and of itself by at least the margin),
``colliding`` (a clearance below the margin) and ``invalid`` (a position beyond the joint
limits: such a configuration is never free, whatever its clearance). ``to_dict()`` gives
``status``, ``reason``, then the figures with units in their names.

Clearances are reported apart and uncapped: ``env_clearance_m`` (robot-room, a lower bound
within ``deviation_m`` of the truth below the world's horizon; ``null`` in JSON without an
environment) and ``self_clearance_m`` (robot-robot). Drake's robot-robot query stops at the
world's ``self_horizon_m``: when nothing is closer, ``self_clearance_m`` is that horizon and
``self_clearance_is_bound`` is true: read it as ">= self_clearance_m" (``check_many``: also
where the robot's sphere trees prove a free row's pairs clear of the margin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.results import Result, Status, jsonable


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

    def describe(self) -> str:
        """One line for a person: "hand - wall_2 (environment) at -3.0 mm", or for unknown
        space "hand in unknown space at (-1.08, -1.43, 0.38) m (voxel centre), -6.8 mm"."""
        mm = f"{self.distance_m * 1000:.1f} mm"
        if self.kind == "unknown":
            p = ", ".join(f"{v:.2f}" for v in np.asarray(self.point_W, float))
            return f"{self.link} in unknown space at ({p}) m (voxel centre), {mm}"
        return f"{self.link} - {self.other} ({self.kind}) at {mm}"

    def to_dict(self) -> dict:
        return {
            "link": self.link,
            "other": self.other,
            "kind": self.kind,
            "distance_m": jsonable(float(self.distance_m)),
            "point_W": [float(v) for v in self.point_W],
        }


class DeferredPoints:
    """The closest points on a scene's true triangles to k sphere centres, found by one
    open3d query when the first of them is read (a check that nobody asks for its contacts'
    points pays nothing for them). ``scene``: an open3d ``RaycastingScene``; ``centres``
    (k, 3) m."""

    def __init__(self, scene, centres: np.ndarray):
        self.scene = scene
        self.centres = np.asarray(centres, np.float32)
        self._points: np.ndarray | None = None

    def get(self, i: int) -> np.ndarray:
        """The closest point (3,) to centre i, m."""
        if self._points is None:
            import open3d as o3d

            res = self.scene.compute_closest_points(o3d.core.Tensor(self.centres))
            self._points = res["points"].numpy().astype(float)
        return self._points[i].copy()


class PlainWhenRead:
    """For a lazy stand-in of a plain dataclass result (``_plain()`` computes the deferred
    fields and returns the plain object): equal to what it stands for, unhashable as the
    dataclass is, and pickled and copied as the plain object."""

    def _plain(self):
        raise NotImplementedError

    def __eq__(self, other):
        if isinstance(other, PlainWhenRead):
            other = other._plain()
        plain = self._plain()
        return plain == other if isinstance(other, type(plain)) else NotImplemented

    __hash__ = None

    def __reduce__(self):
        plain = self._plain()
        return (type(plain), tuple(getattr(plain, f) for f in plain.__dataclass_fields__))


class LazyContact(PlainWhenRead, Contact):
    """A :class:`Contact` whose ``point_W`` is given as a function of no arguments (e.g. one
    point of a :class:`DeferredPoints`, or a self pair's witness point), called when the
    point is first read: the same point as an eager query's. Pickles and copies as a plain
    :class:`Contact`."""

    @property
    def point_W(self) -> np.ndarray:
        p = self._point
        if callable(p):
            p = self._point = p()
        return p

    @point_W.setter
    def point_W(self, value) -> None:
        self._point = value

    def _plain(self) -> Contact:
        return Contact(self.link, self.other, self.kind, self.distance_m, self.point_W)


@dataclass
class CollisionReport(Result):
    """One configuration.

    status : ok | colliding | invalid (beyond the joint limits, named in ``reason`` and
        ``limit_problems``)
    min_clearance_m : min(env_clearance_m, self_clearance_m), a lower bound (m)
    env_clearance_m : robot-room clearance lower bound (m; inf without an environment)
    self_clearance_m : robot-robot clearance (m); ``self_clearance_is_bound``: nothing is
        closer than this (the query horizon), read ">="
    margin_m : the world's margin; deviation_m : how far the bound may sit below the truth
    limit_violation : largest excess over a joint limit (rad or m; 0 within the limits)
    limit_problems : one line per position beyond its limits (angles in degrees)
    exact : from :meth:`World.verify` (sampled against the true triangles)
    contacts : one per (link, other) within the margin
    warnings : e.g. the robot lies outside the environment's bounds
    clearance_kind : what ``env_clearance_m`` is: ``signed`` (a signed clearance: the room's
        parts are closed, negative is the depth in material) or ``unsigned_distance`` (the
        figure comes from an open surface, e.g. a scan, which has no inside: a distance to
        it; negative where the surface cuts into the robot, minus its depth there)
    touching : the robot meets the room or itself: True proven, False proven not (exact
        reports always decide), None where the fast path's bounds straddle zero
    """

    status: Status
    reason: str
    min_clearance_m: float
    env_clearance_m: float
    self_clearance_m: float
    self_clearance_is_bound: bool
    margin_m: float
    deviation_m: float
    limit_violation: float = 0.0
    limit_problems: list[str] = field(default_factory=list)
    exact: bool = False
    contacts: list[Contact] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    clearance_kind: str = "signed"
    touching: bool | None = None

    @property
    def free(self) -> bool:
        """True only for status ok: within the limits and clear by the margin."""
        return Status(self.status) is Status.OK

    @property
    def colliding(self) -> bool:
        """Status colliding: within the limits and in contact within the margin. A posture
        beyond the limits is ``invalid``, not colliding (and not :attr:`free` either)."""
        return Status(self.status) is Status.COLLIDING

    @property
    def in_contact(self) -> bool:
        """The clearance is below the margin (geometry only, whatever the limits)."""
        return bool(self.min_clearance_m < self.margin_m)

    def clearance_text(self) -> str:
        """``room 0.421 m, self >= 0.100 m`` for people."""
        env = "n/a" if not math.isfinite(self.env_clearance_m) else f"{self.env_clearance_m:.3f}"
        ge = ">= " if self.self_clearance_is_bound else ""
        return f"room {env} m, self {ge}{self.self_clearance_m:.3f} m"


@dataclass
class ManyReport(Result):
    """Many configurations: arrays (m,), one entry per row of Q.

    status : the least ok over the rows (ok only when every row is free)
    statuses : (m,) str, ok | colliding | invalid per row
    min_clearance_m, env_clearance_m, self_clearance_m : (m,) float lower bounds (m);
        by default refined only as far as the verdict needs (see :meth:`World.check_many`)
    self_clearance_is_bound : (m,) bool, the self value is the query horizon, the coarse
        one-sphere-per-link bound of a colliding row or the sphere-pair bound of a free row
        (read ">=")
    limit_violation : (m,) float, rad or m (0 within the limits)
    warnings : build-time warnings and rows whose reach lies outside the environment
    clearance_kind : ``signed`` or ``unsigned_distance`` (the room has open parts: the room
        figures are distances to them), as in :class:`CollisionReport`
    """

    status: Status
    reason: str
    statuses: np.ndarray
    min_clearance_m: np.ndarray
    env_clearance_m: np.ndarray
    self_clearance_m: np.ndarray
    self_clearance_is_bound: np.ndarray
    limit_violation: np.ndarray
    margin_m: float
    warnings: list[str] = field(default_factory=list)
    clearance_kind: str = "signed"

    @property
    def free(self) -> np.ndarray:
        """(m,) bool: status ok."""
        return self.statuses == Status.OK.value

    @property
    def colliding(self) -> np.ndarray:
        """(m,) bool: status colliding (in contact within the limits; a row beyond them is
        :attr:`invalid`, and neither is :attr:`free`)."""
        return self.statuses == Status.COLLIDING.value

    @property
    def in_contact(self) -> np.ndarray:
        """(m,) bool: the clearance is below the margin (geometry only)."""
        return self.min_clearance_m < self.margin_m

    @property
    def invalid(self) -> np.ndarray:
        """(m,) bool: beyond the joint limits."""
        return self.statuses == Status.INVALID.value

    def __len__(self) -> int:
        return len(self.statuses)

    def extra_dict(self) -> dict:
        n = len(self.statuses)
        return {
            "n_configs": n,
            "n_free": int(self.free.sum()),
            "n_colliding": int((self.statuses == Status.COLLIDING.value).sum()),
            "n_invalid": int(self.invalid.sum()),
        }


@dataclass
class PathReport(Result):
    """A piecewise-linear path, checked at every interpolated step.

    status : ok (every step free) | colliding | invalid (a step beyond the joint limits;
        reported before a contact, whichever comes first along the path)
    index : the segment (qs[index] -> qs[index + 1]) of the first step that is not free,
        t in [0, 1] along it, s in [0, 1] along the whole path; q that configuration and
        report its :class:`CollisionReport`
    n_checked : configurations checked; max_displacement_m : no point of the robot moves
        more than this between checked steps
    min_clearance_m, min_env_clearance_m : smallest lower bounds over the steps (m)
    warnings : as in :class:`ManyReport`
    clearances_m : (n_checked,) lower bounds per step (not in ``to_dict``)
    """

    status: Status
    reason: str
    index: int = -1
    t: float = math.nan
    s: float = math.nan
    q: np.ndarray | None = None
    report: CollisionReport | None = None
    n_checked: int = 0
    max_displacement_m: float = 0.0
    min_clearance_m: float = math.inf
    min_env_clearance_m: float = math.inf
    warnings: list[str] = field(default_factory=list)
    clearances_m: np.ndarray = field(default_factory=lambda: np.zeros(0), metadata={"json": False})

    @property
    def free(self) -> bool:
        return Status(self.status) is Status.OK

    @property
    def colliding(self) -> bool:
        """Status colliding: a contact (a step beyond the limits is ``invalid``; neither is
        :attr:`free`)."""
        return Status(self.status) is Status.COLLIDING
