"""Teleoperation at the console's rates: :class:`TeleopSession` (headless, a step function fed
with lever commands) and :class:`TeleopApp` (Meshcat controls around it).

The console model is the manual simulation's (``flexdrake.manual``): a lever held moves its
part at the part's rate (the smallest rate and acceleration over the positions it drives),
with the acceleration ramps; released, the part brakes to rest; a part pushed to a limit
brakes so as to stop there, and its operation ends there (holding on moves nothing and, like
idle time, is not simulated); one part moves at a time (unless switched off); an operation
starts on a ``dt_s`` sample, ``switch_s`` after the previous one ends. The simulated time is
that model's time, whatever the operator's own pace (idle time is not counted).

The timing and the profiles are the console model's own functions
(:func:`flexdrake.manual.console.operation_start` and ``part_rate``; the trapezoid's
``trapezoid_time`` and ``trapezoid_stroke`` of :mod:`flexdrake.planning.timing`, the planner's
own), one definition for all. Each finished operation is recorded with its exact
stroke, in SI with round-trip digits, so that the operation file
(``part,amount,unit,duration_s,note``) replays through ``flexdrake manual`` to the same
trajectory (to the float): the stroke profile of a lever held and released is the
rest-to-rest trapezoid of that stroke (ramp up, cruise, ramp down), the one the console model
draws for an amount.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import InputError, SpecError
from flexdrake.manual.console import operation_start, part_rate
from flexdrake.manual.ops import CSV_HEADER
from flexdrake.planning.timing import trapezoid_stroke, trapezoid_time

LIMIT_TOL = 1e-12  # a part this close (rad or m) to a limit is at it: a push there does nothing


@dataclass
class TeleopConfig:
    """Settings of a teleop session (SI).

    one_part_at_a_time : the console rule (off: several levers move their parts together;
        such a session cannot be recorded as a replayable operation file)
    switch_s, dt_s : the console model's switching time and sample period (as
        ``flexdrake.manual.ConsoleConfig``)
    rate_hz : Meshcat update rate of the app
    """

    one_part_at_a_time: bool = True
    switch_s: float = 1.0
    dt_s: float = 0.01
    rate_hz: float = 30.0

    def validate(self) -> None:
        if not (math.isfinite(self.switch_s) and self.switch_s >= 0):
            raise SpecError(f"TeleopConfig.switch_s = {self.switch_s!r}: expected >= 0 s")
        if not (math.isfinite(self.dt_s) and 0 < self.dt_s <= 1):
            raise SpecError(f"TeleopConfig.dt_s = {self.dt_s!r}: expected 0 < dt_s <= 1 s")
        if not (math.isfinite(self.rate_hz) and 1 <= self.rate_hz <= 1000):
            raise SpecError(f"TeleopConfig.rate_hz = {self.rate_hz!r}: expected 1..1000 Hz")


def _stroke(tau: float, D: float, rate: float, accel: float) -> float:
    """Stroke (>= 0) travelled tau s into the console's rest-to-rest trapezoid of length D >= 0
    (:func:`flexdrake.planning.timing.trapezoid_stroke`, the function the replay draws with)."""
    return float(trapezoid_stroke(tau, D, rate, accel)[0])


@dataclass
class Lever:
    """One operation in progress: ``part`` pushed in ``direction`` (+1 / -1)."""

    part: str
    direction: int
    t_start: float
    q0: np.ndarray
    idx: np.ndarray
    signs: np.ndarray
    kind: str
    rate: float
    accel: float
    d_max: float  # the stroke left before a limit (inf: none)
    heading: float = 0.0
    tau: float = 0.0
    D: float | None = None  # the stroke, fixed at release (None while held)

    def stroke(self, tau: float) -> float:
        """Stroke (>= 0) at tau s after the start."""
        if self.D is not None:
            return _stroke(tau, self.D, self.rate, self.accel)
        if math.isfinite(self.d_max):
            return _stroke(tau, self.d_max, self.rate, self.accel)
        r, a = self.rate, self.accel
        return 0.5 * a * tau * tau if tau < r / a else r * r / (2 * a) + r * (tau - r / a)

    def release(self) -> None:
        """Let go at the current tau: the part brakes to rest (or to its limit)."""
        if self.D is not None:
            return
        r, a, tau = self.rate, self.accel, self.tau
        s = 0.5 * a * tau * tau if tau < r / a else r * r / (2 * a) + r * (tau - r / a)
        D = s + min(a * tau, r) ** 2 / (2 * a)
        self.D = min(D, self.d_max)

    @property
    def duration(self) -> float:
        """The operation's length once released; while held, the time at which the part
        reaches its limit (inf: no limit ahead)."""
        D = self.D if self.D is not None else self.d_max
        return float(trapezoid_time(D, self.rate, self.accel)) if math.isfinite(D) else math.inf

    def advance(self, dt: float) -> bool:
        """dt s on; True when the operation is over: released and at rest, or held until its
        part stopped at the limit (the operation ends there; the rest of the push moves
        nothing and, like idle time, is not simulated)."""
        self.tau = min(self.tau + dt, self.duration)
        if self.tau < self.duration:
            return False
        if self.D is None:
            self.D = self.d_max  # at the limit while held
        return True

    def q_at(self, tau: float) -> np.ndarray:
        s = self.direction * self.stroke(tau)
        q = self.q0.copy()
        if self.kind == "heading":
            ix, iy = self.idx
            q[ix] += math.cos(self.heading) * s
            q[iy] += math.sin(self.heading) * s
        else:
            q[self.idx] += self.signs * s
        return q


@dataclass
class Operation:
    """A finished operation: part, signed stroke (SI), start and duration (s)."""

    part: str
    amount: float
    unit: str
    t_start_s: float
    duration_s: float


@dataclass
class StepResult:
    """After a step: q (nq,), the simulated time (s), the parts moving, commands ignored."""

    q: np.ndarray
    t: float
    moving: list = field(default_factory=list)
    ignored: list = field(default_factory=list)
    finished: list = field(default_factory=list)


class TeleopSession:
    """The console, headless: call :meth:`step` with the levers held and a wall-clock dt.

    robot : :class:`flexdrake.robot.Robot`; start_q : (nq,) the start posture
    """

    def __init__(self, robot, start_q, config: TeleopConfig | None = None):
        self.config = config or TeleopConfig()
        self.config.validate()
        self.robot = robot
        self.q = robot.check_q(start_q, "start_q").copy()
        problems = robot.limit_problems(self.q)
        if problems:
            raise InputError(f"teleop: start posture outside the limits: {'; '.join(problems)}")
        self.start_q = self.q.copy()
        self.t = 0.0
        self.t_end_last: float | None = None
        self.levers: dict[str, Lever] = {}
        self.operations: list[Operation] = []
        self.samples: list[tuple[float, np.ndarray]] = [(0.0, self.q.copy())]

    # -- levers ----------------------------------------------------------------------------
    def _room(self, part, direction: int, q: np.ndarray) -> float:
        if part.kind == "heading":
            return math.inf
        idx = np.array([self.robot.index(n) for n, _ in part.positions], int)
        signs = np.array([s for _, s in part.positions], float)
        d = direction * signs
        room = np.where(d > 0, self.robot.q_upper[idx] - q[idx], q[idx] - self.robot.q_lower[idx])
        return float(np.maximum(room / np.abs(signs), 0.0).min())

    def _start(self, name: str, direction: int) -> Lever | None:
        part = self.robot.parts[name]
        d_max = self._room(part, direction, self.q)
        if d_max <= LIMIT_TOL:
            return None  # at the limit: the lever does nothing
        if self.levers:  # parts moving together (rule off): start now
            t0 = self.t
        else:  # the console model's rule: 0 for the first, else on a sample after switch_s
            t0 = operation_start(self.t_end_last, self.config.switch_s, self.config.dt_s)
        rate, accel = part_rate(self.robot, part)
        heading = float(self.q[self.robot.index("crawler_qz")]) if part.kind == "heading" else 0.0
        lever = Lever(
            name, direction, t0, self.q.copy(),
            np.array([self.robot.index(n) for n, _ in part.positions], int),
            np.array([s for _, s in part.positions], float),
            part.kind, rate, accel, d_max, heading,
        )  # fmt: skip
        self.t = t0
        return lever

    def step(self, commands: dict[str, int], dt: float) -> StepResult:
        """Advance by ``dt`` s of held levers. ``commands``: part -> +1 / -1 (held in that
        direction); parts not named are released. Returns a :class:`StepResult`."""
        if not (math.isfinite(dt) and dt >= 0):
            raise InputError(f"teleop: dt = {dt!r}: expected >= 0 s")
        cmd = {}
        for name, d in commands.items():
            if name not in self.robot.parts:
                raise InputError(f"teleop: unknown part {name!r}; parts: {list(self.robot.parts)}")
            if d:
                cmd[name] = 1 if d > 0 else -1
        ignored = []
        # levers let go (or turned the other way) brake now
        for name, lv in self.levers.items():
            if cmd.get(name) != lv.direction:
                lv.release()
        # new levers: one part at a time unless switched off; console order decides ties
        busy = bool(self.levers)
        for name in self.robot.parts:
            if name not in cmd or name in self.levers:
                continue
            if self.config.one_part_at_a_time and (busy or self.levers):
                ignored.append(name)
                continue
            lv = self._start(name, cmd[name])
            if lv is not None:
                self.levers[name] = lv
        # advance
        finished = []
        moving = list(self.levers)
        if self.levers:
            q = self.q.copy()
            ends = []
            for name, lv in list(self.levers.items()):
                done = lv.advance(dt)
                q_part = lv.q_at(lv.tau)
                q[lv.idx] = q_part[lv.idx]
                ends.append(lv.t_start + lv.tau)
                if done:
                    finished.append(self._finish(lv))
                    del self.levers[name]
            self.q = q
            self.t = max(ends)
            self.samples.append((self.t, self.q.copy()))
        return StepResult(self.q.copy(), self.t, moving, ignored, finished)

    def _finish(self, lv: Lever) -> Operation:
        unit = self.robot.parts[lv.part].unit
        op = Operation(lv.part, lv.direction * float(lv.D), unit, lv.t_start, lv.duration)
        self.operations.append(op)
        self.t_end_last = lv.t_start + lv.duration
        return op

    def stop(self) -> list[Operation]:
        """Release every lever and run the parts to rest; returns the finished operations."""
        out = []
        while self.levers:
            out += self.step({}, self.config.dt_s).finished
        return out

    # -- the record ------------------------------------------------------------------------
    def operations_csv(self) -> str:
        """The operation file (``part,amount,unit,duration_s,note``), lossless: each stroke in
        SI (rad or m) with the digits that give the float back exactly, so that the console
        model (:func:`flexdrake.manual.console.timeline`) times and draws it to the bit; the
        note gives the start time and, for angles, the stroke in degrees for a person."""
        if not self.config.one_part_at_a_time:
            raise InputError(
                "teleop: a session with several parts at once cannot be recorded as a "
                "replayable operation file (turn the one-part-at-a-time rule on)"
            )
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_HEADER)
        for op in self.operations:
            note = f"teleop t={op.t_start_s:.2f}s"
            if op.unit == "rad":
                note += f" ({math.degrees(op.amount):+.4f} deg)"
            w.writerow([op.part, repr(float(op.amount)), op.unit, "", note])
        return buf.getvalue()

    @property
    def duration_s(self) -> float:
        """Simulated duration so far (s): the console model's time, idle time excluded."""
        return self.t if self.levers else (self.t_end_last or 0.0)
