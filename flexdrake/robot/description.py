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


def describe(spec: RobotSpec) -> Description:
    """The links, joints and frames of the robot at q = 0."""
    c, col, arm, w = spec.crawler, spec.column, spec.arm, spec.wrist
    inf = math.inf
    links: list[Link] = []
    joints: list[Joint] = []

    links.append(Link("anchor", (0, 0, 0), (0, 0, 0), 1e-3, (1e-6, 1e-6, 1e-6)))

    # Crawler: two tracks and a body between them; every collision shape starts
    # floor_clearance_m above the floor.
    z0 = c.floor_clearance_m
    track_y = 0.5 * (c.width_m - c.track_width_m)
    body_z0 = z0 + 0.3 * c.track_height_m
    body = Shape(
        "box",
        (0.92 * c.length_m, c.width_m - 2 * c.track_width_m - 0.02, c.height_m - body_z0),
        (0, 0, 0.5 * (c.height_m + body_z0)),
        color=COLORS["crawler"],
        name="body",
    )
    tracks = [
        Shape(
            "box",
            (c.length_m, c.track_width_m, c.track_height_m),
            (0, s * track_y, z0 + 0.5 * c.track_height_m),
            color=COLORS["track"],
            name=f"track_{side}",
        )
        for s, side in ((1, "left"), (-1, "right"))
    ]
    deck = Shape(
        "box",
        (0.92 * c.length_m, c.width_m, 0.04),
        (0, 0, c.height_m - 0.02),
        color=COLORS["crawler"],
        name="deck",
    )
    shapes = [body, *tracks, deck]
    links.append(
        Link(
            "crawler_body",
            (0, 0, 0),
            (0, 0, 0),
            c.mass_kg,
            _box_inertia(c.mass_kg, c.length_m, c.width_m, c.height_m),
            visuals=shapes,
            collisions=shapes,
        )
    )
    joints.append(
        Joint(
            "crawler",
            "planar",
            "anchor",
            "crawler_body",
            lower=(-inf, -inf, -inf),
            upper=(inf, inf, inf),
            rate=(c.forward_rate_m_s, c.forward_rate_m_s, math.radians(c.turn_rate_deg_s)),
            accel=(c.forward_accel_m_s2, c.forward_accel_m_s2, math.radians(c.turn_accel_deg_s2)),
        )
    )

    def axis_joint(name, jtype, parent, child, axis, ax):
        return Joint(
            name, jtype, parent, child, (axis,), (ax.lower,), (ax.upper,), (ax.rate,), (ax.accel,)
        )

    # Column: turntable (turn1), column (swing1), boom (swing2).
    mx = col.mount_x_m
    z_tt = c.height_m
    z_sw1 = z_tt + col.turntable_height_m
    z_top = z_sw1 + col.length_m
    tt = Shape(
        "cylinder",
        (col.turntable_radius_m, col.turntable_height_m),
        (0, 0, 0.5 * col.turntable_height_m),
        color=COLORS["column"],
        name="turntable",
    )
    links.append(
        Link(
            "turntable",
            (mx, 0, z_tt),
            (0, 0, 0),
            0.3 * col.mass_kg,
            _rod_inertia(0.3 * col.mass_kg, col.turntable_radius_m, col.turntable_height_m),
            [tt],
            [tt],
        )
    )
    joints.append(
        axis_joint("turn1", "revolute", "crawler_body", "turntable", (0, 0, 1), col.turn1)
    )
    column = Shape(
        "capsule",
        (col.radius_m, col.length_m),
        (0, 0, 0.5 * col.length_m),
        color=COLORS["column"],
        name="column",
    )
    links.append(
        Link(
            "column",
            (mx, 0, z_sw1),
            (0, 0, 0),
            0.7 * col.mass_kg,
            _rod_inertia(0.7 * col.mass_kg, col.radius_m, col.length_m),
            [column],
            [column],
        )
    )
    joints.append(axis_joint("swing1", "revolute", "turntable", "column", (0, 1, 0), col.swing1))

    def rod(name, radius, length, color):
        return Shape("capsule", (radius, length), (0, 0, 0.5 * length), color=color, name=name)

    boom_mass = arm.mass_per_m_kg * arm.root_length_m
    boom = rod("boom", arm.radius_m, arm.root_length_m, COLORS["arm"])
    links.append(
        Link(
            "boom",
            (mx, 0, z_top),
            ARM_RPY,
            boom_mass,
            _rod_inertia(boom_mass, arm.radius_m, arm.root_length_m),
            [boom],
            [boom],
        )
    )
    # swing2 about world y: + lowers the arm (link z = +x turns towards -z).
    joints.append(axis_joint("swing2", "revolute", "column", "boom", (0, 1, 0), col.swing2))

    # Flexible arm: universal joints arm0..arm{n-1}; qx about link x (+ bends right),
    # qy about link y (+ bends down).
    x = mx + arm.root_length_m
    parent = "boom"
    b = arm.bend_limit
    for i, seg in enumerate(arm.segment_lengths()):
        m = arm.mass_per_m_kg * seg
        # Visual: a thinner core tube with the four pistons around it, all inside the
        # collision capsule.
        visuals = [rod(f"segment{i}", 0.6 * arm.radius_m, seg, COLORS["arm"])]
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
        name = f"segment{i}"
        links.append(
            Link(
                name,
                (x, 0, z_top),
                ARM_RPY,
                m,
                _rod_inertia(m, arm.radius_m, seg),
                visuals,
                [rod(name, arm.radius_m, seg, COLORS["arm"])],
            )
        )
        joints.append(
            Joint(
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
        )
        parent = name
        x += seg

    # Wrist: swing3 (+ lowers the hand), suspension (+ extends), turn2 (roll), grip.
    wrist = rod("wrist", w.radius_m, w.length_m, COLORS["wrist"])
    links.append(
        Link(
            "wrist",
            (x, 0, z_top),
            ARM_RPY,
            0.4 * w.mass_kg,
            _rod_inertia(0.4 * w.mass_kg, w.radius_m, w.length_m),
            [wrist],
            [wrist],
        )
    )
    joints.append(axis_joint("swing3", "revolute", parent, "wrist", (0, 1, 0), w.swing3))
    x += w.length_m
    slider = Shape(
        "cylinder",
        (0.8 * w.radius_m, w.slider_length_m),
        (0, 0, 0.5 * w.slider_length_m),
        color=COLORS["wrist"],
        name="slider",
    )
    links.append(
        Link(
            "slider",
            (x, 0, z_top),
            ARM_RPY,
            0.2 * w.mass_kg,
            _rod_inertia(0.2 * w.mass_kg, w.radius_m, w.slider_length_m),
            [slider],
            [slider],
        )
    )
    joints.append(axis_joint("suspension", "prismatic", "wrist", "slider", (0, 0, 1), w.suspension))
    x += w.slider_length_m
    g_max = w.grip.upper_m
    t = w.finger_thickness_m
    palm = Shape(
        "box",
        (w.palm_width_m, g_max + 2 * t, w.palm_length_m),
        (0, 0, 0.5 * w.palm_length_m),
        color=COLORS["hand"],
        name="palm",
    )
    finger_z = w.palm_length_m + 0.5 * w.finger_length_m
    fixed_finger = Shape(
        "box",
        (0.6 * w.palm_width_m, t, w.finger_length_m),
        (0, 0.5 * g_max + 0.5 * t, finger_z),
        color=COLORS["hand"],
        name="finger_fixed",
    )
    links.append(
        Link(
            "hand",
            (x, 0, z_top),
            ARM_RPY,
            0.3 * w.mass_kg,
            _box_inertia(0.3 * w.mass_kg, w.palm_width_m, g_max, w.palm_length_m),
            [palm, fixed_finger],
            [palm, fixed_finger],
        )
    )
    joints.append(axis_joint("turn2", "revolute", "slider", "hand", (0, 0, 1), w.turn2))
    # Moving jaw: at grip = 0 it touches the fixed jaw; + opens it (towards link -y).
    jaw_y = 0.5 * g_max - 0.5 * t
    jaw = Shape(
        "box",
        (0.6 * w.palm_width_m, t, w.finger_length_m),
        (0, 0, 0.5 * w.finger_length_m),
        color=COLORS["hand"],
        name="finger_moving",
    )
    # Hand frame at q = 0 is R_y(90 deg): hand y = world y, hand z = world x, hand x = -world z.
    links.append(
        Link(
            "jaw",
            (x + w.palm_length_m, jaw_y, z_top),
            ARM_RPY,
            0.1 * w.mass_kg,
            _box_inertia(0.1 * w.mass_kg, 0.6 * w.palm_width_m, t, w.finger_length_m),
            [jaw],
            [jaw],
        )
    )
    joints.append(axis_joint("grip", "prismatic", "hand", "jaw", (0, -1, 0), w.grip))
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
