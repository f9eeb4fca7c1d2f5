"""Simulate an operation file against the world: :func:`simulate` -> :class:`ManualRun`."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import InputError
from flexdrake.manual.check import check_spans, contact_intervals
from flexdrake.manual.console import ConsoleConfig, knots, timeline
from flexdrake.manual.ops import Operation
from flexdrake.planning.result import trajectory_csv
from flexdrake.results import Result, Status


@dataclass
class ManualRun(Result):
    """A manual (console) run, checked against the world at every sample.

    duration_s : length of the run (s); to the stop when it stopped at a contact
    n_operations : operations in the file; operations : each operation's timing and stroke
    first_contact_s : first time the exact clearance falls below zero (touching), or None
    first_within_margin_s : the moment of contact: first time any part comes within the
        margin (or touches), or None
    contact_policy : ``continue`` or ``stop``; continued : whether the run went on after it
    contacts : every contact interval {t_start_s, t_end_s, touching, min_clearance_m, t_min_s,
        parts, pairs, p_W (3,) m}
    min_clearance_m, t_s : the smallest exact clearance found and when;
        min_clearance_lower_m : proven lower bound over every sample
    clearance_kind : what ``min_clearance_m`` is: ``signed`` (closed parts: negative is the
        depth in material) or ``unsigned_distance`` (an open surface such as a scan: a
        distance to it, negative where it cuts into the robot); each contact has its own
    warnings : limit stops and other notes
    samples : samples of dt_s in the run; trajectory_rows : rows of t, Q and the CSV
    t (m,), Q (m, nq), k (m,) : the trajectory's rows (not in the JSON): the samples of
        dt_s, sample k[i] at t[i], without the inside of each stretch where the robot stands
        still (its first two and last two samples are kept; see
        :func:`flexdrake.manual.console.knots`): linear interpolation in t gives every sample
    """

    status: Status
    reason: str
    duration_s: float = 0.0
    n_operations: int = 0
    operations: list = field(default_factory=list)
    first_contact_s: float | None = None
    first_within_margin_s: float | None = None
    contact_policy: str = "continue"
    continued: bool = True
    contacts: list = field(default_factory=list)
    min_clearance_m: float | None = None
    t_s: float | None = None
    min_clearance_parts: list = field(default_factory=list)
    min_clearance_lower_m: float | None = None
    clearance_kind: str = "signed"
    margin_m: float = 0.0
    warnings: list = field(default_factory=list)
    samples: int = 0
    trajectory_rows: int = 0
    checked_configurations: int = 0
    exact_checks: int = 0
    fine_checks: int = 0
    simulate_time_s: float = 0.0
    dt_s: float = 0.01
    position_names: list = field(default_factory=list, metadata={"json": False})
    t: np.ndarray = field(default_factory=lambda: np.zeros(0), metadata={"json": False})
    Q: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)), metadata={"json": False})
    k: np.ndarray = field(default_factory=lambda: np.zeros(0, int), metadata={"json": False})
    motions: list = field(default_factory=list, metadata={"json": False})

    def trajectory_csv(self) -> str:
        """Header ``t`` then the position names (Drake's order); one row per row of t, Q:
        every sample of dt_s where the robot moves, and the first two and last two samples
        of each stretch where it stands still (linear interpolation in t gives the rest)."""
        return trajectory_csv(self.t, self.Q, self.position_names)


def simulate(
    ops: list[Operation],
    world,
    start_q,
    config: ConsoleConfig | None = None,
    worlds=None,
) -> ManualRun:
    """Run ``ops`` on the console model from ``start_q`` (nq,) in ``world`` and check the
    robot at every sample (every ``config.dt_s``; a stretch where it stands still is one
    posture, checked once, whatever its length).

    world : :class:`flexdrake.world.World` (its robot gives the rates, limits and parts)
    worlds : optional callable ``worlds(motions) -> [(t_start_s, t_end_s, world), ...]``:
        other worlds for time spans of the run (a world with a held object, from
        ``flexdrake.world.held.with_held``), given the timed operations
    Returns a :class:`ManualRun`: ok when nothing came within the margin, colliding otherwise.
    """
    t0 = time.perf_counter()
    config = config or ConsoleConfig()
    config.validate()
    robot = world.robot
    start_q = world.check_q(start_q, "start_q")
    problems = robot.limit_problems(start_q)
    if problems:
        raise InputError(f"start posture outside the joint limits: {'; '.join(problems)}")
    motions, _, warnings = timeline(ops, robot, start_q, config)
    spans = worlds(motions) if worlds is not None else []
    breaks = [tb for a, b, _ in spans for tb in (a, b)]
    k_all, t, Q = knots(motions, start_q, config.dt_s, breaks)
    chk = check_spans(world, t, Q, spans, config.max_verify)
    contacts = contact_intervals(t, chk)
    near = [s for s, _, _ in chk.intervals]
    touch = [k for _, _, k in chk.intervals if k >= 0]
    first_near = float(t[near[0]]) if near else None
    first_touch = float(t[touch[0]]) if touch else None
    continued = True
    if config.on_contact == "stop" and len(near):
        k = int(near[0])
        continued = k == len(t) - 1
        t, Q, k_all = t[: k + 1], Q[: k + 1], k_all[: k + 1]
        contacts = [c for c in contacts if c["t_start_s"] <= t[-1]]
        for c in contacts:
            c["t_end_s"] = min(c["t_end_s"], float(t[-1]))
            if c["first_touch_s"] is not None and c["first_touch_s"] > t[-1]:
                c["first_touch_s"], c["touching"] = None, False
        if first_touch is not None and first_touch > t[-1]:
            first_touch = None
    # minimum clearance (over the samples kept)
    kept = [(k, r) for k, r in chk.reports.items() if r.exact and k < len(t)]
    min_c, t_min, min_parts = None, None, []
    kind = getattr(world, "clearance_kind", "signed")
    if kept:
        k, rep = min(kept, key=lambda kr: kr[1].min_clearance_m)
        if math.isfinite(rep.min_clearance_m):
            min_c, t_min = float(rep.min_clearance_m), float(t[k])
            min_parts = sorted({c.link for c in rep.contacts} | {c.other for c in rep.contacts})
            kind = getattr(rep, "clearance_kind", kind)
    lower = float(chk.lower_m[: len(t)].min()) if len(t) else None
    if lower is not None and min_c is not None:
        lower = min(lower, min_c)
    ops_out = [m.to_dict(_unit(robot, m.part)) for m in motions if m.t_start_s <= t[-1]]
    if contacts:
        first = contacts[0]
        status = Status.COLLIDING
        what = "touches" if first["touching"] else "comes within the margin of"
        pair = first["pairs"][0] if first["pairs"] else None
        names = f"{pair['link']} {what} {pair['other']}" if pair else "contact"
        reason = (
            f"{names} at t = {first['t_start_s']:.2f} s; {len(contacts)} contact interval(s)"
            + ("; the run continued" if continued else "; stopped at the contact")
        )
    else:
        status = Status.OK
        reason = ""
    return ManualRun(
        status=status,
        reason=reason,
        duration_s=float(t[-1]),
        n_operations=len(ops),
        operations=ops_out,
        first_contact_s=first_touch,
        first_within_margin_s=first_near,
        contact_policy=config.on_contact,
        continued=continued,
        contacts=contacts,
        min_clearance_m=min_c,
        t_s=t_min,
        min_clearance_parts=min_parts,
        min_clearance_lower_m=lower,
        clearance_kind=kind,
        margin_m=world.margin_m,
        warnings=warnings,
        samples=int(k_all[-1]) + 1,
        trajectory_rows=len(t),
        checked_configurations=chk.n_unique,
        exact_checks=chk.n_verify,
        fine_checks=chk.n_check,
        simulate_time_s=time.perf_counter() - t0,
        dt_s=config.dt_s,
        position_names=list(world.position_names),
        t=t,
        Q=Q,
        k=k_all,
        motions=motions,
    )


def _unit(robot, part: str) -> str:
    p = robot.parts.get(part)
    return p.unit if p is not None else "s"


def replace_config(config: ConsoleConfig | None, **overrides) -> ConsoleConfig:
    """``config`` (default ConsoleConfig()) with the overrides that are not None."""
    base = config or ConsoleConfig()
    given = {k: v for k, v in overrides.items() if v is not None}
    return dataclasses.replace(base, **given)
