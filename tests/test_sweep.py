"""Sweeps: the sweep file and its variants, the per-variant store, and one real Dask
LocalCluster of 2 worker processes against the in-process engine (the fast set).

The slow set (tests/test_sweep_dask.py) starts `dask scheduler` and `dask worker` as
separate processes, kills a worker mid-sweep, kills the sweep itself and resumes it."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "examples" / "activities" / "bench_reach.yaml"
DRIVE = ROOT / "tests" / "data" / "sweep" / "bench_drive.yaml"


def write(tmp_path, text, name="sweep.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def cli(*args, cwd=ROOT):
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    return subprocess.run(
        [sys.executable, "-m", "flexdrake", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )


# -- the sweep file ------------------------------------------------------------------------


def test_grid_is_the_product_in_file_order_and_lists_keep_their_values(tmp_path):
    from flexdrake.sweep.variants import load_sweep, variants

    p = write(
        tmp_path,
        f"""
activity: {DRIVE}
vary:
  steps.to_spot.to.x_m: {{from: 0.0, to: 0.6, steps: 4}}
  steps.to_spot.to.y_m: [0.0, 0.1, 0.2]
  hydraulics.pump_flow_l_min: [20, 30]
seed: 7
""",
    )
    sw = load_sweep(p)
    vs = variants(sw)
    assert len(vs) == 4 * 3 * 2
    xs = np.linspace(0.0, 0.6, 4)
    expect = [(x, y, f) for x in xs for y in (0.0, 0.1, 0.2) for f in (20, 30)]
    got = [tuple(v.values[k] for k in sw.paths) for v in vs]
    assert got == [tuple(e) for e in expect]
    assert all(v.seed == 7 for v in vs)  # the planner's seed when vary names none
    assert [v.id for v in vs] == [f"v{i:04d}" for i in range(24)]
    # the variant's activity carries the values, with the field's type
    from flexdrake.sweep.engine import activity_of

    a = activity_of({"yaml": vs[5].yaml})
    to = next(s for s in a.steps if s.name == "to_spot").to
    assert (to.x_m, to.y_m) == (expect[5][0], expect[5][1])
    assert a.hydraulics.pump_flow_l_min == 30.0 and isinstance(a.hydraulics.pump_flow_l_min, float)
    assert len({v.key for v in vs}) == 1  # the drive target is not the world's business


def test_samples_draw_within_the_ranges_reproducibly_and_seed_axis_sets_the_planner_seed(tmp_path):
    from flexdrake.sweep.variants import load_sweep, variants

    p = write(
        tmp_path,
        f"""
activity: {DRIVE}
vary:
  steps.to_spot.to.x_m: {{from: -0.5, to: 0.5, steps: 3}}
  margin_m: [0.01, 0.03]
  seed: [4, 9]
samples: 50
seed: 3
""",
    )
    a, b = variants(load_sweep(p)), variants(load_sweep(p))
    assert [v.values for v in a] == [v.values for v in b]
    x = np.array([v.values["steps.to_spot.to.x_m"] for v in a])
    assert len(a) == 50 and (x >= -0.5).all() and (x <= 0.5).all()
    assert len(np.unique(x)) == 50  # drawn, not the grid's three values
    assert {v.values["margin_m"] for v in a} == {0.01, 0.03}
    assert all(v.seed == v.values["seed"] for v in a) and {v.seed for v in a} == {4, 9}
    # a different margin is a different world
    keys = {(v.values["margin_m"], v.key) for v in a}
    assert len(keys) == 2 and len({k for _, k in keys}) == 2


def test_transform_noise_is_rigid_composed_after_the_entry_and_has_its_sigma(tmp_path):
    from flexdrake.scans.placement import transform_matrix
    from flexdrake.sweep.variants import load_sweep, noise_matrix, variants

    p = write(
        tmp_path,
        f"""
activity: {DRIVE}
vary:
  environment.transform_noise: {{sigma_m: 0.02, sigma_deg: 0.5}}
  seed: {list(range(400))}
""",
    )
    vs = variants(load_sweep(p))
    draws = np.array([v.values["environment.transform_noise"] for v in vs])
    assert draws.shape == (400, 6)
    # sample standard deviations against sigma: chi-square, 400 draws, 6 sigma of slack
    sd = draws.std(axis=0, ddof=1)
    tol = 6 * math.sqrt(1 / (2 * 399))
    assert np.all(np.abs(sd[:3] / 0.02 - 1) < tol) and np.all(np.abs(sd[3:] / 0.5 - 1) < tol)
    from flexdrake.sweep.engine import activity_of

    a = activity_of({"yaml": vs[17].yaml})
    X = transform_matrix(a.environment[0].transform)
    N = noise_matrix(draws[17])
    assert np.allclose(X, N, atol=1e-12)  # the entry had no transform: X = X_noise
    R = X[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and abs(np.linalg.det(R) - 1) < 1e-12
    ang = math.degrees(math.acos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
    assert ang < 6 * 0.5 * math.sqrt(3)
    assert len({v.key for v in vs}) == 400  # each perturbation is its own world
    # composed after an entry's own transform: X = X_noise X_entry
    from flexdrake.sweep.variants import compose

    E = [0.5, 0.0, 0.0, 90.0]
    assert np.allclose(np.reshape(compose(N, E), (4, 4)), N @ transform_matrix(E))


@pytest.mark.parametrize(
    "vary, needle",
    [
        ("steps.nope.to.x_m: [1]", "vary.steps.nope.to.x_m: steps.nope: no such entry"),
        ("steps.to_spot.to.z_m: [1]", "vary.steps.to_spot.to.z_m: steps.to_spot.to.z_m: no such"),
        ("margin_m: {from: 0, to: 1}", "expected {from: A, to: B, steps: N}"),
        ("margin_m: {from: 0, to: 1, steps: 0}", "steps = 0: expected an integer >= 1"),
        ("seed: [0, -1]", "expected integer seeds >= 0"),
        ("hydraulics.pump_flow_l_min: ['a']", "expected a number"),
        ("environment.transform_noise: {sigma_m: -1}", "sigma_m = -1: expected a number >= 0"),
        ("hydraulics.pump_flow_l_min: [30, -5]", "variant v0001"),
    ],
)
def test_bad_sweep_files_are_one_line_exit_2_and_write_nothing(tmp_path, vary, needle):
    p = write(tmp_path, f"activity: {DRIVE}\nvary:\n  {vary}\n")
    out = tmp_path / "out"
    r = cli("sweep", p, "-o", out, "--scheduler", "none")
    assert r.returncode == 2, r.stderr
    lines = [s for s in r.stderr.splitlines() if s.startswith("flexdrake: error")]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr and not out.exists()


def test_the_variant_file_loads_back_to_the_same_activity(tmp_path):
    from flexdrake.planning import Activity
    from flexdrake.sweep.variants import dump_activity

    a = Activity.load(ROOT / "examples" / "rubble_removal.yaml")
    p = tmp_path / "elsewhere" / "v.yaml"
    p.parent.mkdir()
    p.write_text(dump_activity(a))
    b = Activity.load(p)
    a.source = b.source = ""
    env_a = [str((ROOT / "examples" / e.file).resolve()) for e in a.environment]
    assert [e.file for e in b.environment] == env_a
    for e in a.environment:
        e.file = ""
    for e in b.environment:
        e.file = ""
    assert a == b


def test_ompl_reseeds_after_use():
    """What planning.path.seed_ompl relies on: RNG.setSeed after use restarts OMPL's seed
    generator, so the next generators draw as in a fresh process."""
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(11)
    x = [ou.RNG().uniform01() for _ in range(3)]
    ou.RNG.setSeed(11)
    y = [ou.RNG().uniform01() for _ in range(3)]
    ou.setLogLevel(ou.LOG_ERROR)
    assert x == y and len(set(x)) == 3


def test_store_keeps_only_rows_of_unchanged_variants(tmp_path):
    from flexdrake.sweep.outputs import Store, fingerprint

    t = {"id": "v0000", "yaml": "a: 1\n", "seed": 0}
    t["fingerprint"] = fingerprint(t)
    s = Store(tmp_path)
    s.write({"variant": "v0000", "status": "ok", "fingerprint": t["fingerprint"]})
    assert set(Store(tmp_path, resume=True).finished([t])) == {"v0000"}
    t2 = dict(t, seed=1)
    t2["fingerprint"] = fingerprint(t2)
    assert Store(tmp_path, resume=True).finished([t2]) == {}  # another seed: plan again
    assert Store(tmp_path, resume=False).finished([t]) == {}  # a new sweep starts over
    assert not list((tmp_path / "done").glob(".*"))  # no temporary left


# -- the real engine -----------------------------------------------------------------------


def test_local_cluster_of_two_processes_equals_in_process(tmp_path):
    """The same sweep on a LocalCluster of 2 worker processes and in this process: every
    row identical (status, durations per step, clearance), one world built per worker, and
    a variant that cannot be planned gets its status without stopping the sweep."""
    from flexdrake.sweep.runner import run_sweep
    from flexdrake.sweep.variants import load_sweep

    p = write(
        tmp_path,
        f"""
activity: {BENCH}
vary:
  steps.above.target_m: [[2.3, 0.0, 0.5], [9.0, 0.0, 0.5]]
  seed: [0, 1]
""",
    )
    sw = load_sweep(p)
    local = run_sweep(sw, tmp_path / "local", scheduler="local", workers=2, figures=False)
    here = run_sweep(sw, tmp_path / "none", scheduler="none", figures=False)
    assert local.workers == 2 and here.workers == 1
    keys = ["variant", "status", "optimal_s", "steps_s", "min_clearance_m", "planners", "seed"]
    a = [{k: r.get(k) for k in keys} for r in local.rows]
    b = [{k: r.get(k) for k in keys} for r in here.rows]
    assert a == b
    st = {r["variant"]: r["status"] for r in here.rows}
    assert st["v0000"] == st["v0001"] == "ok"
    assert st["v0002"] != "ok" and st["v0003"] != "ok"  # 9 m away: not reachable
    assert local.counts == here.counts and local.status.value == "ok"
    # the world: once per worker process that ran a task, never per task
    builds = local.world_builds_by_worker
    assert set(builds.values()) == {1} and 1 <= len(builds) <= 2
    assert sum(r["world_built"] for r in here.rows) == 1
    # the files: one row per variant, parquet and csv alike
    import pyarrow.parquet as pq

    t = pq.read_table(tmp_path / "local" / "results.parquet").to_pylist()
    assert [r["variant"] for r in t] == ["v0000", "v0001", "v0002", "v0003"]
    assert [r["optimal_s"] for r in t] == [r["optimal_s"] for r in local.rows]
    head = (tmp_path / "local" / "results.csv").read_text().splitlines()[0].split(",")
    assert head[:9] == [
        "variant",
        "steps.above.target_m",
        "seed",
        "status",
        "reason",
        "optimal_s",
        "min_clearance_m",
        "planning_time_s",
        "plan_status",
    ]
    summary = json.loads((tmp_path / "local" / "summary.json").read_text())
    assert summary["counts"] == local.counts and summary["best"]["variant"] in ("v0000", "v0001")


@pytest.mark.parametrize(
    "rows, plan, needle",
    [
        ("A,a,1,,\n", "all", "--plan all: no row of"),
        (f"A,a,1,,{BENCH}\n", "all:fastest", "--plan all:fastest: expected all[:optimal|:manual]"),
    ],
)
def test_plan_all_bad_input_is_one_line_exit_2(tmp_path, rows, plan, needle):
    sched = tmp_path / "s.csv"
    sched.write_text("id,name,duration_h,predecessors,activity\n" + rows)
    out = tmp_path / "out.csv"
    r = cli("schedule", "update", sched, "--plan", plan, "-o", out, "--scheduler", "none")
    assert r.returncode == 2, r.stderr
    lines = [s for s in r.stderr.splitlines() if s.startswith("flexdrake: error")]
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert not out.exists()


def test_several_activities_each_get_every_combination(tmp_path):
    from flexdrake.sweep.outputs import columns
    from flexdrake.sweep.variants import load_sweep, variants

    p = write(tmp_path, f"activities: [{BENCH}, {DRIVE}]\nvary:\n  margin_m: [0.01, 0.02, 0.03]\n")
    sw = load_sweep(p)
    vs = variants(sw)
    assert [(v.activity_index, v.values["margin_m"]) for v in vs] == [
        (a, m) for a in (0, 1) for m in (0.01, 0.02, 0.03)
    ]
    # one room file and one start in both: a world per margin, shared by the two activities
    assert len({v.key for v in vs}) == 3
    assert columns(sw.paths, False, True)[:3] == ["variant", "activity", "margin_m"]
    r = cli(
        "sweep",
        write(tmp_path, f"activity: {BENCH}\nactivities: [{DRIVE}]\n", "b.yaml"),
        "-o",
        tmp_path / "o",
        "--scheduler",
        "none",
    )
    assert r.returncode == 2 and "expected one activity file or a list" in r.stderr
