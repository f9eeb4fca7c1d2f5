"""Activity planning benchmark: the example activity, and random reach-and-return tasks in the
virtual test field and in the meshed real scan ``../shared/scans/pump_room.e57``.

Prints one table (medians), with a baseline beside the planner on the same tasks: the
shortcut path timed by toppra without the KTO refinement (``refine=False``).

* example: planning wall time (goal <= 30 s, <= 5 s per step), each motion step's duration
  over its lower bound where the straight segment is free (goal <= 1.10, median printed);
* random tasks: from a random free posture, reach the tcp of another random free posture
  (a feasible task: a free goal exists), then return; the share planned (goal >= 95 %);
* an infeasible task (a target out of reach, a target inside the room's structure): the time
  to name it (goal <= 10 s);
* violations: samples of every planned trajectory (every 0.01 s, densified to 0.5 deg / 5 mm)
  where the exact ``World.verify`` (the room's triangles, sampled, >= the truth; robot-robot)
  finds less clearance than the plan promises (the margin less half a re-check step);
  verified are every sample the conservative check cannot prove free (the worst 300) and 30
  evenly spread ones per plan. Unknown space has no exact distance (verify gives its lower
  bound), so it cannot show a violation.

The pump room scan's floor is at z = -1.84 m in the scanner frame: it is placed with
``level_floor: true`` (the floor found by RANSAC goes to z = 0, the robot frame).

    .venv/bin/python benchmarks/plan.py [--tasks 20] [--seed 0] [--skip-pump-room]
    .venv/bin/python benchmarks/plan.py --rooms 20 [--ref-time-s 60] [--ref-runs 3]

``--rooms N``: N generated plant rooms, one activity each (benchmarks/plan_rooms.py).

Timings are wall times on a shared 2-core machine (noisy under load).
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "scans"


def _activity(entry: dict, base, q_start, robot, steps, margin=0.02):
    from flexdrake.planning.activity import (
        Activity,
        BasePose,
        EnvironmentEntry,
        Start,
        Step,
    )

    ang = robot.angular_mask()
    posture_deg = {
        n: math.degrees(q_start[i])
        for i, n in enumerate(robot.position_names)
        if ang[i] and not n.startswith("crawler")
    }
    posture_m = {"suspension": float(q_start[robot.index("suspension")])}
    act = Activity(
        environment=[EnvironmentEntry(**entry)],
        margin_m=margin,
        start=Start(BasePose(*base), posture_deg, posture_m),
        steps=[Step(**s) for s in steps],
    )
    act.source = str(REPO / "benchmarks" / "<tasks>")
    if steps:
        act.validate()
    return act, posture_deg, posture_m


def _free_posture(world, robot, base_q, rng, tries=4000):
    """A random free posture (crawler and grip from base_q) whose tcp is above the floor:
    drawn over the joint box, and for the second half of the tries within a box around
    base_q that shrinks (where a scan saw little, e.g. one station, free postures lie near
    the carved start)."""
    names = robot.position_names
    for k in range(tries):
        q = base_q.copy()
        scale = 1.0 if k < tries // 2 else max(0.15, 1.0 - (k - tries // 2) / (tries // 2))
        for i, n in enumerate(names):
            if n.startswith("crawler") or n == "grip":
                continue
            lo, hi = robot.q_lower[i], robot.q_upper[i]
            if n in ("turn1", "turn2"):
                lo, hi = -math.radians(100), math.radians(100)
            if scale < 1.0:
                half = 0.5 * scale * (hi - lo)
                lo, hi = max(lo, base_q[i] - half), min(hi, base_q[i] + half)
            q[i] = rng.uniform(lo, hi)
        if robot.p_WTcp(q)[2] < 0.2:
            continue
        if world.check(q).free:
            return q
    return None


def _free_base(world, robot, rng, centre=(0.0, 0.0), spread=1.0, tries=400):
    """A crawler pose (x, y, yaw_deg) and posture where the folded arm touches nothing the
    scans saw. Where it touches only unknown space (the blind cone under a tripod, where the
    crawler stands), that pose is carved known free, as an activity's start pose is (the
    robot standing there is the evidence): the tasks then start from it."""
    for k in range(tries):
        x, y = np.asarray(centre) + rng.uniform(-spread, spread, 2)
        yaw = rng.uniform(-180, 180)
        swing2 = (-0.785, -0.3, 0.0, 0.4)[k % 4]
        q = robot.q_from_dict(
            {"crawler_x": x, "crawler_y": y, "crawler_qz": math.radians(yaw), "swing2": swing2}
        )
        rep = world.check(q)
        if rep.free:
            return (float(x), float(y), float(yaw)), q
        if all(c.kind == "unknown" for c in rep.contacts):
            world.mark_known_free(q)
            if world.check(q).free:
                return (float(x), float(y), float(yaw)), q
    raise SystemExit("benchmark: no free crawler pose found")


def _violations(world, p, n_exact=30) -> int:
    """Exact-check violations of a planned trajectory, resampled on its own 0.01 s grid
    (densified to 0.5 deg / 5 mm): samples where ``World.verify`` (sampled exact, >= the
    truth) finds the clearance below what the plan promises, the margin less half a re-check
    step (2.5 mm: the plan's re-check proves the margin at its own samples, at most 5 mm of
    motion apart). Verified: every sample the conservative check cannot prove free (its
    bound differs between nearby samples), and ``n_exact`` evenly spread ones."""
    from flexdrake.planning.recheck import STEP_M, densify

    if p.trajectory is None or len(p.trajectory.t) < 2:
        return 0
    Qd, _ = densify(world, p.trajectory.q, p.trajectory.t)
    many = world.check_many(Qd)
    flagged = np.flatnonzero(~many.free)
    flagged = flagged[np.argsort(many.min_clearance_m[flagged])[:300]]  # the worst 300
    spread = np.linspace(0, len(Qd) - 1, min(n_exact, len(Qd))).astype(int)
    promise = world.margin_m - 0.5 * STEP_M
    bad = 0
    for k in np.union1d(flagged, spread):
        rep = world.verify(Qd[k])
        # the exact parts: the room's triangles (sampled) and robot-robot; unknown space has
        # no exact distance (verify reports its lower bound), so it cannot show a violation
        exact = [c.distance_m for c in rep.contacts if c.kind in ("environment", "self")]
        bad += int(min(exact, default=np.inf) < promise)
    return bad


def run_tasks(label, entry, n, seed, centre, spread):
    from flexdrake.planning import load_world, plan
    from flexdrake.planning.activity import Activity, EnvironmentEntry

    rng = np.random.default_rng(seed)
    probe = Activity(environment=[EnvironmentEntry(**entry)])
    probe.source = str(REPO / "benchmarks" / "<tasks>")
    robot, _, world = load_world(probe)
    base, q_base = _free_base(world, robot, rng, centre, spread)
    rows = {"kto": [], "baseline": []}
    for k in range(n):
        q0 = _free_posture(world, robot, q_base, rng)
        q1 = _free_posture(world, robot, q_base, rng)
        if q0 is None or q1 is None:
            print(f"({label}: task {k}: no free posture in 4000 tries)", file=sys.stderr)
            continue
        target = robot.p_WTcp(q1).tolist()
        _, pdeg, pm = _activity(entry, base, q0, robot, [])
        steps = [
            {"name": "reach", "kind": "reach", "target_m": target},
            {"name": "return", "kind": "posture", "posture_deg": pdeg, "posture_m": pm},
        ]
        act, _, _ = _activity(entry, base, q0, robot, steps)
        for mode in rows:
            t = time.perf_counter()
            p = plan(act, world, seed=seed + k, refine=(mode == "kto"), progress=False)
            wall = time.perf_counter() - t
            rows[mode].append(
                {
                    "ok": p.ok,
                    "wall": wall,
                    "duration": p.duration_s if p.ok else math.nan,
                    "violations": _violations(world, p) if p.ok else 0,
                    "reason": p.reason,
                    "planners": [s.planner for s in p.steps],
                }
            )
    # infeasible: a target far out of reach, named
    far = [base[0] + 9.0 * math.cos(math.radians(base[2])), base[1], 1.0]
    act, _, _ = _activity(
        entry, base, q_base, robot, [{"name": "far", "kind": "reach", "target_m": far}]
    )
    t = time.perf_counter()
    p = plan(act, world, progress=False)
    infeasible = (time.perf_counter() - t, p.status.value, p.reason)
    return rows, infeasible, world


def run_example(refine: bool):
    from flexdrake.planning import Activity, load_world, plan

    act = Activity.load(REPO / "examples" / "rubble_removal.yaml")
    t = time.perf_counter()
    _, _, world = load_world(act)
    t_load = time.perf_counter() - t
    p = plan(act, world, refine=refine, progress=False)
    ratios = [
        s.duration_s / s.lower_bound_s
        for s in p.steps
        if s.kind in ("reach", "move_tcp", "posture", "drive") and s.planner == "straight"
    ]
    return p, t_load, ratios, _violations(world, p)


def _med(xs):
    xs = [x for x in xs if x == x]
    return statistics.median(xs) if xs else math.nan


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tasks", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skip-pump-room", action="store_true")
    ap.add_argument(
        "--scenes", default="example,test,pump", help="comma list of example, test, pump"
    )
    ap.add_argument(
        "--rooms",
        type=int,
        default=0,
        help="N generated plant rooms (seeds from --room-seed), an activity each (issue 20)",
    )
    ap.add_argument("--room-seed", type=int, default=1000, help="first room seed (>= 1000)")
    ap.add_argument(
        "--ref-time-s",
        type=float,
        default=60.0,
        help="CPU time of each BIT* reference run, s (this process, all threads)",
    )
    ap.add_argument("--ref-runs", type=int, default=3, help="BIT* reference runs per step")
    ap.add_argument(
        "--grid-m", type=float, default=None, help="world distance-field spacing (default: 25 mm)"
    )
    ap.add_argument("--out", default=None, help="--rooms: append one JSON line per room here")
    ap.add_argument(
        "--ref-cache",
        default=None,
        help="--rooms: references by step postures in this JSON-lines file, reused and appended",
    )
    ap.add_argument(
        "--ref-near-bound",
        type=float,
        default=0.0,
        help="--rooms: no reference run for a blocked step within this factor of its lower "
        "bound (e.g. 1.05); its ratio is then taken to the bound, which no reference beats",
    )
    ap.add_argument(
        "--table-from", nargs="*", default=None, help="print the rooms table from --out files"
    )
    args = ap.parse_args(argv)
    if args.table_from:
        from plan_rooms import load_rows, print_table

        print_table(*load_rows(args.table_from), args)
        return 0
    if args.rooms:
        from plan_rooms import print_table, run_rooms

        if args.room_seed < 1000:
            raise SystemExit("benchmark: --room-seed must be >= 1000 (tests use seeds below)")
        rows, acts = run_rooms(
            args.rooms,
            args.room_seed,
            args.ref_time_s,
            args.ref_runs,
            args.grid_m,
            args.out,
            args.ref_cache,
            args.ref_near_bound,
        )
        print_table(rows, acts, args)
        return 0

    want = set(args.scenes.split(","))
    if "example" in want:
        _example_table()
    _tasks_table(args, want)
    return 0


def _example_table():
    print("== example activity: examples/rubble_removal.yaml")
    print(
        f"{'mode':<10} {'status':<10} {'steps':>5} {'plan s':>7} {'max step s':>10} "
        f"{'duration s':>10} {'dur/lb (straight, median)':>26} {'violations':>10}"
    )
    t_first = None
    for refine, mode in ((True, "kto"), (False, "baseline")):
        p, t_load, ratios, bad = run_example(refine)
        t_first = t_load if t_first is None else t_first
        walls = p.info.get("step_wall_s", [])
        print(
            f"{mode:<10} {p.status.value:<10} {len(p.steps):>5} {p.planning_time_s:>7.1f} "
            f"{max(walls, default=0):>10.1f} {p.duration_s:>10.1f} {_med(ratios):>26.3f} {bad:>10}"
        )
    print(f"(scan meshed and world built once in {t_first:.1f} s, not counted in 'plan s')")


def _tasks_table(args, want):
    scenes = []
    if "test" in want:
        scenes.append(
            ("test field", {"file": str(REPO / "scans" / "test_field_small.e57")}, (0.0, 0.0), 0.6)
        )
    pump = SHARED / "pump_room.e57"
    if not args.skip_pump_room and "pump" in want:
        if pump.is_file():
            scenes.append(
                (
                    "pump room",
                    {"file": str(pump), "level_floor": True},  # the floor found -> z = 0
                    # the middle of the scanned room (the station stood at its edge)
                    (-0.6, -3.0),
                    0.8,
                )
            )
        else:
            print(f"(pump room skipped: {pump} not found)")
    print()
    print(f"== {args.tasks} random reach-and-return tasks per scene (seed {args.seed})")
    print(
        f"{'scene':<11} {'mode':<9} {'planned':>8} {'%':>6} {'plan s':>7} {'duration s':>10} "
        f"{'violations':>10} {'infeasible named in s':>22}"
    )
    for label, entry, centre, spread in scenes:
        rows, infeasible, _ = run_tasks(label, entry, args.tasks, args.seed, centre, spread)
        for mode, rs in rows.items():
            n_ok = sum(r["ok"] for r in rs)
            print(
                f"{label:<11} {mode:<9} {n_ok:>4}/{len(rs):<3} "
                f"{100 * n_ok / max(len(rs), 1):>6.1f} "
                f"{_med([r['wall'] for r in rs]):>7.2f} "
                f"{_med([r['duration'] for r in rs]):>10.2f} "
                f"{sum(r['violations'] for r in rs):>10} "
                + (f"{infeasible[0]:>22.2f}" if mode == "kto" else "")
            )
        both = [
            (a["duration"], b["duration"])
            for a, b in zip(rows["kto"], rows["baseline"], strict=True)
            if a["ok"] and b["ok"]
        ]
        if both:
            saved = [1 - a / b for a, b in both if b > 0]
            print(
                f"{'':<11} KTO saves {100 * _med(saved):.1f} % of the duration (median over "
                f"{len(both)} tasks; max {100 * max(saved):.1f} %)"
            )
            bent = [
                1 - a["duration"] / b["duration"]
                for a, b in zip(rows["kto"], rows["baseline"], strict=True)
                if a["ok"] and b["ok"] and any(p != "straight" for p in b["planners"])
            ]
            if bent:
                print(
                    f"{'':<11} on the {len(bent)} tasks with a non-straight path: "
                    f"{100 * _med(bent):.1f} % saved (median)"
                )
        planners = Counter(p for r in rows["kto"] for p in r["planners"])
        print(f"{'':<11} planners (kto): {dict(planners)}")
        fails = [r["reason"] for r in rows["kto"] if not r["ok"]]
        for f in fails[:3]:
            print(f"{'':<11} not planned: {f[:150]}")
        print(f"{'':<11} infeasible task: {infeasible[1]}: {infeasible[2][:120]}")


if __name__ == "__main__":
    sys.exit(main())
