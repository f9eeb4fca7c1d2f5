"""The console model: how the robot moves when an operator works the levers.

* one part moves at a time (``max_parts_at_once: 1``); with more, consecutive operations on
  parts that share no position run together, up to that many;
* each part moves at its rate with the acceleration ramps (a rest-to-rest trapezoid; the
  rate and the acceleration of a part are the smallest over the positions it drives, from
  ``robot.v_max`` / ``robot.a_max``);
* a switching time (the operator's reaction, ``switch_s``) separates two operations; each
  operation starts on a sample of the ``dt_s`` grid (rounded up);
* a part pushed past a limit stops there (its stroke is cut to the limit), with a warning.

:func:`timeline` turns operations into timed :class:`Motion` pieces; :func:`sample` gives the
trajectory every ``dt_s``, :func:`knots` the same samples without the inside of each still
stretch (a wait, a switch, a lever held at a limit): what the simulation checks and writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import InputError, SpecError
from flexdrake.manual.ops import WAIT, Operation
from flexdrake.planning.timing import trapezoid_distance, trapezoid_stroke, trapezoid_time

POLICIES = ("continue", "stop")


@dataclass
class ConsoleConfig:
    """Settings of the console model and of the manual simulation (SI).

    max_parts_at_once : how many parts the operator moves together (1: one at a time)
    switch_s : time between two operations (reaction), s
    dt_s : sample period of the trajectory, s
    on_contact : ``continue`` (record the contact and go on) or ``stop`` (stop at the first
        moment within the margin, as a careful operator would)
    max_verify : most exact checks (world.verify) spent on one run's minimum clearance
        search beyond the contacts' (contacts are always resolved exactly)
    """

    max_parts_at_once: int = 1
    switch_s: float = 1.0
    dt_s: float = 0.01
    on_contact: str = "continue"
    max_verify: int = 2

    def validate(self) -> None:
        if not (isinstance(self.max_parts_at_once, int) and self.max_parts_at_once >= 1):
            raise SpecError(
                f"ConsoleConfig.max_parts_at_once = {self.max_parts_at_once!r}: expected an "
                "integer >= 1"
            )
        if not (math.isfinite(self.switch_s) and self.switch_s >= 0):
            raise SpecError(f"ConsoleConfig.switch_s = {self.switch_s!r}: expected >= 0 s")
        if not (math.isfinite(self.dt_s) and 0 < self.dt_s <= 1.0):
            raise SpecError(f"ConsoleConfig.dt_s = {self.dt_s!r}: expected 0 < dt_s <= 1 s")
        if self.on_contact not in POLICIES:
            raise SpecError(
                f"ConsoleConfig.on_contact = {self.on_contact!r}: expected one of {POLICIES}"
            )
        if not (isinstance(self.max_verify, int) and self.max_verify >= 1):
            raise SpecError(f"ConsoleConfig.max_verify = {self.max_verify!r}: expected >= 1")


@dataclass
class Motion:
    """One timed operation.

    index : operation number (0-based, file order); group : the operations moving together
    part : console part (or ``wait``); t_start_s, duration_s : when and how long (s)
    stroke : signed stroke actually moved (rad or m); commanded : what was asked
    rate, accel : the part's rate and acceleration used (SI)
    idx, signs : positions moved and their signs; heading : yaw (rad) for crawler_forward
    limited : True when a limit cut the stroke
    """

    index: int
    group: int
    part: str
    t_start_s: float
    duration_s: float
    stroke: float
    commanded: float
    rate: float
    accel: float
    idx: np.ndarray = field(default_factory=lambda: np.zeros(0, int))
    signs: np.ndarray = field(default_factory=lambda: np.zeros(0))
    kind: str = "joint"
    heading: float = 0.0
    limited: bool = False
    note: str = ""

    @property
    def t_end_s(self) -> float:
        return self.t_start_s + self.duration_s

    def to_dict(self, unit: str) -> dict:
        scale = math.degrees(1.0) if unit == "rad" else 1.0
        key = "deg" if unit == "rad" else "m"
        d = {
            "index": self.index,
            "part": self.part,
            "t_start_s": self.t_start_s,
            "t_end_s": self.t_end_s,
            "duration_s": self.duration_s,
        }
        if self.part != WAIT:
            d[f"amount_{key}"] = self.stroke * scale
            d[f"commanded_{key}"] = self.commanded * scale
            d["limited"] = self.limited
        if self.note:
            d["note"] = self.note
        return d


def operation_start(t_end: float | None, switch_s: float, dt_s: float) -> float:
    """When the next operation starts (s): the first one (``t_end`` None) at 0; any other on
    the first sample of the ``dt_s`` grid at or after ``t_end + switch_s``, the end of the
    previous one plus the switching time (within 1e-9 of a sample counts as on it, so float
    noise does not cost a sample). THE start rule: :func:`timeline` and the teleop console
    (:mod:`flexdrake.viz.teleop`) both call it."""
    if t_end is None:
        return 0.0
    return math.ceil((t_end + switch_s) / dt_s - 1e-9) * dt_s


def part_rate(robot, part) -> tuple[float, float]:
    """(rate, accel) of a console part: the smallest over its positions (SI)."""
    idx = [robot.index(n) for n, _ in part.positions]
    return float(np.min(robot.v_max[idx])), float(np.min(robot.a_max[idx]))


def _limit_stroke(robot, idx, signs, q, stroke: float) -> float:
    """The largest stroke towards sign(stroke), at most |stroke|, that keeps every moved
    position within its limits (0 when one is already at or past its limit)."""
    if stroke == 0.0:
        return 0.0
    direction = np.sign(stroke) * signs
    room = np.where(direction > 0, robot.q_upper[idx] - q[idx], q[idx] - robot.q_lower[idx])
    room = np.maximum(room / np.abs(signs), 0.0)
    return float(np.sign(stroke) * min(abs(stroke), float(room.min())))


def _groups(ops: list[Operation], parts: dict, n: int) -> list[list[int]]:
    """Operation indices that move together: up to ``n`` consecutive operations whose parts
    share no position (``wait`` always alone; crawler_forward never with crawler_turn)."""
    groups: list[list[int]] = []
    used: set[str] = set()
    for k, op in enumerate(ops):
        pos = set() if op.part == WAIT else {p for p, _ in parts[op.part].positions}
        if op.part in ("crawler_forward", "crawler_turn"):
            pos |= {"crawler_x", "crawler_y", "crawler_qz"}
        fits = (
            groups
            and n > 1
            and op.part != WAIT
            and ops[groups[-1][0]].part != WAIT
            and len(groups[-1]) < n
            and not (pos & used)
        )
        if fits:
            groups[-1].append(k)
            used |= pos
        else:
            groups.append([k])
            used = set(pos)
    return groups


def timeline(ops: list[Operation], robot, start_q, config: ConsoleConfig):
    """Timed motions of ``ops`` from ``start_q`` (nq,). Returns (motions, q_end (nq,),
    warnings: list[str])."""
    q = robot.check_q(start_q, "start_q").copy()
    motions: list[Motion] = []
    warnings: list[str] = []
    t = None
    for g, members in enumerate(_groups(ops, robot.parts, config.max_parts_at_once)):
        # an operation starts on a sample (the console is read every dt_s), so that no
        # sample step holds the end of one operation and the start of the next
        t = operation_start(t, config.switch_s, config.dt_s)
        q_next = q.copy()
        group_end = 0.0
        for k in members:
            op = ops[k]
            if op.part == WAIT:
                d = float(op.duration_s or 0.0)
                motions.append(Motion(k, g, WAIT, t, d, 0.0, 0.0, 0.0, 0.0, note=op.note))
                group_end = max(group_end, d)
                continue
            part = robot.parts[op.part]
            rate, accel = part_rate(robot, part)
            idx = np.array([robot.index(n) for n, _ in part.positions], int)
            signs = np.array([s for _, s in part.positions], float)
            if op.amount is not None:
                commanded = float(op.amount)
            else:
                commanded = op.direction * trapezoid_distance(op.duration_s, rate, accel)
            heading = 0.0
            if part.kind == "heading":
                heading = float(q[robot.index("crawler_qz")])
                stroke = commanded
            else:
                stroke = _limit_stroke(robot, idx, signs, q, commanded)
            limited = abs(stroke - commanded) > 1e-12
            dur = float(trapezoid_time(stroke, rate, accel))
            if op.amount is None:
                dur = max(dur, float(op.duration_s))
            if limited:
                where = f" (line {op.line})" if op.line else ""
                unit = "deg" if part.unit == "rad" else "m"
                scale = math.degrees(1.0) if part.unit == "rad" else 1.0
                warnings.append(
                    f"operation {k + 1}{where}: {op.part} stopped at its limit after "
                    f"{stroke * scale:.4g} {unit} of {commanded * scale:.4g} {unit}"
                )
            m = Motion(
                k, g, op.part, t, dur, stroke, commanded, rate, accel, idx, signs,
                part.kind, heading, limited, op.note,
            )  # fmt: skip
            motions.append(m)
            _apply(q_next, m, stroke)
            group_end = max(group_end, dur)
        q = q_next
        t += group_end
    return motions, q, warnings


def _apply(q: np.ndarray, m: Motion, s) -> None:
    """Add stroke ``s`` (float or (n,) array) of motion ``m`` to q ((nq,) or (n, nq))."""
    if m.kind == "heading":
        ix, iy = m.idx
        q[..., ix] += np.cos(m.heading) * s
        q[..., iy] += np.sin(m.heading) * s
    else:
        q[..., m.idx] += np.multiply.outer(s, m.signs)


#: The most rows a trajectory may hold: samples of :func:`sample`, or the rows of
#: :func:`knots` (the samples where the robot moves; 2.8 h of motion at 0.01 s; Q then takes
#: ~0.2 GB): a run that would need more is an error before anything is allocated.
MAX_SAMPLES = 1_000_000
#: The longest run, s (11.6 days; the trajectory CSV's 9 significant digits still give t to
#: 1 ms, and a replay's frame clock at 30 fps stays under 0.3 GB).
MAX_RUN_S = 1.0e6


def _n_samples(motions: list[Motion], dt_s: float) -> tuple[float, float]:
    """(total duration s, number of samples of the dt_s grid, the last one at the end)."""
    total = max((m.t_end_s for m in motions), default=0.0)
    n = math.ceil(total / dt_s - 1e-9) + 1 if math.isfinite(total) else math.inf
    return total, n


def _longest(motions: list[Motion]) -> str:
    m = max(motions, key=lambda m: m.duration_s)
    return f"the longest is operation {m.index + 1}, {m.part} for {m.duration_s:.6g} s"


def _too_long(motions: list[Motion], total: float, n: float, dt_s: float, what: str):
    return InputError(
        f"the operations take {total:.6g} s, {n:.3g} {what} of {dt_s:g} s: more than the "
        f"{MAX_SAMPLES:,} a run may hold ({MAX_SAMPLES * dt_s:g} s); {_longest(motions)}"
    )


def _positions(motions: list[Motion], start_q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(len(t), nq) positions at the times t (n,) s: the start plus every motion's stroke."""
    Q = np.tile(np.asarray(start_q, float), (len(t), 1))
    for m in motions:
        if moving_span(m) > 0.0:
            _apply(Q, m, trapezoid_stroke(t - m.t_start_s, m.stroke, m.rate, m.accel))
    return Q


def sample(motions: list[Motion], start_q: np.ndarray, dt_s: float):
    """The trajectory every ``dt_s``: (t (n,), Q (n, nq)); the last sample is at the end.
    Dense (memory grows with the time simulated, waits included): the simulation uses
    :func:`knots`. Raises InputError when the run would take more than :data:`MAX_SAMPLES`
    samples."""
    total, n = _n_samples(motions, dt_s)
    if n > MAX_SAMPLES:
        raise _too_long(motions, total, n, dt_s, "samples")
    t = np.minimum(np.arange(n) * dt_s, total)
    return t, _positions(motions, start_q, t)


def moving_span(m: Motion) -> float:
    """How long motion ``m`` actually moves (s): its trapezoid; a lever held longer than that
    (a duration operation stopped at a limit) holds the part still for the rest."""
    if m.part == WAIT or m.stroke == 0.0:
        return 0.0
    return min(float(trapezoid_time(m.stroke, m.rate, m.accel)), m.duration_s)


def knots(motions: list[Motion], start_q: np.ndarray, dt_s: float, breaks=()):
    """The samples of :func:`sample` without the inside of the stretches where the robot
    stands still: (k (m,) int sample indices, t (m,) s, Q (m, nq)), rows k[i] of the dense
    trajectory. Kept: every sample within one sample of a motion (any row where a position
    changes, and its neighbours), the first two and the last two samples, and those within
    two samples of each time in ``breaks`` (s; e.g. where another world starts). So each
    still stretch keeps its first two and its last two samples, and the dense trajectory is
    the rows linearly interpolated in t (a dropped sample equals its neighbours), central
    differences (``np.gradient(Q, t)``) included. Memory and work scale with the time moved,
    not the time simulated. Raises InputError when more than :data:`MAX_SAMPLES` rows would
    be kept."""
    total, n = _n_samples(motions, dt_s)
    if not total <= MAX_RUN_S:
        raise InputError(
            f"the operations take {total:.6g} s: more than the {MAX_RUN_S:g} s a run may last; "
            f"{_longest(motions)}"
        )
    n = int(n)
    spans = [(0, 1), (n - 2, n - 1)]
    for m in motions:
        move = moving_span(m)
        if move > 0.0:
            a = math.floor(m.t_start_s / dt_s) - 2
            b = math.ceil((m.t_start_s + move) / dt_s) + 2
            spans.append((a, b))
    for tb in breaks:
        if math.isfinite(tb):
            spans.append((math.floor(tb / dt_s) - 2, math.ceil(tb / dt_s) + 2))
    merged: list[list[int]] = []
    for a, b in sorted((max(a, 0), min(b, n - 1)) for a, b in spans):
        if a > b:
            continue
        if merged and a <= merged[-1][1] + 1:
            merged[-1][1] = max(merged[-1][1], b)
        else:
            merged.append([a, b])
    rows = sum(b - a + 1 for a, b in merged)
    if rows > MAX_SAMPLES:
        raise _too_long(motions, total, rows, dt_s, "samples of motion")
    k = np.concatenate([np.arange(a, b + 1) for a, b in merged])
    t = np.minimum(k * dt_s, total)
    return k, t, _positions(motions, start_q, t)


def expand(k: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """The dense rows (k[-1] + 1, nq) of :func:`knots`' rows (each dropped sample repeats the
    kept row before it). For tests and small runs: its memory grows with the time."""
    reps = np.diff(np.r_[k, k[-1] + 1])
    return np.repeat(Q, reps, axis=0)


def moving_parts(robot, Q: np.ndarray, tol: float = 1e-12) -> list[set[str]]:
    """For each step of Q (n, nq) -> (n - 1) sets of the console parts whose positions moved
    (a position moved by both parts of a pair, e.g. arm0_qy, names the pair's first part)."""
    owner = {}
    for part in robot.parts.values():
        for name, _ in part.positions:
            owner.setdefault(robot.index(name), part.name)
    dQ = np.abs(np.diff(Q, axis=0)) > tol
    return [{owner[i] for i in np.flatnonzero(row)} for row in dQ]
