"""The plan's results: :class:`PlanStep`, :class:`Plan`, :class:`Trajectory`, and the files
``plan.json`` and ``trajectory.csv``.

plan.json::

    {status, reason, duration_s, planning_time_s,
     min_clearance_m, t_s, parts,                      # exact, with the time and the parts
     hydraulics: {pump_flow_l_min, peak_flow_l_min, time_at_limit_s},
     steps: [{status, reason, name, kind, t_start_s, t_end_s, duration_s, lower_bound_s,
              min_clearance_m, planner, refined}, ...]}

trajectory.csv: a header ``t`` then Drake's position names (grip included), one row every
0.01 s.
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.results import Result, Status


@dataclass
class PlanStep(Result):
    """One step of a plan (times in s from the plan's start, clearance exact in m)."""

    status: Status
    reason: str
    name: str = ""
    kind: str = ""
    t_start_s: float = 0.0
    t_end_s: float = 0.0
    duration_s: float = 0.0
    lower_bound_s: float = 0.0
    min_clearance_m: float = math.inf
    planner: str = ""
    refined: bool = False
    planning_time_s: float = 0.0  # wall time to plan and re-check this step
    # turn / cut: mode, deviations (mm, deg), cut length, feed held, regrips, ... (task.py)
    task: dict = field(default_factory=dict)
    # min_clearance_m is the true minimum of what was measured exactly; where the self
    # distance was not measured (nothing within the query's horizon) it is at least this
    # bound (m; null: measured at every verified sample)
    self_clearance_bound_m: float | None = None
    env_clearance_m: float = math.inf  # the room part of min_clearance_m (exact, sampled)
    self_clearance_m: float = math.inf  # the self part where measured (inf: never measured)
    refine_reason: str = ""  # why KTO did not replace the path (empty: refined, or straight)
    # how a detour was timed: rest (at every corner), blend (toppra over the whole path),
    # kto (the refined curve); empty for the other steps
    timing: str = ""


@dataclass
class Trajectory:
    """t (n,) s; q (n, nq) SI; position_names (nq,): Drake's names, in q order."""

    t: np.ndarray
    q: np.ndarray
    position_names: list[str]

    def to_csv(self) -> str:
        return trajectory_csv(self.t, self.q, self.position_names)


def trajectory_csv(t: np.ndarray, Q: np.ndarray, names: list[str]) -> str:
    """THE trajectory CSV (plans, manual runs, mirror records): header ``t`` + ``names``, one
    row per sample: t (n,) s and Q (n, len(names)) SI, 9 significant digits. n = 0: the
    header alone."""
    buf = io.StringIO()
    buf.write(",".join(["t", *names]) + "\n")
    if len(t):
        np.savetxt(buf, np.column_stack([t, Q]), delimiter=",", fmt="%.9g")
    return buf.getvalue()


@dataclass
class Plan(Result):
    """A planned activity. ``trajectory`` is the whole plan sampled every 0.01 s (the steps
    before an infeasible one); ``steps`` one :class:`PlanStep` each (up to the one that
    failed)."""

    status: Status
    reason: str
    duration_s: float = 0.0
    planning_time_s: float = 0.0
    min_clearance_m: float = math.inf
    t_s: float = 0.0
    parts: list[str] = field(default_factory=list)
    hydraulics: dict = field(default_factory=dict)
    steps: list[PlanStep] = field(default_factory=list)
    trajectory: Trajectory | None = field(default=None, metadata={"json": False})
    info: dict = field(default_factory=dict, metadata={"json": False})
    activity: str = ""  # the activity file (flexdrake view reads the room from it)
    trajectory_csv: str = "trajectory.csv"  # beside plan.json
    warnings: list[str] = field(default_factory=list)  # the world's (e.g. a floating start)
    # how space no scanner saw was treated: "unsafe" (an obstacle), "free" (a conditional
    # answer, not a verdict), "none" (no scans with stations: CAD only)
    unknown_space: str = "none"

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def step(self, name: str) -> PlanStep:
        for s in self.steps:
            if s.name == name:
                return s
        raise KeyError(name)


def write_plan_files(plan: Plan, out_dir) -> dict:
    """Write plan.json and trajectory.csv to ``out_dir`` (each atomically); the replay
    (plan.html) is :func:`flexdrake.viz.results.write_plan_html`. Returns {name: path}."""
    from pathlib import Path

    from flexdrake.config import write_atomic

    out = Path(out_dir)
    paths = {"plan.json": out / "plan.json", "trajectory.csv": out / "trajectory.csv"}
    write_atomic(paths["plan.json"], plan.to_json())
    if plan.trajectory is not None:
        write_atomic(paths["trajectory.csv"], plan.trajectory.to_csv())
    return {k: str(v) for k, v in paths.items()}


def steps_table(plan: Plan) -> str:
    """A short text table of the steps."""
    rows = [("step", "kind", "status", "start s", "dur s", "bound s", "clear mm", "planner")]
    for s in plan.steps:
        cl = s.min_clearance_m
        rows.append(
            (
                s.name,
                s.kind,
                str(Status(s.status).value),
                f"{s.t_start_s:.1f}",
                f"{s.duration_s:.2f}",
                f"{s.lower_bound_s:.2f}",
                "-" if not math.isfinite(cl) else f"{cl * 1000:.0f}",
                s.planner + ("+kto" if s.refined else ""),
            )
        )
    w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w[i]) for i, c in enumerate(r)) for r in rows]
    lines.insert(1, "  ".join("-" * x for x in w))
    h = plan.hydraulics
    lines.append(
        f"{Status(plan.status).value}: {plan.duration_s:.1f} s planned in "
        f"{plan.planning_time_s:.1f} s; min clearance "
        + (f"{plan.min_clearance_m * 1000:.0f} mm" if math.isfinite(plan.min_clearance_m) else "-")
        + (f" ({' - '.join(plan.parts)} at t = {plan.t_s:.1f} s)" if plan.parts else "")
        + (
            f"; pump {h.get('pump_flow_l_min', 0):.0f} l/min, peak "
            f"{h.get('peak_flow_l_min', 0):.1f} l/min, "
            f"{h.get('time_at_limit_s', 0):.1f} s at the limit"
            if h
            else ""
        )
    )
    if plan.reason:
        lines.append(plan.reason)
    return "\n".join(lines)
