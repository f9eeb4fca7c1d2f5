"""The console's operation parts and the joints they drive: the one table every feature uses.

A part moves its positions together: ``position_name -> sign``, where the sign says which way the
joint moves when the operator pushes the part in its named direction. ``crawler_forward`` drives
along the crawler's heading, so it moves ``crawler_x`` and ``crawler_y`` by cos/sin of the yaw.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Part:
    """One operation part of the console.

    name : str, the console's name (``swing1``, ``bend_up``, ``crawler_forward``, ...)
    positions : tuple of (position name, sign)
    kind : "joint" (each position moves by sign * stroke) or "heading" (crawler forward)
    unit : "rad" or "m"
    """

    name: str
    positions: tuple[tuple[str, float], ...]
    kind: str = "joint"
    unit: str = "rad"


def parts_table(n_arm_joints: int) -> dict[str, Part]:
    """The operation parts of a robot with ``n_arm_joints`` universal joints, in console order."""
    arm = range(n_arm_joints)
    table = [
        Part("crawler_forward", (("crawler_x", 1.0), ("crawler_y", 1.0)), "heading", "m"),
        Part("crawler_turn", (("crawler_qz", 1.0),)),
        Part("turn1", (("turn1", 1.0),)),
        Part("swing1", (("swing1", 1.0),)),
        Part("swing2", (("swing2", 1.0),)),
        # qy bends about the link y axis (world y at q = 0): + bends down, - bends up.
        Part("bend_up", tuple((f"arm{i}_qy", -1.0) for i in arm)),
        Part("bend_down", tuple((f"arm{i}_qy", 1.0) for i in arm)),
        # qx bends about the link x axis (world -z at q = 0): + bends right, - bends left.
        Part("bend_left", tuple((f"arm{i}_qx", -1.0) for i in arm)),
        Part("bend_right", tuple((f"arm{i}_qx", 1.0) for i in arm)),
        Part("swing3", (("swing3", 1.0),)),
        Part("suspension", (("suspension", 1.0),), unit="m"),
        Part("turn2", (("turn2", 1.0),)),
        # grip closes the jaws: the joint is the jaw opening.
        Part("grip", (("grip", -1.0),), unit="m"),
    ]
    return {p.name: p for p in table}


def part_of_position(table: dict[str, Part], position: str) -> str:
    """The part(s) that move ``position``, as ``"+part"``/``"-part"`` joined by ``/``,
    e.g. ``"bend_down/bend_up"`` for ``arm0_qy`` (the first moves it +)."""
    plus = [p.name for p in table.values() for n, s in p.positions if n == position and s > 0]
    minus = [p.name for p in table.values() for n, s in p.positions if n == position and s < 0]
    return "/".join(plus + minus)
