"""Optimal against manual for one activity: :func:`compare` -> :class:`Comparison`.

The activity is planned (``flexdrake.planning.plan``), the operator's sequence is derived from
the plan's goal postures (:func:`flexdrake.manual.derive.derive`), or read from an edited
operation file, and simulated on the console model in the same world
(:func:`flexdrake.manual.simulate`). Each operation belongs to the step named in its note
(``step NAME``, as :func:`derive` writes it); a step's manual time runs from the end of the
previous step's last operation to the end of its own (switching times included).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexdrake.compare.steps import step_times, task_worlds
from flexdrake.results import Result, Status, worst


@dataclass
class Comparison(Result):
    """optimal_s, manual_s : the activity's planned and manual durations (s);
    ratio : optimal / manual; manual_operations : operations of the manual sequence;
    steps : per step {name, kind, optimal_s, lower_bound_s, manual_s, ratio, operations,
    first_contact_s, tcp_error_m}; contacts, min_clearance_m, t_s, first_contact_s : of the
    manual run; flow : peak pump flows (l/min) of both and the pump's."""

    status: Status
    reason: str
    optimal_s: float = 0.0
    manual_s: float = 0.0
    ratio: float | None = None
    manual_operations: int = 0
    steps: list = field(default_factory=list)
    first_contact_s: float | None = None
    contacts: list = field(default_factory=list)
    min_clearance_m: float | None = None
    t_s: float | None = None
    optimal_min_clearance_m: float | None = None
    flow: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)
    plan_status: str = ""
    manual_status: str = ""
    manual_missed: list = field(default_factory=list)
    derive_status: str = ""
    wall_time_s: dict = field(default_factory=dict)
    plan: object = field(default=None, metadata={"json": False})
    run: object = field(default=None, metadata={"json": False})
    derivation: object = field(default=None, metadata={"json": False})
    operations: list = field(default_factory=list, metadata={"json": False})
    flow_series: dict = field(default_factory=dict, metadata={"json": False})
    robot: object = field(default=None, metadata={"json": False})

    def table(self) -> str:
        """A text table: optimal against manual, per step and in total."""
        rows = [("step", "kind", "optimal s", "manual s", "ratio", "ops", "contact s")]
        for s in self.steps:
            r = s["ratio"]
            c = s["first_contact_s"]
            rows.append(
                (
                    s["name"],
                    s["kind"],
                    f"{s['optimal_s']:.1f}",
                    f"{s['manual_s']:.1f}",
                    "-" if r is None else f"{r:.2f}",
                    str(s["operations"]),
                    "-" if c is None else f"{c:.1f}",
                )
            )
        rows.append(
            (
                "total",
                "",
                f"{self.optimal_s:.1f}",
                f"{self.manual_s:.1f}",
                "-" if self.ratio is None else f"{self.ratio:.2f}",
                str(self.manual_operations),
                "-" if self.first_contact_s is None else f"{self.first_contact_s:.1f}",
            )
        )
        w = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = ["  ".join(c.rjust(w[i]) if i > 1 else c.ljust(w[i]) for i, c in enumerate(r))
                 for r in rows]  # fmt: skip
        lines.insert(1, "  ".join("-" * x for x in w))
        lines.insert(len(lines) - 1, "  ".join("-" * x for x in w))
        return "\n".join(lines)

    def csv(self) -> str:
        """compare.csv: one row per step and a total row."""
        out = ["step,kind,optimal_s,manual_s,ratio,operations,first_contact_s"]

        def f(v):
            return "" if v is None else f"{v:.6g}"

        for s in self.steps:
            out.append(
                f"{s['name']},{s['kind']},{f(s['optimal_s'])},{f(s['manual_s'])},"
                f"{f(s['ratio'])},{s['operations']},{f(s['first_contact_s'])}"
            )
        out.append(
            f"total,,{f(self.optimal_s)},{f(self.manual_s)},{f(self.ratio)},"
            f"{self.manual_operations},{f(self.first_contact_s)}"
        )
        return "\n".join(out) + "\n"


def flow_series(flow_model, t: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """Pump flow (l/min) along a sampled trajectory (velocities by central differences)."""
    if len(t) < 2:
        return np.zeros(len(t))
    V = np.gradient(Q, t, axis=0)
    return np.asarray(flow_model.flow_l_min(Q, V), float)


def _held_worlds(activity, world, operations, names, planner_config, start_q):
    """For the manual run: from the end of each ``grip`` step with ``hold`` to the end of the
    next ``grip`` without it, the world with the held object (grasped at the manual posture
    at that moment), as the planner does for the plan. None when nothing is held."""
    steps = {s.name: s for s in getattr(activity, "steps", [])}
    grips = [n for n in names if steps.get(n) is not None and steps[n].kind == "grip"]
    if not any(steps[n].hold is not None for n in grips):
        return None

    def spans(motions):
        from types import SimpleNamespace

        from flexdrake.manual.console import knots
        from flexdrake.planning.plan import Planner, PlannerConfig

        planner = Planner(activity, world, planner_config or PlannerConfig())
        total = max((m.t_end_s for m in motions), default=0.0)
        times = step_times(SimpleNamespace(motions=motions, duration_s=total), operations, names)
        _, t, Q = knots(motions, start_q, 0.01)  # a dropped sample equals the next row
        out, current = [], None
        for n in grips:
            end = times[n][1]
            if current is not None:
                out.append((current[0], end, current[1]))
                current = None
            if steps[n].hold is not None:
                k = min(int(np.searchsorted(t, end - 1e-9)), len(t) - 1)
                held = planner.held_object(steps[n], Q[k])
                current = (end + 1e-6, planner.world_for(held))
        if current is not None:
            out.append((current[0], total, current[1]))
        return out

    return spans


def compare(
    activity,
    *,
    world=None,
    plan=None,
    operations=None,
    console=None,
    derive_config=None,
    planner_config=None,
) -> Comparison:
    """Plan ``activity`` (a :class:`flexdrake.planning.Activity`; or use ``plan``), derive
    the manual sequence (or use ``operations``, e.g. an edited ``manual_ops.csv``), simulate
    it on the console model (``console``: :class:`flexdrake.manual.ConsoleConfig`) and set
    the two side by side."""
    import time

    from flexdrake import planning
    from flexdrake.manual import simulate
    from flexdrake.manual.derive import derive, goals_from_plan

    wall = {}
    if world is None:
        _, _, world = planning.load_world(activity)
    robot = world.robot
    t0 = time.perf_counter()
    if plan is None:
        plan = planning.plan(activity, world, planner_config)
    wall["plan_s"] = time.perf_counter() - t0
    start_q = np.asarray(plan.trajectory.q[0], float)
    goals = goals_from_plan(plan)
    t0 = time.perf_counter()
    derivation = None
    if operations is None:
        derivation = derive(world, start_q, goals, derive_config)
        operations = derivation.operations
    wall["derive_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    names = [g.name for g in goals]
    held = _held_worlds(activity, world, operations, names, planner_config, start_q)

    held = task_worlds(held, activity, world, plan, operations, names, planner_config)
    run = simulate(operations, world, start_q, console, worlds=held)
    wall["simulate_s"] = time.perf_counter() - t0
    times = step_times(run, operations, names)
    by_name = {s.name: s for s in plan.steps}
    dsteps = {s["name"]: s for s in derivation.steps} if derivation else {}
    steps = []
    for g in goals:
        ps = by_name[g.name]
        a, b, n = times[g.name]
        touch = [
            c["first_touch_s"]
            for c in run.contacts
            if c["first_touch_s"] is not None and a - 1e-9 <= c["first_touch_s"] <= b + 1e-9
        ]
        steps.append(
            {
                "name": g.name,
                "kind": g.kind,
                "optimal_s": float(ps.duration_s),
                "lower_bound_s": float(ps.lower_bound_s),
                "manual_s": b - a,
                "manual_start_s": a,
                "manual_end_s": b,
                "ratio": float(ps.duration_s) / (b - a) if b - a > 1e-9 else None,
                "operations": n,
                "first_contact_s": min(touch) if touch else None,
                "tcp_error_m": dsteps.get(g.name, {}).get("tcp_error_m"),
                "order": dsteps.get(g.name, {}).get("order"),
            }
        )
    from flexdrake.robot.hydraulics import FlowModel

    hyd = activity.hydraulics_of(robot)
    fm = FlowModel(robot, hyd)
    f_opt = flow_series(fm, plan.trajectory.t, plan.trajectory.q)
    f_man = flow_series(fm, run.t, run.Q)
    pump = float(hyd.pump_flow_l_min)
    warnings = list(run.warnings) + (list(derivation.warnings) if derivation else [])
    if len(f_man) and f_man.max() > pump * 1.001:
        warnings.append(
            f"the manual run's flow peaks at {f_man.max():.1f} l/min, above the pump's "
            f"{pump:.1f} l/min (the console model moves each part at its rate)"
        )
    statuses = [plan.status, run.status] + ([derivation.status] if derivation else [])
    missed = []
    if derivation is None and Status(plan.status).ok:  # given operations: do they do the
        # activity's steps? (a plan that is not ok has no goals past its failure to check)
        from flexdrake.compare.targets import missed_steps

        missed = missed_steps(activity, robot, run, times, plan)
        statuses.append(Status.INFEASIBLE if missed else Status.OK)
    status = worst(statuses)
    reasons = []
    if not Status(plan.status).ok:
        reasons.append(f"plan: {plan.reason}")
    if derivation is not None and not derivation.ok:
        reasons.append(f"derive: {derivation.reason}")
    if not run.ok:
        reasons.append(f"manual: {run.reason}")
    if missed:
        name, kind, why = missed[0]
        more = f" ({len(missed) - 1} more step(s) missed)" if len(missed) > 1 else ""
        reasons.append(f"manual: step {name!r} ({kind}) not done: {why}{more}")
    optimal_s = float(plan.duration_s)
    manual_s = float(run.duration_s)
    opt_clear = plan.min_clearance_m if math.isfinite(plan.min_clearance_m) else None
    return Comparison(
        status=status,
        reason="; ".join(reasons),
        optimal_s=optimal_s,
        manual_s=manual_s,
        ratio=optimal_s / manual_s if manual_s > 0 and not missed else None,
        manual_operations=len(operations),
        steps=steps,
        first_contact_s=run.first_contact_s,
        contacts=run.contacts,
        min_clearance_m=run.min_clearance_m,
        t_s=run.t_s,
        optimal_min_clearance_m=opt_clear,
        flow={
            "pump_flow_l_min": pump,
            "optimal_peak_l_min": float(f_opt.max()) if len(f_opt) else 0.0,
            "manual_peak_l_min": float(f_man.max()) if len(f_man) else 0.0,
        },
        warnings=warnings,
        plan_status=Status(plan.status).value,
        manual_status=Status.INFEASIBLE.value if missed else Status(run.status).value,
        manual_missed=[{"step": n, "kind": k, "reason": w} for n, k, w in missed],
        derive_status=Status(derivation.status).value if derivation else "given",
        wall_time_s=wall,
        plan=plan,
        run=run,
        derivation=derivation,
        operations=list(operations),
        flow_series={"optimal": (plan.trajectory.t, f_opt), "manual": (run.t, f_man)},
        robot=robot,
    )
