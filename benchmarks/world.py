"""World build benchmark: ``load_world`` of the example activity with unknown space (the
default, ``unsafe``) and with ``unknown: free``, stage by stage, beside the previous figures.

Each run is a fresh process (nothing cached: the robot's sphere trees are built once per
robot). Stages (wall time, s): mesh = the environment entry (scan read, meshing, the
points' ray insertion), rays = the no-return rays (``OccupancyMap.flush``, queued until the
map is read), occupancy = the dense voxel grid, carve = the known-free start pose
(``VoxelGrid.mark_free``), fields = both room distance fields (``build_field``, with the
unknown space on their lattices), merge = the unknown space merged into them
(``unknown.attach``), spheres = the robot's sphere
trees; total = ``load_world``, wall and CPU (the machine is shared: CPU time says more than
wall time under load). Medians of ``--runs`` runs.

    .venv/bin/python benchmarks/world.py [--runs 3] [--activity examples/rubble_removal.yaml]
        [--code DIR] [--before DIR] [--json]

``--code DIR`` runs another checkout of the package; ``--before DIR`` measures a second one
(e.g. an older commit exported with ``git archive``) beside it instead of the stored figures.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
STAGES = ("mesh", "rays", "occupancy", "carve", "fields", "merge", "spheres", "total")

PREVIOUS_CODE = "6a14a33"
#: figures of main at 6a14a33 (world code of 4a7e85c, before the speed-ups: full scipy
#: distance transforms over the 0.5 m-extended lattice, a Python loop per carved sphere),
#: measured with ``--before`` on the shared 2-core machine at load ~5 (medians of 3 fresh
#: processes; the no-return rays were not timed apart then: they are in the total), s
PREVIOUS: dict = {
    "unsafe": {
        "mesh": 5.13,
        "occupancy": 2.49,
        "carve": 6.3,
        "fields": 13.77,
        "merge": 22.65,
        "spheres": 1.9,
        "total": 59.83,
        "mesh_cpu": 3.14,
        "occupancy_cpu": 1.64,
        "carve_cpu": 4.28,
        "fields_cpu": 8.68,
        "merge_cpu": 13.98,
        "spheres_cpu": 1.19,
        "total_cpu": 37.17,
        "nodes": 15005991,
    },
    "free": {
        "mesh": 5.09,
        "occupancy": 0.0,
        "carve": 0.0,
        "fields": 9.88,
        "merge": 0.0,
        "spheres": 1.75,
        "total": 17.91,
        "mesh_cpu": 3.28,
        "occupancy_cpu": 0.0,
        "carve_cpu": 0.0,
        "fields_cpu": 6.43,
        "merge_cpu": 0.0,
        "spheres_cpu": 1.16,
        "total_cpu": 11.8,
        "nodes": 6642900,
    },
}

CHILD = r"""
import json, sys, time
from collections import defaultdict

times = defaultdict(float)


def timed(owner, name, key):
    f = getattr(owner, name, None)
    if f is None:  # an older checkout without this step
        return

    def wrapper(*a, **k):
        t, c = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            times[key] += time.perf_counter() - t
            times[key + "_cpu"] += time.process_time() - c

    setattr(owner, name, wrapper)


from flexdrake.planning import Activity, loading
from flexdrake.occupancy import map as occupancy
from flexdrake.world import unknown
from flexdrake.world import world as world_mod

timed(loading, "_add_entry", "mesh")
timed(occupancy.OccupancyMap, "flush", "rays")
timed(occupancy.OccupancyMap, "grid", "occupancy")
timed(occupancy.VoxelGrid, "mark_free", "carve")
timed(world_mod, "build_field", "fields")
timed(unknown, "attach", "merge")
timed(world_mod, "build_sphere_tree", "spheres")
timed(loading, "load_world", "total")
activity = Activity.load(sys.argv[1])
if sys.argv[2] == "free":
    activity.unknown = "free"
import warnings

warnings.simplefilter("ignore")
robot, env, world = loading.load_world(activity, cache=False)
times["nodes"] = world.field.info["nodes"]
times["package"] = __import__("flexdrake").__file__
print(json.dumps(times))
"""


def run_once(code: Path, activity: str, mode: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(code))
    out = subprocess.run(
        # -P: the checkout on PYTHONPATH, not the current folder's package
        [sys.executable, "-P", "-c", CHILD, str(Path(activity).resolve()), mode],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if out.returncode != 0:
        raise SystemExit(f"benchmark run failed ({mode}):\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure(code: Path, activity: str, runs: int, label: str) -> dict:
    """{mode: {stage: median wall s, stage_cpu: median CPU s, nodes}}."""
    out = {}
    for mode in ("unsafe", "free"):
        rs = []
        for i in range(runs):
            rs.append(run_once(code, activity, mode))
            stages = " ".join(f"{s} {rs[-1].get(s, 0.0):.1f}" for s in STAGES)
            print(f"{label} {mode} run {i + 1}: {stages} s", file=sys.stderr)
        keys = [s for s in STAGES] + [s + "_cpu" for s in STAGES]
        out[mode] = {k: statistics.median(r.get(k, 0.0) for r in rs) for k in keys}
        out[mode]["nodes"] = rs[-1]["nodes"]
        if not rs[-1]["package"].startswith(str(code)):
            raise SystemExit(f"ran {rs[-1]['package']}, not the checkout {code}")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--activity", default=str(REPO / "examples" / "rubble_removal.yaml"))
    ap.add_argument("--code", default=str(REPO), help="checkout whose flexdrake to run")
    ap.add_argument(
        "--before", default=None, help="measure this checkout too (else: the stored figures)"
    )
    ap.add_argument("--json", action="store_true", help="print the medians as JSON")
    args = ap.parse_args()
    code = Path(args.code).resolve()
    now = measure(code, args.activity, args.runs, "now")
    before = PREVIOUS
    if args.before:
        before = measure(Path(args.before).resolve(), args.activity, args.runs, "before")
    if args.json:
        print(json.dumps({"code": str(code), "now": now, "before": before}))
        return 0
    load = os.getloadavg()[0]
    print(f"world build of {Path(args.activity).name}: medians of {args.runs} fresh runs, s")
    print(
        f"(code: {code}; load average {load:.1f} on {os.cpu_count()} cores; before: "
        f"{args.before or 'stored figures of ' + PREVIOUS_CODE})"
    )
    for mode in ("unsafe", "free"):
        print(f"unknown: {mode}")
        print(f"  {'stage':<10}{'wall now':>10}{'before':>10}{'cpu now':>10}{'before':>10}")
        for s in STAGES:
            n, b = now[mode], before[mode]
            cells = [n.get(s), b.get(s), n.get(s + "_cpu"), b.get(s + "_cpu")]
            print(
                f"  {s:<10}" + "".join("         -" if v is None else f"{v:>10.2f}" for v in cells)
            )
        print(f"  room field nodes: {now[mode]['nodes']:,} (before {before[mode]['nodes']:,})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
