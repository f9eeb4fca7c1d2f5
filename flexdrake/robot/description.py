"""The robot's links and joints at q = 0, computed from a :class:`RobotSpec`.

One neutral description feeds both emitters (SDFormat in :mod:`.sdformat`, URDF in :mod:`.urdf`).
Poses are given in the model frame M (the crawler's floor frame at q = 0: z up, x forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.robot.spec import RobotSpec

HALF_PI = 0.5 * math.pi
ARM_RPY = (0.0, HALF_PI, 0.0)  # link z along world +x; link x = world -z (down), y = world y

COLORS = {
    "crawler": (0.25, 0.27, 0.3, 1.0),
    "track": (0.1, 0.1, 0.1, 1.0),
    "column": (0.95, 0.65, 0.1, 1.0),
    "arm": (0.9, 0.9, 0.88, 1.0),
    "piston": (0.2, 0.45, 0.85, 1.0),
    "wrist": (0.95, 0.65, 0.1, 1.0),
    "hand": (0.35, 0.35, 0.4, 1.0),
}
# Piston order, and each piston's direction in an arm link's frame (x is down, y is left).
PISTONS = ("up", "down", "left", "right")
PISTON_DIRECTIONS = {
    "up": (-1.0, 0.0),
    "down": (1.0, 0.0),
    "left": (0.0, 1.0),
    "right": (0.0, -1.0),
}


@dataclass
class Shape:
    """``kind`` in box (size xyz), cylinder (radius, length), capsule (radius, length), sphere."""

    kind: str
    dims: tuple[float, ...]
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)  # pose in the link frame
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    name: str = ""


@dataclass
class Link:
    name: str
    xyz: tuple[float, float, float]  # pose in the model frame at q = 0
    rpy: tuple[float, float, float]
    mass: float
    inertia: tuple[float, float, float]  # principal moments about the link origin axes, kg m^2
    visuals: list[Shape] = field(default_factory=list)
    collisions: list[Shape] = field(default_factory=list)


@dataclass
class Joint:
    """``type`` in planar, revolute, prismatic, universal. The joint frame is the child's frame;
    axes are in that frame. Limits are SI, one entry per axis."""

    name: str
    type: str
    parent: str
    child: str
    axes: tuple[tuple[float, float, float], ...] = ()
    lower: tuple[float, ...] = ()
    upper: tuple[float, ...] = ()
    rate: tuple[float, ...] = ()
    accel: tuple[float, ...] = ()


@dataclass
class Frame:
    name: str
    attached_to: str
    xyz: tuple[float, float, float]


@dataclass
class Description:
    name: str
    links: list[Link]
    joints: list[Joint]
    frames: list[Frame]


def _box_inertia(m, sx, sy, sz):
    return (m * (sy**2 + sz**2) / 12, m * (sx**2 + sz**2) / 12, m * (sx**2 + sy**2) / 12)


def _rod_inertia(m, r, length):
    """Solid cylinder along z about its own centre (good enough for planning-only dynamics)."""
    ixx = m * (3 * r**2 + length**2) / 12
    return (ixx, ixx, 0.5 * m * r**2)


def _rod(name: str, radius: float, length: float, color) -> Shape:
    """A capsule along the link's z from its origin (radius, length in m)."""
    return Shape("capsule", (radius, length), (0, 0, 0.5 * length), color=color, name=name)


def _axis_joint(name, jtype, parent, child, axis, ax) -> Joint:
    """A one-axis joint with the limits, rate and acceleration of the spec's ``ax``."""
    return Joint(
        name, jtype, parent, child, (axis,), (ax.lower,), (ax.upper,), (ax.rate,), (ax.accel,)
    )


def _crawler(spec: RobotSpec) -> tuple[Link, Joint]:
    """The crawler body (two tracks and a body between them, every collision shape starting
    ``floor_clearance_m`` above the floor) on a planar joint to the anchor."""
    c = spec.crawler
    inf = math.inf
    z0 = c.floor_clearance_m
    track_y = 0.5 * (c.width_m - c.track_width_m)
    body_z0 = z0 + 0.3 * c.track_height_m
    col = COLORS["crawler"]
    # (name, size xyz, centre xyz)
    boxes = [
        (
            "body",
            (0.92 * c.length_m, c.width_m - 2 * c.track_width_m - 0.02, c.height_m - body_z0),
            (0, 0, 0.5 * (c.height_m + body_z0)),
        ),
        *[
            (
                f"track_{side}",
                (c.length_m, c.track_width_m, c.track_height_m),
                (0, s * track_y, z0 + 0.5 * c.track_height_m),
            )
            for s, side in ((1, "left"), (-1, "right"))
        ],
        ("deck", (0.92 * c.length_m, c.width_m, 0.04), (0, 0, c.height_m - 0.02)),
    ]
    shapes = [
        Shape("box", size, xyz, color=COLORS["track"] if n.startswith("track") else col, name=n)
        for n, size, xyz in boxes
    ]
    inertia = _box_inertia(c.mass_kg, c.length_m, c.width_m, c.height_m)
    link = Link("crawler_body", (0, 0, 0), (0, 0, 0), c.mass_kg, inertia, shapes, shapes)
    joint = Joint(
        "crawler",
        "planar",
        "anchor",
        "crawler_body",
        lower=(-inf, -inf, -inf),
        upper=(inf, inf, inf),
        rate=(c.forward_rate_m_s, c.forward_rate_m_s, math.radians(c.turn_rate_deg_s)),
        accel=(c.forward_accel_m_s2, c.forward_accel_m_s2, math.radians(c.turn_accel_deg_s2)),
    )
    return link, joint


def _arm_segment(spec: RobotSpec, i: int, seg: float, parent: str, x: float, z_top: float):
    """Flexible-arm segment ``i`` (length ``seg`` m) on its universal joint ``arm{i}``: qx about
    link x (+ bends right), qy about link y (+ bends down). Visual: a thinner core tube with the
    four pistons around it, all inside the collision capsule."""
    arm = spec.arm
    m = arm.mass_per_m_kg * seg
    name = f"segment{i}"
    visuals = [_rod(name, 0.6 * arm.radius_m, seg, COLORS["arm"])]
    for p in PISTONS:
        dx, dy = PISTON_DIRECTIONS[p]
        visuals.append(
            Shape(
                "cylinder",
                (arm.piston_radius_m, 0.8 * seg),
                (dx * arm.piston_offset_m, dy * arm.piston_offset_m, 0.5 * seg),
                color=COLORS["piston"],
                name=f"piston_{p}",
            )
        )
    link = Link(
        name,
        (x, 0, z_top),
        ARM_RPY,
        m,
        _rod_inertia(m, arm.radius_m, seg),
        visuals,
        [_rod(name, arm.radius_m, seg, COLORS["arm"])],
    )
    b = arm.bend_limit
    joint = Joint(
        f"arm{i}",
        "universal",
        parent,
        name,
        ((1, 0, 0), (0, 1, 0)),
        (-b, -b),
        (b, b),
        (math.radians(arm.bend_rate_deg_s),) * 2,
        (math.radians(arm.bend_accel_deg_s2),) * 2,
    )
    return link, joint


def _hand_shapes(spec: RobotSpec) -> tuple[list[Shape], Shape]:
    """The palm and fixed finger (on ``hand``), and the moving jaw (on ``jaw``)."""
    w = spec.wrist
    g_max, t = w.grip.upper_m, w.finger_thickness_m
    finger = (0.6 * w.palm_width_m, t, w.finger_length_m)
    hand = [
        Shape(
            "box",
            (w.palm_width_m, g_max + 2 * t, w.palm_length_m),
            (0, 0, 0.5 * w.palm_length_m),
            color=COLORS["hand"],
            name="palm",
        ),
        Shape(
            "box",
            finger,
            (0, 0.5 * g_max + 0.5 * t, w.palm_length_m + 0.5 * w.finger_length_m),
            color=COLORS["hand"],
            name="finger_fixed",
        ),
    ]
    jaw = Shape(
        "box", finger, (0, 0, 0.5 * w.finger_length_m), color=COLORS["hand"], name="finger_moving"
    )
    return hand, jaw


def describe(spec: RobotSpec) -> Description:
    """The links, joints and frames of the robot at q = 0.

    The crawler and the arm's segments have builders of their own; every other link is one
    row of a table (its shape, mass, inertia, pose and the joint that moves it), laid out
    along the chain: the turntable (turn1), column (swing1), boom (swing2), wrist (swing3,
    + lowers the hand), slider (suspension, + extends), hand (turn2, roll) and jaw (grip).
    """
    c, col, arm, w = spec.crawler, spec.column, spec.arm, spec.wrist
    links = [Link("anchor", (0, 0, 0), (0, 0, 0), 1e-3, (1e-6, 1e-6, 1e-6))]
    crawler, crawler_joint = _crawler(spec)
    links.append(crawler)
    joints = [crawler_joint]

    mx = col.mount_x_m
    z_tt = c.height_m
    z_sw1 = z_tt + col.turntable_height_m
    z_top = z_sw1 + col.length_m

    def rows_link(name, xyz, rpy, mass, inertia, shapes, joint):
        links.append(Link(name, xyz, rpy, mass, inertia, list(shapes), list(shapes)))
        joints.append(joint)

    tt = Shape(
        "cylinder",
        (col.turntable_radius_m, col.turntable_height_m),
        (0, 0, 0.5 * col.turntable_height_m),
        color=COLORS["column"],
        name="turntable",
    )
    m_tt, m_col = 0.3 * col.mass_kg, 0.7 * col.mass_kg
    boom_mass = arm.mass_per_m_kg * arm.root_length_m
    # (link, pose xyz, rpy, mass, inertia, shapes, joint): the column and the boom
    for row in (
        (
            "turntable",
            (mx, 0, z_tt),
            (0, 0, 0),
            m_tt,
            _rod_inertia(m_tt, col.turntable_radius_m, col.turntable_height_m),
            [tt],
            _axis_joint("turn1", "revolute", "crawler_body", "turntable", (0, 0, 1), col.turn1),
        ),
        (
            "column",
            (mx, 0, z_sw1),
            (0, 0, 0),
            m_col,
            _rod_inertia(m_col, col.radius_m, col.length_m),
            [_rod("column", col.radius_m, col.length_m, COLORS["column"])],
            _axis_joint("swing1", "revolute", "turntable", "column", (0, 1, 0), col.swing1),
        ),
        (
            "boom",
            (mx, 0, z_top),
            ARM_RPY,
            boom_mass,
            _rod_inertia(boom_mass, arm.radius_m, arm.root_length_m),
            [_rod("boom", arm.radius_m, arm.root_length_m, COLORS["arm"])],
            # swing2 about world y: + lowers the arm (link z = +x turns towards -z)
            _axis_joint("swing2", "revolute", "column", "boom", (0, 1, 0), col.swing2),
        ),
    ):
        rows_link(*row)

    x = mx + arm.root_length_m
    parent = "boom"
    for i, seg in enumerate(arm.segment_lengths()):
        link, joint = _arm_segment(spec, i, seg, parent, x, z_top)
        links.append(link)
        joints.append(joint)
        parent = link.name
        x += seg

    slider = Shape(
        "cylinder",
        (0.8 * w.radius_m, w.slider_length_m),
        (0, 0, 0.5 * w.slider_length_m),
        color=COLORS["wrist"],
        name="slider",
    )
    hand, jaw = _hand_shapes(spec)
    g_max, t = w.grip.upper_m, w.finger_thickness_m
    x_slider = x + w.length_m
    x_hand = x_slider + w.slider_length_m
    m_w, m_s, m_h, m_j = (f * w.mass_kg for f in (0.4, 0.2, 0.3, 0.1))
    # the wrist chain; the hand frame at q = 0 is R_y(90 deg): hand y = world y, hand z =
    # world x, hand x = -world z. The moving jaw touches the fixed one at grip = 0; + opens
    # it (towards link -y).
    for row in (
        (
            "wrist",
            (x, 0, z_top),
            ARM_RPY,
            m_w,
            _rod_inertia(m_w, w.radius_m, w.length_m),
            [_rod("wrist", w.radius_m, w.length_m, COLORS["wrist"])],
            _axis_joint("swing3", "revolute", parent, "wrist", (0, 1, 0), w.swing3),
        ),
        (
            "slider",
            (x_slider, 0, z_top),
            ARM_RPY,
            m_s,
            _rod_inertia(m_s, w.radius_m, w.slider_length_m),
            [slider],
            _axis_joint("suspension", "prismatic", "wrist", "slider", (0, 0, 1), w.suspension),
        ),
        (
            "hand",
            (x_hand, 0, z_top),
            ARM_RPY,
            m_h,
            _box_inertia(m_h, w.palm_width_m, g_max, w.palm_length_m),
            hand,
            _axis_joint("turn2", "revolute", "slider", "hand", (0, 0, 1), w.turn2),
        ),
        (
            "jaw",
            (x_hand + w.palm_length_m, 0.5 * g_max - 0.5 * t, z_top),
            ARM_RPY,
            m_j,
            _box_inertia(m_j, 0.6 * w.palm_width_m, t, w.finger_length_m),
            [jaw],
            _axis_joint("grip", "prismatic", "hand", "jaw", (0, -1, 0), w.grip),
        ),
    ):
        rows_link(*row)
    frames = [Frame("tcp", "hand", (0.0, 0.0, spec.tcp_offset_m))]
    return Description(spec.name, links, joints, frames)


def rpy_matrix(rpy) -> np.ndarray:
    """Rotation matrix of SDFormat/URDF roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r))."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )
