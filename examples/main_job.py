"""The main job (``make demo``): the example activity planned end to end, set beside the
manual way, and the dismantling schedule updated with the result.

By default (``--rows A60,A80,A100``) it plans the schedule's three robot rows: A60 (valve
isolation, ``activities/valve_isolation.yaml``: the hand wheel turned by a ``turn`` step), A80
(rubble removal, below) and A100 (small-bore pipe cutting, ``activities/pipe_cutting.yaml``:
a ``cut`` step with the disc cutter), compares each with the manual way and writes their
optimal durations into the schedule together (A80's files in ``results/``, the others' in
``results/A60/`` and ``results/A100/``); ``--rows A80`` plans the rubble removal alone;
``--config`` plans one activity.

1. ``examples/rubble_removal.yaml`` (drive to the rubble, reach above the 278 mm cone, descend,
   grasp, lift, carry, drop, home, drive back) in the virtual test field's laser scan: the scan
   is meshed, the world built (unknown space is not free), every step planned and re-checked
   -> ``results/plan.json``, ``trajectory.csv``, ``plan.html``;
2. the manual way for the same activity, one console part at a time, simulated and checked at
   every 0.01 s -> ``results/compare.json``, ``compare.csv``, ``manual_ops.csv``,
   ``manual_trajectory.csv``, the PNG figures and ``compare.html``;
3. ``examples/schedule.csv``: the planned rows (A60, A80, A100) take their optimal durations;
   the critical path is recomputed -> ``results/schedule.csv``, ``results/gantt.html``.

    .venv/bin/python examples/main_job.py [--rows A60,A80,A100] [--config ACTIVITY.yaml]
        [--schedule SCHED.csv] [--activity-id A80] [--out-dir results] [--seed N]

Exit code 0 when every row's plan is ok and the schedule is updated from them (the manual way's
verdict, e.g. a staircase that cannot keep a cut's tol_m, is the comparison's answer: printed
and in compare.json), 1 when a stage ran but its result is not ok (e.g. an infeasible step),
2 on bad input. With ``--config`` the comparison's verdict counts too.
"""

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _schedule_stage(args, compare_json: Path, rows: dict | None = None) -> int:
    """Update the schedule from {activity id: compare.json} (default: ``--activity-id`` from
    ``compare_json``) with the optimal durations; write schedule.csv and gantt.html beside
    ``compare_json``."""
    from flexdrake.schedule import gantt, update_from_results

    out = compare_json.parent
    rows = rows or {args.activity_id: compare_json}
    rep = update_from_results(
        args.schedule,
        {aid: f"{p}:optimal" for aid, p in rows.items()},
        out=out / "schedule.csv",
    )
    made = ", ".join(f"{aid} <- {Path(p).parent.name}/{Path(p).name}" for aid, p in rows.items())
    print(f"\nschedule {args.schedule}: {made} (optimal)")
    for c in rep.changed:
        print(
            f"  {c.id}: {c.old_duration_h:.3f} h -> {c.new_duration_h:.3f} h "
            f"(total float {c.float_before_h:.2f} h -> {c.float_after_h:.2f} h)"
        )
    print(f"  project finish: {rep.finish_before_h:.2f} h -> {rep.finish_after_h:.2f} h")
    print(f"  critical path before: {' - '.join(rep.critical_before)}")
    print(f"  critical path after:  {' - '.join(rep.critical_after)}")
    gantt(rep.after, out / "gantt.html", before=rep.before)
    print(f"wrote {out / 'schedule.csv'}, {out / 'gantt.html'}")
    return 0


def _unknown_hint(world, result, robot) -> None:
    """Where unknown space blocks the plan: the known / unknown fractions around the tcp where
    the plan stopped, and the station that would reveal the most of it."""
    if world.unknown_grid is None or "unknown" not in result.reason + " ".join(
        s.reason for s in result.steps
    ):
        return
    from flexdrake.occupancy.coverage import coverage

    p = robot.p_WTcp(result.trajectory.q[-1])
    lo, hi = p - 0.6, p + 0.6
    lo[2] = max(lo[2], 0.0)
    c = coverage(world.unknown_grid, lo, hi, samples=1500)
    box = " ".join(f"{v:.2f}" for v in [*lo, *hi])
    print(
        f"around the tcp where the plan stopped ({box} m): {c.free_fraction:.0%} known free, "
        f"{c.unknown_fraction:.0%} unknown (no scanner saw it)"
    )
    if c.suggested_station_m is not None:
        st = ", ".join(f"{v:.2f}" for v in c.suggested_station_m)
        print(
            f"a scan station at ({st}) m would reveal about {c.revealed_volume_m3:.3f} m^3 of "
            f"it (flexdrake scan coverage SCAN --region {box})"
        )


def _chain(args, activity, out: Path, label: str, schedule: bool = True) -> tuple[int, bool]:
    """Plan ``activity``, then (when feasible) compare it with the manual way and (with
    ``schedule``) update the schedule; files go to ``out``. Returns (exit code, blocked by
    unknown space)."""
    from flexdrake.compare import compare, write_compare_files
    from flexdrake.planning import load_world, plan, steps_table, write_plan_files
    from flexdrake.viz.results import write_compare_html, write_plan_html

    t0 = time.perf_counter()
    robot, environment, world = load_world(activity)
    t_load = time.perf_counter() - t0
    result = plan(activity, world, seed=args.seed)
    files = write_plan_files(result, out)
    files["plan.html"] = str(
        write_plan_html(
            out / "plan.html", result, robot=robot, world=world, environment=environment
        )
    )
    print(
        f"{label}activity: {activity.source} ({len(activity.steps)} steps, unknown space: "
        f"{world.unknown_mode}); scan meshed and world built in {t_load:.1f} s"
    )
    print(steps_table(result))
    print("wrote " + ", ".join(files.values()))
    if not result.ok:
        unknown = "unknown space" in result.reason + " ".join(s.reason for s in result.steps)
        print(
            "\nthe plan is not feasible: no comparison and no schedule update from it "
            "(a duration that cannot be done is not a duration)"
        )
        _unknown_hint(world, result, robot)
        return result.exit_code, unknown
    c = compare(activity, world=world, plan=result)
    cfiles = write_compare_files(c, out, robot=robot, activity=activity)
    cfiles["compare.html"] = str(
        write_compare_html(out / "compare.html", c, robot=robot, environment=environment)
    )
    print(f"\n{label}optimal against manual, per step:")
    print(c.table())
    print("wrote " + ", ".join(cfiles.values()))
    code = (
        max(c.exit_code, _schedule_stage(args, out / "compare.json")) if schedule else c.exit_code
    )
    return code, False


def _rows(schedule: Path, ids: list[str]) -> dict[str, Path]:
    """{id: activity file} of the schedule's rows ``ids`` (their ``activity`` column,
    relative to the schedule's folder)."""
    import csv

    from flexdrake.errors import SpecError

    with open(schedule, newline="") as f:
        table = {r["id"]: r for r in csv.DictReader(f)}
    out = {}
    for aid in ids:
        if aid not in table or not table[aid].get("activity"):
            raise SpecError(f"{schedule}: row {aid!r}: expected a row with an activity file")
        out[aid] = schedule.parent / table[aid]["activity"]
    return out


def _plan_ok(plan_json: Path) -> bool:
    import json

    return plan_json.is_file() and json.loads(plan_json.read_text())["status"] == "ok"


def _manual_verdict(aid: str, compare_json: Path) -> None:
    import json

    c = json.loads(compare_json.read_text())
    if c["status"] != "ok":
        print(f"\n{aid}: the manual way is {c['status']}: {c['reason']}")


def _one(args, activity, out: Path, schedule: bool) -> int:
    import dataclasses

    code, unknown = _chain(args, activity, out, "", schedule)
    if unknown and activity.unknown != "free":
        # the verdict stands (not proven feasible: exit 1); what it would take if the
        # unseen space were empty, labelled as such, in if_unknown_free/
        print(
            "\n== conditional answer: if the space no scanner saw were empty "
            "(unknown: free, surfaces only); not a verdict =="
        )
        conditional = dataclasses.replace(activity, unknown="free")
        _chain(args, conditional, out / "if_unknown_free", "[if unknown were free] ", schedule)
    return code


def main(argv=None) -> int:
    from flexdrake.errors import FlexdrakeError
    from flexdrake.planning import Activity

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--config", default=None, help="one activity (default: the schedule rows of --rows)"
    )
    parser.add_argument("--schedule", default=str(REPO / "examples" / "schedule.csv"))
    parser.add_argument("--activity-id", default="A80", help="the row --config updates")
    parser.add_argument(
        "--rows",
        default="A60,A80,A100",
        help="the robot rows planned (their activity files) and updated together, without "
        "--config (default A60,A80,A100); A80 writes to --out-dir, the others to "
        "--out-dir/ID",
    )
    parser.add_argument("--out-dir", default=str(REPO / "results"))
    parser.add_argument("--seed", type=int, default=None)
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    try:
        if args.config is not None:
            return _one(args, Activity.load(args.config), out, True)
        rows = _rows(Path(args.schedule), [r for r in args.rows.split(",") if r])
        code, done = 0, {}
        for aid, path in rows.items():
            print(f"\n==== {aid}: {path.name} ====")
            d = out if aid == args.activity_id else out / aid
            c = _one(args, Activity.load(path), d, False)
            # the schedule takes the optimal duration of every row whose plan is ok; the
            # manual way's verdict (a staircase that cannot keep tol_m, contacts at the
            # console) is the comparison's answer, printed and in compare.json
            planned = _plan_ok(d / "plan.json")
            code = max(code, 0 if planned else c)
            if planned and (d / "compare.json").is_file():
                done[aid] = d / "compare.json"
                _manual_verdict(aid, d / "compare.json")
        if done:
            code = max(code, _schedule_stage(args, out / "compare.json", done))
    except FlexdrakeError as exc:
        print(f"main_job: error: {exc}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    sys.exit(main())
