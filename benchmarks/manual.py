"""The manual way against the optimal plan, and how fast a manual run is checked.

1. Simulation speed: a 130 s manual run (13 operations of 9 s with 1 s switching, the
   reference's 13 operations at 10 deg/s) in the virtual test field, checked at every 0.01 s
   sample (13,001 samples). Goal: <= 2 s wall (65x real time). Peer: the per-sample
   ``world.check`` on every sample (timed on a slice, scaled).
2. Optimal against manual on the example activity (``examples/rubble_removal.yaml``): per
   step and in total, with the operation count. Expected order: optimal <= 0.5 x manual.

    PYTHONPATH=. .venv/bin/python benchmarks/manual.py [--repeat 3] [--activity FILE]

Timings are medians; the machine is shared, so they are noisy.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

FIELD = """
environment:
  - {file: %s}
margin_m: 0.02
start:
  base: {x_m: 0.3, y_m: 0.1, yaw_deg: -127}
  posture_deg: {swing2: -45}
steps:
  - {name: hold, kind: wait, seconds: 1}
"""

# 13 operations (85 deg at 10 deg/s with 0.5 s ramps is 9.0 s, 130 deg 13.5 s, 20 deg 2.5 s,
# a lever held 2.5 or 9 s), 1 s switching: 129.5 s. The arm works raised above the test field.
OPS_130 = """part,amount,unit,duration_s,note
turn1,130,deg,,turn
swing3,85,deg,,point the hand down
turn2,130,deg,,align the jaws
bend_up,,,2.5,raise the arm (lever held 2.5 s)
turn1,-130,deg,,turn back
bend_down,20,deg,,lower it again
turn1,-85,deg,,turn the other way
turn2,-85,deg,,
swing3,-85,deg,,
turn2,-85,deg,,
turn1,85,deg,,
turn2,85,deg,,
swing1,-,,9.0,tilt the column back
"""


def _median_time(fn, repeat: int):
    times, cpu, out = [], [], None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return statistics.median(times), times, statistics.median(cpu), out


def speed(repeat: int) -> None:
    from flexdrake.manual import ConsoleConfig, ops, simulate
    from flexdrake.planning import Activity, load_world
    from flexdrake.planning.activity import start_posture

    scan = REPO / "scans" / "test_field_small.e57"
    activity = Activity.from_yaml(FIELD % scan, base_dir=str(REPO))
    robot, _, world = load_world(activity)
    q0 = start_posture(activity, robot)
    operations = ops.read_csv_text(OPS_130, robot, "OPS_130")
    simulate(operations, world, q0)  # warm-up (threads, caches)
    med, times, cpu, run = _median_time(
        lambda: simulate(operations, world, q0, ConsoleConfig()), repeat
    )
    # peer: world.check at every sample (timed on 500 samples, scaled to all)
    sel = np.linspace(0, len(run.Q) - 1, 500).astype(int)
    t = time.perf_counter()
    for k in sel:
        world.check(run.Q[k])
    per = (time.perf_counter() - t) / len(sel)
    print("## 1. Checking a 130 s manual run at every 0.01 s sample (test field)")
    print()
    print(f"run: {run.duration_s:.1f} s, {run.samples} samples, {run.n_operations} operations, "
          f"{run.checked_configurations} distinct configurations, {run.fine_checks} fine checks, "
          f"{run.exact_checks} exact; status {run.status.value}")  # fmt: skip
    print()
    print("| method | wall s (median) | CPU s | x real time | goal |")
    print("| --- | ---: | ---: | ---: | --- |")
    print(
        f"| simulate (check_many on every sample, exact where needed) | {med:.2f} "
        f"({', '.join(f'{x:.2f}' for x in times)}) | {cpu:.2f} | {run.duration_s / med:.0f}x "
        "| <= 2 s |"
    )
    print(
        f"| peer: world.check on every sample (scaled from 500) | {per * run.samples:.2f} | | "
        f"{run.duration_s / (per * run.samples):.0f}x | |"
    )
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print()
    print(f"load average {load:.1f} on {os.cpu_count()} cores while measuring")
    print()


def activity_table(path: Path) -> None:
    from flexdrake.compare import compare
    from flexdrake.planning import Activity

    activity = Activity.load(path)
    t = time.perf_counter()
    c = compare(activity)
    wall = time.perf_counter() - t
    print(f"## 2. Optimal against manual: {path.name}")
    print()
    print("| step | kind | optimal s | lower bound s | manual s | optimal / manual | operations |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for s in c.steps:
        r = "-" if s["ratio"] is None else f"{s['ratio']:.2f}"
        print(
            f"| {s['name']} | {s['kind']} | {s['optimal_s']:.1f} | {s['lower_bound_s']:.1f} | "
            f"{s['manual_s']:.1f} | {r} | {s['operations']} |"
        )
    ratio = "-" if c.ratio is None else f"{c.ratio:.2f}"
    print(f"| **total** | | **{c.optimal_s:.1f}** | | **{c.manual_s:.1f}** | **{ratio}** | "
          f"**{c.manual_operations}** |")  # fmt: skip
    print()
    motion = [s for s in c.steps if s["kind"] not in ("wait",)]
    mo = sum(s["optimal_s"] for s in motion)
    mm = sum(s["manual_s"] for s in motion)
    if mm > 0:
        print(f"motion steps only (no waits): optimal {mo:.1f} s / manual {mm:.1f} s = "
              f"{mo / mm:.2f}")  # fmt: skip
    switching = c.manual_operations - 1
    w = c.wall_time_s
    print(
        f"status {c.status.value} (plan {c.plan_status}, derive {c.derive_status}, manual "
        f"{c.manual_status}); {switching} switchings = {switching * 1.0:.0f} s of the manual "
        f"time; manual first contact: {c.first_contact_s}; wall {wall:.1f} s "
        f"(plan {w.get('plan_s', 0):.1f}, derive {w.get('derive_s', 0):.1f}, "
        f"simulate {w.get('simulate_s', 0):.2f})"
    )
    if c.reason:
        print(f"reason: {c.reason}")
    for line in c.warnings:
        print(f"warning: {line}")
    print()
    print(c.table())


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--activity", default=str(REPO / "examples" / "rubble_removal.yaml"))
    p.add_argument("--skip-speed", action="store_true")
    args = p.parse_args(argv)
    if not args.skip_speed:
        speed(args.repeat)
    path = Path(args.activity)
    if path.is_file():
        activity_table(path)
    else:
        print(f"(no {path}: the optimal-against-manual table needs the example activity)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
