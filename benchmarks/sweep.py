"""Sweep engine benchmark: the 40-variant base-placement sweep of the main job's `above` reach
(examples/sweep_above.yaml: 8 x 5 drive targets of `to_rubble`, planned up to `above`) on a
Dask LocalCluster of 1 and of 2 worker processes, in one run.

Prints one table: the wall time of each (world builds included, the cluster's start apart),
the speed-up of 2 workers over 1 (goal >= 1.7 x on this 2-core machine), the per-task
overhead (goal <= 5 % of the median task): with 1 worker, the wall time not spent inside a
task (scheduling, transfer, writing each row) divided by the tasks, and the world builds per
worker (goal: 1, never one per task). The peer beside it is what a user does without the
engine: one `flexdrake plan` process per variant (a shell loop), measured on --peer variants
and extrapolated to all of them.

    .venv/bin/python benchmarks/sweep.py [--seed 101] [--peer 2] [--variants 40]

Timings are wall times on a shared 2-core machine: run it on a quiet machine (`uptime` is
printed beside the figures); the seed is one that no test uses.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SWEEP = REPO / "examples" / "sweep_above.yaml"


def load(seed: int, n: int):
    from flexdrake.sweep.variants import load_sweep

    sw = load_sweep(SWEEP, overrides={"seed": seed})
    if n != 40:  # a smaller grid of the same region (first axis n // 5)
        sw.axes[0].steps = max(1, n // sw.axes[1].steps)
    return sw


def run(sw, workers: int, out: Path) -> dict:
    from flexdrake.sweep.engine import Session
    from flexdrake.sweep.runner import run_sweep

    t0 = time.perf_counter()
    with Session("local", workers) as s:
        cluster_s = time.perf_counter() - t0
        r = run_sweep(sw, out, session=s, figures=False)
    rows = [x for x in r.rows if x.get("task_s") is not None]
    inside = sum(x["task_s"] for x in rows)
    builds = [x["world_build_s"] for x in rows if x["world_built"]]
    plain = [x["task_s"] for x in rows if not x["world_built"]]
    per_worker: dict = {}
    for x in rows:
        per_worker[x["worker"]] = per_worker.get(x["worker"], 0) + bool(x["world_built"])
    return {
        "workers": workers,
        "wall_s": r.wall_s,
        "cluster_s": cluster_s,
        "n": len(rows),
        "counts": r.counts,
        "overhead_s": (r.wall_s * workers - inside) / max(1, len(rows)),
        "median_task_s": statistics.median(plain) if plain else float("nan"),
        "worst_task_s": max(plain) if plain else float("nan"),
        "build_s": max(builds) if builds else 0.0,
        "builds": per_worker,
        "rows": {x["variant"]: (x["status"], x.get("optimal_s")) for x in r.rows},
    }


def peer(out: Path, k: int) -> float:
    """Seconds per variant of one `flexdrake plan` process each (world built every time)."""
    ts = []
    for v in sorted((out / "variants").glob("*.yaml"))[:k]:
        t0 = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "flexdrake",
                "plan",
                str(v),
                "--no-html",
                "-o",
                str(out / "peer" / v.stem),
            ],
            cwd=REPO,
            capture_output=True,
            env=dict(os.environ, PYTHONPATH=str(REPO)),
            check=False,
        )
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts) if ts else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=101)
    ap.add_argument("--peer", type=int, default=2, help="variants run as separate processes")
    ap.add_argument("--variants", type=int, default=40)
    args = ap.parse_args()
    sw = load(args.seed, args.variants)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="flexdrake-bench-sweep-") as tmp:
        one = run(sw, 1, Path(tmp) / "w1")
        two = run(sw, 2, Path(tmp) / "w2")
        per_process = peer(Path(tmp) / "w1", args.peer) if args.peer else float("nan")
    n = one["n"]
    same = one["rows"] == two["rows"]
    speed = one["wall_s"] / two["wall_s"]
    steady = (one["wall_s"] - one["build_s"]) / (two["wall_s"] - two["build_s"])
    over = one["overhead_s"] / one["median_task_s"]
    la = os.getloadavg()
    print(
        f"sweep benchmark: {n} variants of examples/sweep_above.yaml (seed {args.seed}), "
        f"{os.cpu_count()} cores; load average {load_before[0]:.1f} before, "
        f"{la[0]:.1f} / {la[1]:.1f} / {la[2]:.1f} after"
    )
    print(
        f"variants: {one['counts']} (1 worker), {two['counts']} (2 workers); "
        f"identical results: {same}"
    )
    print()
    print(f"{'':34} {'1 worker':>10} {'2 workers':>10} {'peer: a shell loop':>20}")
    peer_s = per_process * n
    print(f"{'wall time, s':34} {one['wall_s']:10.1f} {two['wall_s']:10.1f} {peer_s:17.1f} (est)")
    print(f"{'cluster start, s (apart)':34} {one['cluster_s']:10.1f} {two['cluster_s']:10.1f}")
    print(
        f"{'world build, s':34} {one['build_s']:10.1f} {two['build_s']:10.1f} {'every variant':>20}"
    )
    print(f"{'world builds per worker':34} {_b(one):>10} {_b(two):>10} {n:>20}")
    print(
        f"{'task s, median / worst':34} {one['median_task_s']:5.2f}/{one['worst_task_s']:<5.1f}"
        f" {two['median_task_s']:5.2f}/{two['worst_task_s']:<5.1f} "
        f"{per_process:17.1f} per process"
    )
    print(
        f"{'overhead per task, s (% median)':34} {one['overhead_s']:6.3f} ({100 * over:.1f} %)"
        f" {two['overhead_s']:6.3f} (with idle)"
    )
    print()
    ok1 = speed >= 1.7
    print(
        f"speed-up 2 workers / 1: {speed:.2f} x (goal >= 1.7: {'met' if ok1 else 'missed'}); "
        f"without the world build {steady:.2f} x"
    )
    print(
        f"overhead per task: {100 * over:.2f} % of the median task (goal <= 5 %: "
        f"{'met' if over <= 0.05 else 'missed'})"
    )
    once = set(one["builds"].values()) == {1} and set(two["builds"].values()) == {1}
    print(f"world built once per worker: {once}")
    if not ok1:
        print(
            "the speed-up missed its goal: re-measure on a quiet machine (other jobs share "
            "the two cores: see the load average)"
        )
    return 0


def _b(r) -> str:
    return "/".join(str(v) for v in r["builds"].values())


if __name__ == "__main__":
    sys.exit(main())
