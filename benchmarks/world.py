"""World build benchmark: ``load_world`` of the example activity with unknown space (the
default, ``unsafe``) and with ``unknown: free``, stage by stage, beside the previous figures.

Each run is a fresh process (nothing cached: the robot's sphere trees are built once per
robot). Stages (wall time, s): mesh = the environment entry (scan read, meshing and ray
insertion), occupancy = the dense voxel grid, carve = the known-free start pose
(``VoxelGrid.mark_free``), fields = both room distance fields (``build_field``), merge = the
unknown space's fields merged into them (``unknown.attach``), spheres = the robot's sphere
trees; total = ``load_world``, wall and CPU (the machine is shared: CPU time says more than
wall time under load). Medians of ``--runs`` runs.

    .venv/bin/python benchmarks/world.py [--runs 3] [--activity examples/rubble_removal.yaml]
        [--code DIR] [--json]

``--code DIR`` runs another checkout of the package (e.g. an older commit) for comparison.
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
STAGES = ("mesh", "occupancy", "carve", "fields", "merge", "spheres", "total", "cpu")

#: figures of commit 4a7e85c (before this benchmark's speed-ups: full scipy distance
#: transforms over the 0.5 m-extended lattice, a Python loop per carved sphere), measured on
#: the shared 2-core machine with load ~3 (medians of 3 fresh processes), s
PREVIOUS = {
    "unsafe": {
        "mesh": 10.1,
        "occupancy": 2.0,
        "carve": 9.0,
        "fields": 11.5,
        "merge": 33.5,
        "spheres": 3.3,
        "total": 72.0,
        "cpu": 51.6,
    },
    "free": {
        "mesh": 10.5,
        "occupancy": 0.0,
        "carve": 0.0,
        "fields": 5.6,
        "merge": 0.0,
        "spheres": 3.4,
        "total": 21.7,
        "cpu": 17.6,
    },
}

CHILD = r"""
import json, sys, time
from collections import defaultdict

times = defaultdict(float)


def timed(owner, name, key):
    f = getattr(owner, name)

    def wrapper(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            times[key] += time.perf_counter() - t

    setattr(owner, name, wrapper)


from flexdrake.planning import Activity, loading
from flexdrake.world import occupancy, unknown
from flexdrake.world import world as world_mod

timed(loading, "_add_entry", "mesh")
timed(occupancy.OccupancyMap, "grid", "occupancy")
timed(occupancy.VoxelGrid, "mark_free", "carve")
timed(world_mod, "build_field", "fields")
timed(unknown, "attach", "merge")
timed(world_mod, "build_sphere_tree", "spheres")
activity = Activity.load(sys.argv[1])
if sys.argv[2] == "free":
    activity.unknown = "free"
import warnings

warnings.simplefilter("ignore")
t, c = time.perf_counter(), time.process_time()
robot, env, world = loading.load_world(activity, cache=False)
times["total"] = time.perf_counter() - t
times["cpu"] = time.process_time() - c
times["nodes"] = world.field.info["nodes"]
print(json.dumps(times))
"""


def run_once(code: Path, activity: str, mode: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(code))
    out = subprocess.run(
        [sys.executable, "-c", CHILD, activity, mode],
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    if out.returncode != 0:
        raise SystemExit(f"benchmark run failed ({mode}):\n{out.stderr[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--activity", default=str(REPO / "examples" / "rubble_removal.yaml"))
    ap.add_argument("--code", default=str(REPO), help="checkout whose flexdrake to run")
    ap.add_argument("--json", action="store_true", help="print the medians as JSON")
    args = ap.parse_args()
    code = Path(args.code).resolve()
    medians = {}
    for mode in ("unsafe", "free"):
        runs = []
        for i in range(args.runs):
            runs.append(run_once(code, args.activity, mode))
            print(f"{mode} run {i + 1}: {runs[-1]['total']:.1f} s", file=sys.stderr)
        medians[mode] = {s: statistics.median(r.get(s, 0.0) for r in runs) for s in STAGES}
        medians[mode]["nodes"] = runs[-1]["nodes"]
    if args.json:
        print(json.dumps({"code": str(code), "medians": medians, "previous": PREVIOUS}))
        return 0
    load = os.getloadavg()[0]
    print(f"world build of {Path(args.activity).name}, medians of {args.runs} fresh runs, s")
    print(f"(code: {code}; load average {load:.1f} on {os.cpu_count()} cores)")
    head = f"{'stage':<10}" + "".join(
        f"{m + ' now':>12}{m + ' before':>15}" for m in ("unsafe", "free")
    )
    print(head)
    for s in STAGES:
        row = f"{s:<10}"
        for m in ("unsafe", "free"):
            row += f"{medians[m][s]:>12.2f}{PREVIOUS[m][s]:>15.2f}"
        print(row)
    print(
        f"room field nodes: {medians['unsafe']['nodes']:,} (unsafe), "
        f"{medians['free']['nodes']:,} (free)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
