"""The main job (``make demo``): the example activity planned end to end, set beside the
manual way, and the dismantling schedule updated with the result.

1. ``examples/rubble_removal.yaml`` (drive to the rubble, reach above the 278 mm cone, descend,
   grasp, lift, carry, drop, home, drive back) in the virtual test field's laser scan: the scan
   is meshed, the world built (unknown space is not free), every step planned and re-checked
   -> ``results/plan.json``, ``trajectory.csv``, ``plan.html``;
2. the manual way for the same activity, one console part at a time, simulated and checked at
   every 0.01 s -> ``results/compare.json``, ``compare.csv``, ``manual_ops.csv``,
   ``manual_trajectory.csv``, the PNG figures and ``compare.html``;
3. ``examples/schedule.csv``: activity A80 (rubble removal) takes the optimal duration; the
   critical path is recomputed -> ``results/schedule.csv``, ``results/gantt.html``.

    .venv/bin/python examples/main_job.py [--config ACTIVITY.yaml] [--schedule SCHED.csv]
        [--activity-id A80] [--out-dir results] [--seed N]

Exit code 0 when every stage is ok, 1 when a stage ran but its result is not ok (e.g. an
infeasible step), 2 on bad input.
"""

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _schedule_stage(args, compare_json: Path) -> int:
    from flexdrake.schedule import gantt, update_from_results

    out = compare_json.parent
    rep = update_from_results(
        args.schedule,
        {args.activity_id: f"{compare_json}:optimal"},
        out=out / "schedule.csv",
    )
    print(f"\nschedule {args.schedule}: {args.activity_id} <- {compare_json.name} (optimal)")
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
    from flexdrake.world.coverage import coverage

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


def _chain(args, activity, out: Path, label: str) -> tuple[int, bool]:
    """Plan ``activity``, then (when feasible) compare it with the manual way and update the
    schedule; files go to ``out``. Returns (exit code, blocked by unknown space)."""
    from flexdrake.compare import compare, write_compare_files
    from flexdrake.planning import load_world, plan, steps_table, write_plan_files

    t0 = time.perf_counter()
    robot, environment, world = load_world(activity)
    t_load = time.perf_counter() - t0
    result = plan(activity, world, seed=args.seed)
    files = write_plan_files(result, out, robot=robot, world=world, environment=environment)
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
    cfiles = write_compare_files(c, out, robot=robot, environment=environment, activity=activity)
    print(f"\n{label}optimal against manual, per step:")
    print(c.table())
    print("wrote " + ", ".join(cfiles.values()))
    code = max(c.exit_code, _schedule_stage(args, out / "compare.json"))
    return code, False


def main(argv=None) -> int:
    import dataclasses

    from flexdrake.errors import FlexdrakeError
    from flexdrake.planning import Activity

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(REPO / "examples" / "rubble_removal.yaml"))
    parser.add_argument("--schedule", default=str(REPO / "examples" / "schedule.csv"))
    parser.add_argument("--activity-id", default="A80")
    parser.add_argument("--out-dir", default=str(REPO / "results"))
    parser.add_argument("--seed", type=int, default=None)
    args = parser.parse_args(argv)
    out = Path(args.out_dir)
    try:
        activity = Activity.load(args.config)
        code, unknown = _chain(args, activity, out, "")
        if unknown and activity.unknown != "free":
            # the verdict stands (not proven feasible: exit 1); what it would take if the
            # unseen space were empty, labelled as such, in results/if_unknown_free/
            print(
                "\n== conditional answer: if the space no scanner saw were empty "
                "(unknown: free, surfaces only); not a verdict =="
            )
            conditional = dataclasses.replace(activity, unknown="free")
            _chain(args, conditional, out / "if_unknown_free", "[if unknown were free] ")
    except FlexdrakeError as exc:
        print(f"main_job: error: {exc}", file=sys.stderr)
        return 2
    return code


if __name__ == "__main__":
    sys.exit(main())
