"""The activity file: a typed YAML description of what the robot should do.

::

    robot: models/flexarm.yaml          # optional; default spec
    environment:                        # scans are meshed on the fly; meshes used as they are
      - {file: ../scans/test_field_small.e57}
      - {file: drop_box.stl, unit: mm}
    margin_m: 0.02
    hydraulics: {pump_flow_l_min: 40}   # optional override of the spec's pump
    start:
      base: {x_m: 0.3, y_m: 0.1, yaw_deg: -127}
      posture_deg: {swing2: -45}        # missing positions: the spec's defaults
    steps:
      - {name: to_rubble, kind: drive, to: {x_m: -0.2, y_m: -0.8, yaw_deg: -110}}
      - {name: above, kind: reach, target_m: [-1.0, -1.6, 0.45], approach: [0, 0, -1]}
      - {name: down, kind: move_tcp, delta_m: [0, 0, -0.2]}
      - {name: grasp, kind: grip, width_m: 0.05, hold: {radius_m: 0.139, height_m: 0.2}}
      - {name: home, kind: posture, posture_deg: {swing2: -45}}
      - {name: cut, kind: wait, seconds: 30}

Relative file names are resolved against the activity file's folder first, then the current
directory. Angles a person types are in degrees (``*_deg``); everything inside is SI.

This module must not use ``from __future__ import annotations``: Drake's ``yaml_load_typed``
reads the field types.
"""

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexdrake.errors import SpecError
from flexdrake.robot.tool import ToolSpec

KINDS = ("drive", "reach", "move_tcp", "posture", "grip", "wait", "turn", "cut")
MOTION_KINDS = ("reach", "move_tcp", "posture")


@dataclass
class EnvironmentEntry:
    """One environment file: a scan (meshed on the fly) or a mesh (used as it is).

    file : path; unit : m, mm, cm, ft or in; name : part name (default: the file's stem).
    level_floor, transform, crop : placement (see :mod:`flexdrake.scans.placement`), applied
    when that module is available. force : use a file whose extent is implausible for its
    unit as it is (with a warning); by default that is an error.
    """

    file: str = ""
    unit: str = "m"
    name: str = ""
    level_floor: bool = False
    transform: list[float] = field(default_factory=list)
    crop: list[float] = field(default_factory=list)
    force: bool = False


@dataclass
class BasePose:
    """The crawler on the floor: x, y (m) and heading (deg)."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_deg: float = 0.0


@dataclass
class Start:
    """The start: crawler pose, and posture (angles in degrees, lengths in metres; positions
    not named take the spec's defaults)."""

    base: BasePose = field(default_factory=BasePose)
    posture_deg: dict[str, float] = field(default_factory=dict)
    posture_m: dict[str, float] = field(default_factory=dict)


@dataclass
class Hold:
    """The object a ``grip`` takes: a cylinder (radius_m, height_m) along the gripper axis, or
    a mesh ``file`` (in the tcp frame, ``unit``). ``offset_m``: distance along the gripper
    axis (tcp +z) from the tcp to the object's centre (default 0: centred at the tcp, between
    the jaws)."""

    radius_m: float = 0.0
    height_m: float = 0.0
    offset_m: typing.Optional[float] = None  # noqa: UP045 (Drake's yaml reads typing.Optional)
    file: str = ""
    unit: str = "m"


@dataclass
class Step:
    """One step of the activity; which fields matter depends on ``kind``:

    drive : ``to`` (BasePose)
    reach : ``target_m`` (3,), optional ``approach`` (3,) and ``approach_tol_deg``
    move_tcp : ``delta_m`` (3,), the tcp moves along this straight line
    posture : ``posture_deg`` / ``posture_m``; arm positions not named go to the spec's
        defaults (the crawler and the gripper stay)
    grip : ``width_m`` (jaw opening), optional ``hold`` (attach an object; without: release)
    wait : ``seconds``
    turn, cut : the task steps (fields below; see :mod:`flexdrake.planning.tasksteps`)
    """

    name: str = ""
    kind: str = ""
    to: typing.Optional[BasePose] = None  # noqa: UP045
    target_m: list[float] = field(default_factory=list)
    approach: list[float] = field(default_factory=list)
    approach_tol_deg: float = 10.0
    delta_m: list[float] = field(default_factory=list)
    posture_deg: dict[str, float] = field(default_factory=dict)
    posture_m: dict[str, float] = field(default_factory=dict)
    width_m: typing.Optional[float] = None  # noqa: UP045
    hold: typing.Optional[Hold] = None  # noqa: UP045
    seconds: float = 0.0
    # -- turn (a valve hand wheel or lever) and cut (the tool point along a path) ----------
    stem_point_m: list[float] = field(default_factory=list)
    stem_axis: list[float] = field(default_factory=list)
    radius_m: float = 0.0
    angle_deg: float = 0.0
    handle_rate_deg_s: float = 10.0
    grip_width_m: typing.Optional[float] = None  # noqa: UP045
    workpiece: str = ""
    approach_m: float = 0.1
    axis_tol_deg: float = 2.0
    mode: str = ""  # turn: coaxial | rim ("" = chosen by the planner)
    points_m: list[list[float]] = field(default_factory=list)
    center_m: list[float] = field(default_factory=list)
    axis: list[float] = field(default_factory=list)
    from_deg: float = 0.0
    to_deg: float = 360.0
    control_points_m: list[list[float]] = field(default_factory=list)
    degree: int = 3
    weights: list[float] = field(default_factory=list)
    feed_m_s: float = 0.0
    tool_axis: list[float] = field(default_factory=list)  # [] = normal to the path's surface
    tol_m: float = 0.002
    tol_deg: float = 2.0
    lead_in_m: float = 0.05
    lead_out_m: float = 0.05
    allowance_m: typing.Optional[float] = None  # noqa: UP045


@dataclass
class HydraulicsOverride:
    """Optional overrides of the spec's ``hydraulics`` section."""

    pump_flow_l_min: typing.Optional[float] = None  # noqa: UP045
    volumetric_efficiency: typing.Optional[float] = None  # noqa: UP045

    def applied_to(self, hydraulics):
        """``hydraulics`` (the spec's section) with the fields set here replacing its own; an
        unset field changes nothing. THE override, for the plan and the manual way alike."""
        given = {
            f.name: getattr(self, f.name)
            for f in dataclasses.fields(self)
            if getattr(self, f.name) is not None
        }
        return dataclasses.replace(hydraulics, **given)


@dataclass
class Activity:
    """A whole activity (see the module docstring). ``source`` is the file it came from
    (relative names resolve against its folder); ``seed`` makes plans reproducible."""

    robot: str = ""
    environment: list[EnvironmentEntry] = field(default_factory=list)
    margin_m: float = 0.02
    # "unsafe" (space no scanner saw is not free; the default for scans with stations),
    # "free" (surfaces only, with a warning) or "" (the world's default)
    unknown: str = ""
    hydraulics: typing.Optional[HydraulicsOverride] = None  # noqa: UP045
    start: Start = field(default_factory=Start)
    steps: list[Step] = field(default_factory=list)
    tool: typing.Optional[ToolSpec] = None  # noqa: UP045 (a tool in the gripper; wins over the spec's)
    seed: int = 0
    source: str = ""

    def hydraulics_of(self, robot):
        """The hydraulics this activity runs with: the robot spec's, with the activity's
        ``hydraulics`` overrides applied."""
        hyd = robot.spec.hydraulics
        return hyd if self.hydraulics is None else self.hydraulics.applied_to(hyd)

    # -- loading ---------------------------------------------------------------------------
    @classmethod
    def load(cls, path, overrides: str | None = None) -> "Activity":
        """Load and validate an activity file; :class:`SpecError` names the file and field."""
        from flexdrake.config import load_typed

        path = Path(path)
        if not path.is_file():
            raise SpecError(f"{path}: activity file not found")
        act = load_typed(cls, filename=path, overrides=overrides)
        act.source = str(path)
        act.validate()
        return act

    @classmethod
    def from_yaml(cls, text: str, base_dir=".") -> "Activity":
        """An activity from YAML text; relative files resolve against ``base_dir``."""
        from flexdrake.config import load_typed

        act = load_typed(cls, data=text)
        act.source = str(Path(base_dir) / "<yaml>")
        act.validate()
        return act

    @property
    def where(self) -> str:
        return self.source or "<activity>"

    def resolve(self, name: str, field_name: str) -> Path:
        """A file named in the activity, resolved (activity folder, then the current one);
        SpecError naming the field when it does not exist."""
        p = Path(name)
        cands = [p] if p.is_absolute() else []
        if not p.is_absolute():
            if self.source:
                cands.append(Path(self.source).parent / p)
            cands.append(Path.cwd() / p)
        for c in cands:
            if c.is_file():
                return c
        tried = ", ".join(str(c) for c in cands)
        raise SpecError(f"{self.where}: {field_name} = {name!r}: file not found (tried {tried})")

    # -- checks ----------------------------------------------------------------------------
    def validate(self) -> None:
        """SpecError naming ``file: field = value: expected ...`` for the first problem."""
        w = self.where

        def bad(f, v, expected):
            raise SpecError(f"{w}: {f} = {v!r}: expected {expected}")

        if not (math.isfinite(self.margin_m) and self.margin_m >= 0):
            bad("margin_m", self.margin_m, "a margin >= 0 m")
        if self.unknown not in ("", "unsafe", "free"):
            bad("unknown", self.unknown, "'unsafe' (unseen space is not free) or 'free'")
        if not self.environment:
            bad("environment", [], "at least one {file: ...} entry")
        for i, e in enumerate(self.environment):
            if not e.file:
                bad(f"environment[{i}].file", e.file, "a scan or mesh file name")
            if e.unit not in ("m", "mm", "cm", "ft", "in"):
                bad(f"environment[{i}].unit", e.unit, "one of m, mm, cm, ft, in")
            self.resolve(e.file, f"environment[{i}].file")
            if e.transform and len(e.transform) not in (4, 16):
                bad(f"environment[{i}].transform", e.transform, "X Y Z YAW_DEG or 16 numbers")
            if e.crop and len(e.crop) != 6:
                bad(f"environment[{i}].crop", e.crop, "X0 Y0 Z0 X1 Y1 Z1")
        if self.robot:
            self.resolve(self.robot, "robot")
        if self.tool is not None:
            self.tool.validate(w, self.resolve)
        h = self.hydraulics
        if h is not None:
            if h.pump_flow_l_min is not None and not h.pump_flow_l_min > 0:
                bad("hydraulics.pump_flow_l_min", h.pump_flow_l_min, "a positive flow (l/min)")
            eff = h.volumetric_efficiency
            if eff is not None and not 0 < eff <= 1:
                bad("hydraulics.volumetric_efficiency", eff, "a value in (0, 1]")
        b = self.start.base
        for f in ("x_m", "y_m", "yaw_deg"):
            if not math.isfinite(getattr(b, f)):
                bad(f"start.base.{f}", getattr(b, f), "a finite number")
        if not self.steps:
            bad("steps", [], "at least one step")
        names = set()
        for i, s in enumerate(self.steps):
            self._validate_step(i, s, bad)
            if s.name in names:
                bad(f"steps[{i}].name", s.name, "a name not used by an earlier step")
            names.add(s.name)

    def _validate_step(self, i: int, s: Step, bad) -> None:
        if not s.name:
            s.name = f"step{i}"
        f = f"steps[{i}] ({s.name})"
        if s.kind not in KINDS:
            bad(f"{f}.kind", s.kind, f"one of {', '.join(KINDS)}")

        def vec3(name, v, unit=True):
            a = np.asarray(v, float)
            if a.shape != (3,) or not np.isfinite(a).all():
                bad(f"{f}.{name}", v, "3 finite numbers")
            if unit and np.linalg.norm(a) < 1e-9:
                bad(f"{f}.{name}", v, "a non-zero direction")

        if s.kind == "drive" and s.to is None:
            bad(f"{f}.to", None, "the crawler's goal {x_m, y_m, yaw_deg}")
        if s.kind == "reach":
            if not s.target_m:
                bad(f"{f}.target_m", s.target_m, "the tcp target [x, y, z] in metres")
            vec3("target_m", s.target_m, unit=False)
            if s.approach:
                vec3("approach", s.approach)
            if not 0 < s.approach_tol_deg <= 180:
                bad(f"{f}.approach_tol_deg", s.approach_tol_deg, "an angle in (0, 180] deg")
        if s.kind == "move_tcp":
            if not s.delta_m:
                bad(f"{f}.delta_m", s.delta_m, "the tcp displacement [dx, dy, dz] in metres")
            vec3("delta_m", s.delta_m, unit=False)
        if s.kind == "posture" and not (s.posture_deg or s.posture_m):
            bad(f"{f}.posture_deg", {}, "at least one position (degrees), or posture_m")
        if s.kind == "grip":
            if s.width_m is None or not math.isfinite(s.width_m):
                bad(f"{f}.width_m", s.width_m, "the jaw opening in metres")
            if s.hold is not None:
                hd = s.hold
                if hd.file:
                    self.resolve(hd.file, f"{f}.hold.file")
                elif not (hd.radius_m > 0 and hd.height_m > 0):
                    bad(
                        f"{f}.hold",
                        dataclasses.asdict(hd),
                        "radius_m > 0 and height_m > 0, or a file",
                    )
        if s.kind in ("turn", "cut"):
            from flexdrake.planning.tasksteps import validate_task_step

            validate_task_step(f, s, bad, vec3)
        if s.kind == "wait" and not (math.isfinite(s.seconds) and s.seconds >= 0):
            bad(f"{f}.seconds", s.seconds, "a duration >= 0 s")


def posture_values(robot, posture_deg: dict, posture_m: dict, where: str) -> dict[str, float]:
    """{position name: SI value} from a posture a person typed (degrees for angles, metres
    for lengths); SpecError naming the position when it is unknown or of the wrong kind."""
    angular = robot.angular_mask()
    out = {}
    for d, unit in ((posture_deg, "deg"), (posture_m, "m")):
        for name, v in d.items():
            if name not in robot.position_names:
                raise SpecError(
                    f"{where}: posture_{unit}.{name}: unknown position; expected one of "
                    f"{', '.join(robot.position_names)}"
                )
            is_ang = bool(angular[robot.index(name)])
            if is_ang != (unit == "deg"):
                other = "posture_deg" if is_ang else "posture_m"
                raise SpecError(
                    f"{where}: posture_{unit}.{name}: {name} is "
                    f"{'an angle' if is_ang else 'a length'}; put it under {other}"
                )
            out[name] = math.radians(float(v)) if is_ang else float(v)
    return out


def start_posture(activity: Activity, robot) -> np.ndarray:
    """(nq,) the activity's start: the crawler's base pose and the posture asked for, checked
    against the robot's limits (SpecError naming the positions outside them)."""
    b = activity.start.base
    values = {"crawler_x": b.x_m, "crawler_y": b.y_m, "crawler_qz": math.radians(b.yaw_deg)}
    values |= posture_values(
        robot, activity.start.posture_deg, activity.start.posture_m, f"{activity.where}: start"
    )
    q = robot.q_from_dict(values)
    problems = robot.limit_problems(q)
    if problems:
        raise SpecError(
            f"{activity.where}: start posture outside the limits: {'; '.join(problems)}"
        )
    return q
