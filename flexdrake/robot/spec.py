"""The robot spec: typed dataclasses loaded from ``models/flexarm.yaml``.

People type the YAML, so angles there are in degrees (fields named ``*_deg``); every property
that code uses converts to SI (m, rad, s). :func:`validate` checks the whole spec and raises a
:class:`~flexdrake.errors.SpecError` that names the offending field.

Default rates (documented here and in the README):

* every angle (turn1, swing1, swing2, the bends, swing3, turn2, crawler turn): 10 deg/s, 20 deg/s^2;
* suspension: 0.05 m/s, 0.1 m/s^2 (a water-hydraulic cylinder of ~0.3 m stroke in ~6 s);
* grip: 0.02 m/s, 0.05 m/s^2 (jaw closes 0.2 m in ~10 s);
* crawler forward: 0.1 m/s, 0.1 m/s^2 (typical of tracked decommissioning carriers, 0.36 km/h).
"""

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

from flexdrake.config import load_typed
from flexdrake.errors import SpecError
from flexdrake.robot.tool import ToolSpec

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
DEFAULT_SPEC_PATH = MODELS_DIR / "flexarm.yaml"


@dataclass
class AngleAxis:
    """A revolute axis: limits, rate and acceleration, as a person types them (degrees)."""

    lower_deg: float = -90.0
    upper_deg: float = 90.0
    rate_deg_s: float = 10.0
    accel_deg_s2: float = 20.0

    @property
    def lower(self) -> float:
        return math.radians(self.lower_deg)

    @property
    def upper(self) -> float:
        return math.radians(self.upper_deg)

    @property
    def rate(self) -> float:
        return math.radians(self.rate_deg_s)

    @property
    def accel(self) -> float:
        return math.radians(self.accel_deg_s2)


@dataclass
class LinearAxis:
    """A prismatic axis: limits (m), rate (m/s) and acceleration (m/s^2)."""

    lower_m: float = 0.0
    upper_m: float = 0.1
    rate_m_s: float = 0.05
    accel_m_s2: float = 0.1

    @property
    def lower(self) -> float:
        return self.lower_m

    @property
    def upper(self) -> float:
        return self.upper_m

    @property
    def rate(self) -> float:
        return self.rate_m_s

    @property
    def accel(self) -> float:
        return self.accel_m_s2


@dataclass
class CrawlerSpec:
    """Tracked carrier. Its frame is at the floor (z = 0) below the body's centre, x forward."""

    length_m: float = 1.4
    width_m: float = 0.9
    height_m: float = 0.6  # top deck above the floor
    track_width_m: float = 0.25
    track_height_m: float = 0.35
    floor_clearance_m: float = 0.01  # collision shapes start this far above the floor
    mass_kg: float = 900.0
    forward_rate_m_s: float = 0.1
    forward_accel_m_s2: float = 0.1
    turn_rate_deg_s: float = 10.0
    turn_accel_deg_s2: float = 20.0


@dataclass
class ColumnSpec:
    """turn1 (yaw on the crawler), then swing1 (tilts the column forward), then swing2 on top."""

    mount_x_m: float = 0.25  # turn1 axis, forward of the crawler centre
    turntable_height_m: float = 0.15
    turntable_radius_m: float = 0.3
    length_m: float = 1.2  # swing1 axis to swing2 axis
    radius_m: float = 0.12
    mass_kg: float = 150.0
    turn1: AngleAxis = field(default_factory=lambda: AngleAxis(-170.0, 170.0))
    swing1: AngleAxis = field(default_factory=lambda: AngleAxis(-30.0, 60.0))
    swing2: AngleAxis = field(default_factory=lambda: AngleAxis(-45.0, 90.0))


@dataclass
class ArmSetSpec:
    """One piston set of the flexible arm (upper arm or forearm)."""

    name: str = "upper_arm"
    length_m: float = 1.0


@dataclass
class ArmSpec:
    """The flexible arm: ``sets`` in series, each with ``joints_per_set`` universal joints.

    Each set's length is split evenly among its joints; a joint sits at the start of its
    segment. Each bend axis is limited to ``bend_limit_deg`` (the piston limit)."""

    root_length_m: float = 0.25  # swing2 axis to the first flexible joint
    sets: list[ArmSetSpec] = field(
        default_factory=lambda: [ArmSetSpec("upper_arm", 1.0), ArmSetSpec("forearm", 0.9)]
    )
    joints_per_set: int = 2
    radius_m: float = 0.09  # collision capsule around the tube and its pistons
    mass_per_m_kg: float = 40.0
    bend_limit_deg: float = 22.5
    bend_rate_deg_s: float = 10.0
    bend_accel_deg_s2: float = 20.0
    piston_offset_m: float = 0.065  # piston line from the arm axis
    piston_span_m: float = 0.12  # piston attachment distance across a joint (h)
    piston_radius_m: float = 0.02

    @property
    def bend_limit(self) -> float:
        return math.radians(self.bend_limit_deg)

    @property
    def n_joints(self) -> int:
        return self.joints_per_set * len(self.sets)

    @property
    def length(self) -> float:
        return sum(s.length_m for s in self.sets)

    def segment_lengths(self) -> list[float]:
        """(n_joints,) segment length after each universal joint, m."""
        return [
            s.length_m / self.joints_per_set for s in self.sets for _ in range(self.joints_per_set)
        ]


@dataclass
class WristSpec:
    """swing3 (pitches the hand), suspension (prismatic along the hand, + extends), turn2
    (roll), gripper (one moving jaw; ``grip`` = jaw opening, m)."""

    length_m: float = 0.35  # swing3 axis to the suspension housing end
    radius_m: float = 0.07
    slider_length_m: float = 0.25  # suspension cylinder at q = 0
    palm_length_m: float = 0.1
    palm_width_m: float = 0.3
    finger_length_m: float = 0.22
    finger_thickness_m: float = 0.03
    mass_kg: float = 40.0
    swing3: AngleAxis = field(default_factory=lambda: AngleAxis(-90.0, 90.0))
    suspension: LinearAxis = field(default_factory=lambda: LinearAxis(-0.15, 0.15, 0.05, 0.1))
    turn2: AngleAxis = field(default_factory=lambda: AngleAxis(-180.0, 180.0))
    grip: LinearAxis = field(default_factory=lambda: LinearAxis(0.0, 0.2, 0.02, 0.05))


def _default_actuators() -> list["ActuatorSpec"]:
    # Sizes plausible for a 1.5 t water-hydraulic carrier with a 3 m arm (see
    # docs/plan.md): swing cylinders of 80/45 mm on 0.25 m levers, a wrist cylinder of
    # 50/28 mm, a 50/28 mm suspension and a 40/20 mm gripper cylinder; slewing and roll
    # motors (displacement per radian of the joint, through their gears).
    return [
        ActuatorSpec("swing1", "cylinder", bore_m=0.08, rod_m=0.045, lever_m_rad=0.25),
        ActuatorSpec("swing2", "cylinder", bore_m=0.08, rod_m=0.045, lever_m_rad=0.25),
        ActuatorSpec("swing3", "cylinder", bore_m=0.05, rod_m=0.028, lever_m_rad=0.12),
        ActuatorSpec("suspension", "cylinder", bore_m=0.05, rod_m=0.028, lever_m_rad=1.0),
        ActuatorSpec("grip", "cylinder", bore_m=0.04, rod_m=0.02, lever_m_rad=1.0),
        ActuatorSpec("turn1", "motor", displacement_m3_rad=4.8e-4),
        ActuatorSpec("turn2", "motor", displacement_m3_rad=9.5e-5),
    ]


@dataclass
class ActuatorSpec:
    """One hydraulic cylinder or motor driving one position.

    position : the position name it drives (``swing1``, ``suspension``, ...)
    kind : ``cylinder`` (bore_m, rod_m: piston and rod diameters; lever_m_rad: stroke per
        unit of the position, m/rad for a revolute joint, 1 for a prismatic one) or ``motor``
        (displacement_m3_rad: volume per unit of the position, m^3/rad, either direction)
    """

    position: str = ""
    kind: str = "cylinder"
    bore_m: float = 0.0
    rod_m: float = 0.0
    lever_m_rad: float = 1.0
    displacement_m3_rad: float = 0.0


@dataclass
class HydraulicsSpec:
    """The pump and the actuators that share its flow (water hydraulics).

    pump_flow_l_min : the pump's delivery, l/min
    volumetric_efficiency : the actuators' volumetric efficiency (flow drawn = displaced / eta)
    arm_piston_bore_m, arm_piston_rod_m : the four pistons of every flexible joint (their
        strokes from :func:`flexdrake.robot.pistons.piston_strokes`)
    actuators : every other cylinder and motor
    """

    pump_flow_l_min: float = 30.0
    volumetric_efficiency: float = 0.9
    arm_piston_bore_m: float = 0.032
    arm_piston_rod_m: float = 0.018
    actuators: list[ActuatorSpec] = field(default_factory=_default_actuators)

    @property
    def pump_flow_m3_s(self) -> float:
        return self.pump_flow_l_min / 60_000.0

    def validate(self, source: str = "<spec>") -> None:
        def bad(name, value, expected):
            raise SpecError(f"{source}: field 'hydraulics.{name}' = {value!r}: expected {expected}")

        if not (math.isfinite(self.pump_flow_l_min) and self.pump_flow_l_min > 0):
            bad("pump_flow_l_min", self.pump_flow_l_min, "a positive flow in l/min")
        if not 0 < self.volumetric_efficiency <= 1:
            bad("volumetric_efficiency", self.volumetric_efficiency, "a value in (0, 1]")
        if not 0 <= self.arm_piston_rod_m < self.arm_piston_bore_m:
            bad("arm_piston_rod_m", self.arm_piston_rod_m, "0 <= rod < arm_piston_bore_m")
        for i, a in enumerate(self.actuators):
            where = f"actuators[{i}]"
            if a.kind not in ("cylinder", "motor"):
                bad(f"{where}.kind", a.kind, "cylinder or motor")
            if a.kind == "cylinder":
                if not 0 <= a.rod_m < a.bore_m:
                    bad(f"{where}.rod_m", a.rod_m, f"0 <= rod < bore ({a.bore_m})")
                if not a.lever_m_rad > 0:
                    bad(f"{where}.lever_m_rad", a.lever_m_rad, "a positive stroke per unit")
            elif not a.displacement_m3_rad > 0:
                bad(f"{where}.displacement_m3_rad", a.displacement_m3_rad, "a positive volume")


@dataclass
class RobotSpec:
    name: str = "flexarm"
    crawler: CrawlerSpec = field(default_factory=CrawlerSpec)
    column: ColumnSpec = field(default_factory=ColumnSpec)
    arm: ArmSpec = field(default_factory=ArmSpec)
    wrist: WristSpec = field(default_factory=WristSpec)
    hydraulics: HydraulicsSpec = field(default_factory=HydraulicsSpec)
    tool: typing.Optional[ToolSpec] = None  # noqa: UP045 (a tool in the gripper, robot/tool.py)

    @property
    def tcp_offset_m(self) -> float:
        """Distance along the hand from turn2's origin (palm base) to the tcp at q = 0."""
        return self.wrist.palm_length_m + 0.5 * self.wrist.finger_length_m


def load_spec(path: str | Path | None = None, overrides: str | None = None) -> RobotSpec:
    """Load a :class:`RobotSpec`: defaults, then the YAML file (``models/flexarm.yaml`` when
    ``path`` is None), then ``overrides`` (YAML text). The result is validated."""
    spec = load_typed(
        RobotSpec, filename=DEFAULT_SPEC_PATH if path is None else path, overrides=overrides
    )
    validate(spec, source=str(path or DEFAULT_SPEC_PATH))
    return spec


def _walk(obj, prefix=""):
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            yield from _walk(value, name + ".")
        elif isinstance(value, list):
            for i, item in enumerate(value):
                if dataclasses.is_dataclass(item):
                    yield from _walk(item, f"{name}[{i}].")
                else:
                    yield f"{name}[{i}]", item
        else:
            yield name, value


def validate(spec: RobotSpec, source: str = "<spec>") -> None:
    """Raise :class:`SpecError` naming the first invalid field of ``spec``."""

    def bad(field_name: str, value, expected: str):
        raise SpecError(f"{source}: field '{field_name}' = {value!r}: expected {expected}")

    for name, value in _walk(spec):
        leaf = name.rsplit(".", 1)[-1]
        if isinstance(value, float | int) and not isinstance(value, bool):
            if not math.isfinite(value):
                bad(name, value, "a finite number")
            positive = leaf.endswith(("length_m", "width_m", "height_m", "radius_m", "mass_kg"))
            positive |= leaf.startswith(("rate_", "accel_")) or "_rate_" in leaf
            positive |= "_accel_" in leaf or leaf in ("piston_offset_m", "piston_span_m")
            positive |= leaf == "mass_per_m_kg" or leaf.endswith("thickness_m")
            if positive and value <= 0:
                bad(name, value, "a positive value")
            if leaf in ("lower_deg", "upper_deg") and abs(value) > 180:
                bad(name, value, "an angle within [-180, 180] degrees")
        if leaf == "floor_clearance_m" and value < 0:
            bad(name, value, "a non-negative clearance")
    spec.hydraulics.validate(source)
    for axis_name, axis in _axes(spec):
        if axis.lower > axis.upper:
            # report in the unit the person typed: lower_deg / upper_deg or lower_m / upper_m
            unit = "deg" if isinstance(axis, AngleAxis) else "m"
            lo, hi = getattr(axis, f"lower_{unit}"), getattr(axis, f"upper_{unit}")
            bad(f"{axis_name}.lower_{unit}", lo, f"<= {axis_name}.upper_{unit} ({hi} {unit})")
    arm = spec.arm
    if not 0 < arm.bend_limit_deg <= 90:
        bad("arm.bend_limit_deg", arm.bend_limit_deg, "a piston limit in (0, 90] degrees")
    if arm.joints_per_set < 1:
        bad("arm.joints_per_set", arm.joints_per_set, "an integer >= 1")
    if not arm.sets:
        bad("arm.sets", arm.sets, "at least one piston set")
    if arm.piston_offset_m + arm.piston_radius_m > arm.radius_m:
        bad(
            "arm.piston_offset_m",
            arm.piston_offset_m,
            f"pistons inside the arm's collision radius (offset + piston_radius_m <= "
            f"radius_m = {arm.radius_m})",
        )
    names = [s.name for s in arm.sets]
    if len(set(names)) != len(names):
        bad("arm.sets[].name", names, "unique set names")
    c = spec.crawler
    if c.track_height_m + c.floor_clearance_m >= c.height_m:
        bad("crawler.track_height_m", c.track_height_m, "tracks lower than the crawler's deck")
    if 2 * c.track_width_m >= c.width_m:
        bad("crawler.track_width_m", c.track_width_m, "less than half the crawler's width")


def _axes(spec: RobotSpec):
    yield "column.turn1", spec.column.turn1
    yield "column.swing1", spec.column.swing1
    yield "column.swing2", spec.column.swing2
    yield "wrist.swing3", spec.wrist.swing3
    yield "wrist.suspension", spec.wrist.suspension
    yield "wrist.turn2", spec.wrist.turn2
    yield "wrist.grip", spec.wrist.grip
