"""The teleop console in Meshcat: one lever per console part (a slider at -1 / 0 / +1 with a
key for each direction), a stop button (Space), the one-part-at-a-time switch, and the
interactive IK mode (sliders move the curve's control points; the arm follows through
``flexdrake.ik.follow``). Every update is checked against the room (yellow within the margin,
red at a clearance bound <= 0); time and minimum clearance are shown as read-only fields.
"""

from __future__ import annotations

import math
import time

import numpy as np

from flexdrake.viz.live import LiveScene
from flexdrake.viz.scene import set_marker
from flexdrake.viz.teleop import TeleopSession

#: part -> (key for -1, key for +1): the lever moves one step per key press.
KEYS = {
    "crawler_forward": ("KeyS", "KeyW"),
    "crawler_turn": ("KeyD", "KeyA"),
    "turn1": ("KeyE", "KeyQ"),
    "swing1": ("KeyF", "KeyR"),
    "swing2": ("KeyG", "KeyT"),
    "bend_up": ("KeyH", "KeyY"),
    "bend_down": ("KeyN", "KeyB"),
    "bend_left": ("KeyJ", "KeyU"),
    "bend_right": ("KeyM", "KeyV"),
    "swing3": ("KeyK", "KeyI"),
    "suspension": ("KeyL", "KeyO"),
    "turn2": ("KeyX", "KeyZ"),
    "grip": ("KeyP", "KeyC"),
}
STOP = "stop levers (Space)"
RULE = "one part at a time: toggle"


def lever_name(part: str) -> str:
    return f"lever {part}"


class TeleopApp:
    """Meshcat controls around a :class:`TeleopSession` and a :class:`LiveScene`."""

    def __init__(self, meshcat, world, session: TeleopSession, environment=None,
                 ik_mode: bool = False, recording: bool = False):  # fmt: skip
        self.meshcat = meshcat
        self.session = session
        self.robot = world.robot
        self.live = LiveScene(meshcat, world, environment)
        self.recording = recording
        self.ik_mode = ik_mode
        for part in self.robot.parts:
            dec, inc = KEYS.get(part, ("", ""))
            meshcat.AddSlider(lever_name(part), -1.0, 1.0, 1.0, 0.0, dec, inc)
        meshcat.AddButton(STOP, "Space")
        meshcat.AddButton(RULE)
        self._clicks = {STOP: 0, RULE: 0}
        self.state = self.live.update(session.q, session.t)
        self.update_times: list[float] = []
        self.messages: list[str] = []
        if ik_mode:
            self._setup_ik()

    # -- the console -----------------------------------------------------------------------
    def commands(self) -> dict[str, int]:
        """part -> +1 / -1 of the levers pushed (slider beyond +-0.5)."""
        out = {}
        for part in self.robot.parts:
            v = self.meshcat.GetSliderValue(lever_name(part))
            if abs(v) > 0.5:
                out[part] = 1 if v > 0 else -1
        return out

    def _buttons(self) -> tuple[bool, bool]:
        stop = self.meshcat.GetButtonClicks(STOP) > self._clicks[STOP]
        rule = self.meshcat.GetButtonClicks(RULE) > self._clicks[RULE]
        self._clicks = {b: self.meshcat.GetButtonClicks(b) for b in (STOP, RULE)}
        return stop, rule

    def note(self, msg: str) -> None:
        self.messages.append(msg)

    def tick(self, dt: float, commands: dict | None = None):
        """One update: read the controls (or use ``commands``), step the console by ``dt`` s
        of wall time, check and draw. Returns the LiveState."""
        t0 = time.perf_counter()
        stop, rule = self._buttons()
        if rule:
            if self.recording:
                self.note("the one-part-at-a-time rule stays on while recording")
            else:
                cfg = self.session.config
                cfg.one_part_at_a_time = not cfg.one_part_at_a_time
                self.note(f"one part at a time: {'on' if cfg.one_part_at_a_time else 'off'}")
        if stop:
            for part in self.robot.parts:
                self.meshcat.SetSliderValue(lever_name(part), 0.0)
        if self.ik_mode:
            q = self._ik_tick()
            self.state = self.live.update(q, self.session.t)
        else:
            cmd = {} if stop else (self.commands() if commands is None else commands)
            res = self.session.step(cmd, dt)
            self.state = self.live.update(res.q, res.t)
        self.update_times.append(time.perf_counter() - t0)
        return self.state

    def run(self, duration_s: float = math.inf, should_stop=None) -> None:
        """The loop at ``session.config.rate_hz`` (wall clock) until ``duration_s`` passed or
        ``should_stop()`` is true; Ctrl-C ends it too."""
        period = 1.0 / self.session.config.rate_hz
        end = time.monotonic() + duration_s
        last = time.monotonic()
        try:
            while time.monotonic() < end and not (should_stop and should_stop()):
                now = time.monotonic()
                self.tick(now - last)
                last = now
                rest = period - (time.monotonic() - now)
                if rest > 0:
                    time.sleep(rest)
        except KeyboardInterrupt:
            pass
        self.session.stop()

    def rate_hz(self) -> float:
        """Median update rate (Hz) that the updates alone allow (check + draw)."""
        if not self.update_times:
            return math.nan
        return 1.0 / float(np.median(self.update_times))

    # -- interactive IK ----------------------------------------------------------------------
    def _setup_ik(self) -> None:
        from flexdrake.ik.chain import arm_chain
        from flexdrake.ik.spline import fit_curve

        chain = arm_chain(self.robot)
        curve, _ = fit_curve(chain, self.session.q, 4, 3)
        self._cp0 = np.array(curve.control_points, float)
        self._offsets = np.zeros_like(self._cp0)
        self._ik_q = self.session.q.copy()
        for i in range(1, len(self._cp0)):
            for axis in "xyz":
                self.meshcat.AddSlider(f"cp{i} {axis} [m]", -1.5, 1.5, 0.01, 0.0)
            set_marker(self.meshcat, f"/ik/cp{i}", self._cp0[i], 0.04, (0.2, 0.6, 1.0, 1.0))

    def _ik_tick(self) -> np.ndarray:
        from flexdrake import ik

        off = np.zeros_like(self._cp0)
        for i in range(1, len(self._cp0)):
            for a, axis in enumerate("xyz"):
                off[i, a] = self.meshcat.GetSliderValue(f"cp{i} {axis} [m]")
        if not np.array_equal(off, self._offsets):
            self._offsets = off
            P = self._cp0 + off
            for i in range(1, len(P)):
                set_marker(self.meshcat, f"/ik/cp{i}", P[i], 0.04, (0.2, 0.6, 1.0, 1.0))
            res = ik.follow(self.robot, P, q_seed=self._ik_q)
            if res.success or np.isfinite(res.q_vector).all():
                self._ik_q = np.asarray(res.q_vector, float)
            if not res.success:
                self.note(f"ik.follow: {res.status}: {res.reason}")
        return self._ik_q
