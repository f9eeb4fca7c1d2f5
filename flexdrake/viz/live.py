"""A live Meshcat view of the robot in its room, checked at every update (mirror, teleop).

Each update draws a configuration and checks it with the World's conservative check: the
bodies within the margin turn yellow and those whose clearance lower bound is at or below
zero (possibly touching) turn red, through inflated copies of their geometry that are shown
or hidden (only on changes, so an update sends few messages).

Drake's Meshcat has no text overlay for a live session, so the time, the minimum clearance
and the state are shown as read-only number fields in Meshcat's control panel (Drake
sliders, set on every update).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from flexdrake.viz import scene

TIME_FIELD = "time [s]"
CLEARANCE_FIELD = "min clearance [mm]"


@dataclass
class LiveState:
    """The last update: q (nq,), min clearance lower bound (m), colliding, the bodies shown
    yellow and red, and how long the check and the drawing took (s)."""

    q: np.ndarray
    t: float
    min_clearance_m: float
    colliding: bool
    yellow: set = field(default_factory=set)
    red: set = field(default_factory=set)
    check_s: float = 0.0
    draw_s: float = 0.0
    report: object = None


class LiveScene:
    """The robot of ``world`` (its own plant) in ``meshcat`` with its room.

    world : :class:`flexdrake.world.World`; environment : what to draw (default: the world's
    parts, decimated to ``max_faces``)
    """

    def __init__(self, meshcat, world, environment=None, max_faces: int = scene.DISPLAY_FACES,
                 readouts: bool = True):  # fmt: skip
        self.meshcat = meshcat
        self.world = world
        self.robot = world.robot
        self.bodies = scene.robot_bodies(self.robot)
        self.names = {b.name for b in self.bodies}
        meshcat.Delete("/robot")
        meshcat.Delete("/room")
        scene.set_room(meshcat, environment if environment is not None else world.parts,
                       "/room", max_faces)  # fmt: skip
        scene.set_robot(meshcat, self.bodies, "/robot")
        for b in self.bodies:
            scene.set_highlight(meshcat, b, f"/robot/{b.name}/yellow", scene.YELLOW)
            scene.set_highlight(meshcat, b, f"/robot/{b.name}/red", scene.RED)
        self._shown: dict[str, str] = {}  # body -> "yellow" | "red"
        self.readouts = readouts
        if readouts:
            meshcat.AddSlider(TIME_FIELD, 0.0, 1e7, 0.01, 0.0)
            meshcat.AddSlider(CLEARANCE_FIELD, -1e4, 1e5, 0.1, 0.0)
        self._handles = None

    def colours(self, report) -> tuple[set, set]:
        """(yellow, red) body names of a CollisionReport: red at a clearance bound <= 0,
        yellow within the margin."""
        red, yellow = set(), set()
        for c in report.contacts:
            links = [c.link] + ([c.other] if c.kind == "self" else [])
            for link in links:
                if link not in self.names:
                    continue
                (red if c.distance_m <= 0.0 else yellow).add(link)
        return yellow - red, red

    def draw(self, q) -> None:
        """Draw ``q`` (nq,) without checking it."""
        X = scene.body_poses(self.robot, self.bodies, q)[0]
        for b, X_WB in zip(self.bodies, X, strict=True):
            self.meshcat.SetTransform(f"/robot/{b.name}", X_WB)

    def update(self, q, t: float = 0.0) -> LiveState:
        """Check ``q`` (nq,) against the room and itself, draw it with the collision colours
        and the readouts. Returns the :class:`LiveState`."""
        q = self.world.check_q(q)
        t0 = time.perf_counter()
        report = self.world.check(q)
        t1 = time.perf_counter()
        yellow, red = self.colours(report)
        self.draw(q)
        want = {b: "red" for b in red} | {b: "yellow" for b in yellow}
        for b in set(self._shown) | set(want):
            old, new = self._shown.get(b), want.get(b)
            if old == new:
                continue
            if old:
                self.meshcat.SetProperty(f"/robot/{b}/{old}", "visible", False)
            if new:
                self.meshcat.SetProperty(f"/robot/{b}/{new}", "visible", True)
        self._shown = want
        c = float(report.min_clearance_m)
        if self.readouts:
            self.meshcat.SetSliderValue(TIME_FIELD, float(t))
            shown = c * 1e3 if math.isfinite(c) else 1e5
            self.meshcat.SetSliderValue(CLEARANCE_FIELD, float(np.clip(shown, -1e4, 1e5)))
        t2 = time.perf_counter()
        return LiveState(q, float(t), c, not report.free, yellow, red, t1 - t0, t2 - t1,
                         report)  # fmt: skip


def load_live_world(activity: str = "", environment=(), spec: str = "", margin_m=None):
    """(world, environment, activity or None) for a live session: the activity's robot, room
    and margin (``flexdrake.planning.load_world``), or the ``environment`` files with the
    ``spec`` robot. ``margin_m`` (not None) overrides the margin."""
    from flexdrake.environment import Environment
    from flexdrake.errors import InputError
    from flexdrake.robot import build, load_spec
    from flexdrake.world import build_world

    act = None
    if activity:
        try:
            from flexdrake.planning import Activity, load_world
        except ImportError:
            raise InputError(
                f"--activity {activity}: flexdrake.planning is not available; "
                "pass --environment FILE instead"
            ) from None
        act = Activity.load(activity)
        if not environment and margin_m is None:
            robot, env, world = load_world(act)
            return world, env, act
        from flexdrake.planning.loading import load_spec_of

        robot = build(load_spec_of(act))
        margin = act.margin_m if margin_m is None else margin_m
        if not environment:
            _, env, _ = load_world(act)
            return build_world(robot, env, margin_m=margin), env, act
    else:
        robot = build(load_spec(spec or None))
        margin = 0.02 if margin_m is None else margin_m
    env = Environment()
    for f in environment:
        env.add_file(f)
    return build_world(robot, env if len(env) else None, margin_m=margin), env, act
