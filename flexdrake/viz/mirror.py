"""A live mirror of the real robot: joint states as JSON lines over UDP, shown in Meshcat.

Datagram schema (one JSON object per datagram, UTF-8; several may be sent as lines of one
datagram)::

    {"t": 12.34, "q": {"swing1": 0.1, "arm0_qx": 0.02, ...}}

* ``t``: the robot's time stamp, s (optional: the receipt time since the start is used);
* ``q``: Drake position names (``flexdrake model info``) -> value, SI (rad, m). Positions
  not named keep their last value (at first the spec's defaults).

A bad datagram (not JSON, not an object, no ``q``, an unknown name, a non-number, NaN or
inf) is counted by reason and skipped, never a crash. Each good state is checked with the
World (yellow within the margin, red at a clearance bound <= 0) and a warning is logged when
the clearance falls below the margin. A state beyond the joint limits is ``invalid``: counted
(``invalid``, the session's status), recorded with ``valid`` 0, drawn at the nearest posture
within the limits with the whole robot red, and given no clearance (the posture the robot
reported is not one it can take). When states arrive faster than they are drawn, every
state is recorded and the latest one is drawn.
"""

from __future__ import annotations

import json
import logging
import math
import socket
import time
from dataclasses import dataclass, field

import numpy as np

from flexdrake.errors import InputError
from flexdrake.results import Result, Status, worst

log = logging.getLogger("flexdrake.mirror")

BAD_REASONS = ("not_json", "not_object", "no_q", "unknown_name", "not_number", "non_finite")


class BadDatagram(ValueError):
    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT`` -> (host, port); InputError otherwise."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not (0 <= int(port) <= 65535):
        raise InputError(f"--listen {text!r}: expected HOST:PORT, e.g. 127.0.0.1:9870")
    return host, int(port)


def parse_state(line: bytes | str, index: dict[str, int]) -> tuple[float | None, dict]:
    """(t or None, {position index: value}) of one JSON line; :class:`BadDatagram` naming
    the reason otherwise."""
    try:
        obj = json.loads(line)
    except (UnicodeDecodeError, json.JSONDecodeError, ValueError) as exc:
        raise BadDatagram("not_json", str(exc)[:80]) from None
    if not isinstance(obj, dict):
        raise BadDatagram("not_object", type(obj).__name__)
    q = obj.get("q")
    if not isinstance(q, dict) or not q:
        raise BadDatagram("no_q", "expected a non-empty object q: {name: value}")
    values = {}
    for name, v in q.items():
        if name not in index:
            raise BadDatagram("unknown_name", str(name)[:40])
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise BadDatagram("not_number", f"{name} = {str(v)[:20]}")
        if not math.isfinite(v):
            raise BadDatagram("non_finite", f"{name} = {v}")
        values[index[name]] = float(v)
    t = obj.get("t")
    if t is not None and (isinstance(t, bool) or not isinstance(t, int | float)):
        raise BadDatagram("not_number", f"t = {str(t)[:20]}")
    if t is not None and not math.isfinite(t):
        raise BadDatagram("non_finite", f"t = {t}")
    return (None if t is None else float(t)), values


@dataclass
class MirrorResult(Result):
    """A mirror session: datagrams and states received, drawn, rejected (by reason), the
    latency from receipt to the end of the Meshcat update (ms), clearance warnings."""

    status: Status
    reason: str
    datagrams: int = 0
    states: int = 0
    drawn: int = 0
    bad: dict = field(default_factory=dict)
    latency_median_ms: float | None = None
    latency_p95_ms: float | None = None
    latency_max_ms: float | None = None
    min_clearance_m: float | None = None
    t_min_clearance_s: float | None = None
    warnings: int = 0
    invalid: int = 0
    first_invalid: str = ""
    recorded: str = ""
    duration_s: float = 0.0
    latencies_ms: list = field(default_factory=list, metadata={"json": False})


class Mirror:
    """Receives states, checks and draws them (:class:`flexdrake.viz.live.LiveScene`)."""

    def __init__(self, live, record: bool = False):
        self.live = live
        self.robot = live.robot
        self.index = {n: i for i, n in enumerate(self.robot.position_names)}
        self.q = self.robot.q_default()
        self.record = record
        self.rows: list[np.ndarray] = []
        self.datagrams = self.states = self.drawn = self.warnings = 0
        self.bad = dict.fromkeys(BAD_REASONS, 0)
        self.latencies: list[float] = []
        self.min_c, self.t_min = math.inf, None
        self._below = False
        self.invalid = 0  # states beyond the joint limits
        self.first_invalid = ""
        self._valid = True  # the latest state
        self._start = time.monotonic()

    def receive(self, data: bytes, t_recv: float) -> bool:
        """Take one datagram (received at ``t_recv``, time.perf_counter()); True when it
        held at least one good state. Nothing is drawn here (see :meth:`draw`)."""
        self.datagrams += 1
        good = False
        for line in bytes(data).splitlines() or [b""]:
            if not line.strip() and len(data):
                continue
            try:
                t, values = parse_state(line, self.index)
            except BadDatagram as exc:
                self.bad[exc.reason] += 1
                log.debug("bad datagram: %s", exc)
                continue
            for i, v in values.items():
                self.q[i] = v
            self.t = t if t is not None else time.monotonic() - self._start
            self.states += 1
            good = True
            problems = self.robot.limit_problems(self.q)
            self._valid = not problems
            if problems:
                self.invalid += 1
                if not self.first_invalid:
                    self.first_invalid = f"t = {self.t:.2f} s: {'; '.join(problems[:3])}"
            if self.record:
                self.rows.append(np.r_[self.t, self.q, float(self._valid)])
        return good

    def draw(self, t_recv: float) -> None:
        """Check and draw the latest state; the latency is measured from ``t_recv``. A state
        beyond the limits is drawn at the nearest posture within them, all red, and given
        no clearance."""
        if not self._valid:
            r = self.robot
            self.live.update(np.clip(self.q, r.q_lower, r.q_upper), self.t)
            live = self.live
            for b in live.names:  # the whole robot red: this posture is invalid
                live.meshcat.SetProperty(f"/robot/{b}/yellow", "visible", False)
                live.meshcat.SetProperty(f"/robot/{b}/red", "visible", True)
            live._shown = dict.fromkeys(live.names, "red")  # the next update clears them
            self.latencies.append((time.perf_counter() - t_recv) * 1e3)
            self.drawn += 1
            return
        st = self.live.update(self.q, self.t)
        self.latencies.append((time.perf_counter() - t_recv) * 1e3)
        self.drawn += 1
        c = st.min_clearance_m
        if c < self.min_c:
            self.min_c, self.t_min = c, self.t
        below = c < self.world_margin
        if below and not self._below:
            self.warnings += 1
            parts = sorted(st.yellow | st.red)
            log.warning(
                "t = %.2f s: clearance %.1f mm below the %.0f mm margin (%s)",
                self.t, c * 1e3, self.world_margin * 1e3, ", ".join(parts) or "?",
            )  # fmt: skip
        self._below = below

    @property
    def world_margin(self) -> float:
        return self.live.world.margin_m

    def trajectory_csv(self) -> str:
        """The received states: header ``t`` + position names + ``valid``, one row per state
        (the trajectory CSV of plans and manual runs, with the validity column)."""
        from flexdrake.planning.result import trajectory_csv

        names = [*self.robot.position_names, "valid"]
        rows = np.array(self.rows, float) if self.rows else np.zeros((0, len(names) + 1))
        return trajectory_csv(rows[:, 0], rows[:, 1:], names)

    def result(self, record_path: str = "") -> MirrorResult:
        lat = np.array(self.latencies)
        stats = {}
        if len(lat):
            stats = dict(
                latency_median_ms=float(np.median(lat)),
                latency_p95_ms=float(np.percentile(lat, 95)),
                latency_max_ms=float(lat.max()),
            )
        n_bad = sum(self.bad.values())
        reason = f"{n_bad} bad datagram line(s)" if n_bad else ""
        if self.warnings:
            reason = "; ".join(filter(None, [reason, f"{self.warnings} clearance warning(s)"]))
        if self.invalid:
            what = f"{self.invalid} state(s) beyond the joint limits (first {self.first_invalid})"
            reason = "; ".join(filter(None, [reason, what]))
        statuses = [Status.OK]
        statuses += [Status.COLLIDING] * bool(self.warnings) + [Status.INVALID] * bool(self.invalid)
        return MirrorResult(
            worst(statuses),
            reason,
            datagrams=self.datagrams,
            states=self.states,
            drawn=self.drawn,
            bad={k: v for k, v in self.bad.items() if v},
            min_clearance_m=self.min_c if math.isfinite(self.min_c) else None,
            t_min_clearance_s=self.t_min,
            warnings=self.warnings,
            invalid=self.invalid,
            first_invalid=self.first_invalid,
            recorded=record_path,
            duration_s=time.monotonic() - self._start,
            latencies_ms=list(self.latencies),
            **stats,
        )


def serve(mirror: Mirror, sock: socket.socket, duration_s: float = math.inf,
          max_states: int | None = None, idle_s: float = math.inf) -> None:  # fmt: skip
    """Receive on ``sock`` until ``duration_s`` passed, ``max_states`` states arrived or
    nothing arrived for ``idle_s``. Queued datagrams are all taken (and recorded) before the
    latest state is drawn."""
    end = time.monotonic() + duration_s
    last = time.monotonic()
    sock.settimeout(0.05)
    while time.monotonic() < end:
        if max_states is not None and mirror.states >= max_states:
            break
        try:
            data = sock.recv(65536)
        except TimeoutError:
            if time.monotonic() - last > idle_s:
                break
            continue
        t_recv = time.perf_counter()
        last = time.monotonic()
        good = mirror.receive(data, t_recv)
        sock.setblocking(False)
        try:  # drain what is queued: record it all, draw the latest
            while True:
                more = sock.recv(65536)
                t_recv = time.perf_counter()
                good = mirror.receive(more, t_recv) or good
        except (BlockingIOError, InterruptedError):
            pass
        finally:
            sock.settimeout(0.05)
        if good:
            mirror.draw(t_recv)


def open_socket(host: str, port: int) -> socket.socket:
    """A UDP socket bound to (host, port); InputError when it cannot be."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise InputError(f"--listen {host}:{port}: cannot bind ({exc.strerror})") from None
    return sock
