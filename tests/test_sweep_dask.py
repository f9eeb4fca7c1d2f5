"""Sweeps on a real Dask cluster started as separate processes (`dask scheduler`, `dask worker
tcp://127.0.0.1:PORT`), a worker killed by its PID mid-sweep, the sweep process itself killed
and resumed (the plans counted), `flexdrake place`, and a variant against `flexdrake plan`.
Each starts processes that build worlds: the slow set."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "examples" / "activities" / "bench_reach.yaml"
DRIVE = ROOT / "tests" / "data" / "sweep" / "bench_drive.yaml"
BIN = Path(sys.executable).parent


def env(**extra):
    e = {"PYTHONPATH": str(ROOT), "PATH": f"{BIN}:/usr/bin:/bin", "HOME": os.environ["HOME"]}
    return e | extra


def flexdrake(*args, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "flexdrake", *map(str, args)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=kw.pop("env", env()),
        **kw,
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(cond, timeout, what):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}")


@contextlib.contextmanager
def dask_cluster(n_workers=2):
    """`dask scheduler` and n `dask worker ADDRESS --no-nanny` (each Popen's pid is the worker
    itself); yields (address, [worker Popen]). Stops every process it started, by pid."""
    port = free_port()
    addr = f"tcp://127.0.0.1:{port}"
    log = subprocess.DEVNULL
    sched = subprocess.Popen(
        [
            str(BIN / "dask"),
            "scheduler",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--no-dashboard",
        ],
        env=env(),
        stdout=log,
        stderr=log,
    )
    procs = [sched]
    try:
        wait_for(lambda: _connects(port), 60, "the scheduler")
        workers = [
            subprocess.Popen(
                [
                    str(BIN / "dask"),
                    "worker",
                    addr,
                    "--nthreads",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--name",
                    f"w{i}",
                ],
                env=env(),
                stdout=log,
                stderr=log,
            )
            for i in range(n_workers)
        ]
        procs += workers
        from distributed import Client

        with Client(addr, timeout="30s") as c:
            c.wait_for_workers(n_workers, timeout=120)
            pids = set(c.run(os.getpid).values())
        assert pids == {w.pid for w in workers}  # the Popen pid is the worker process
        yield addr, workers
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)


def _connects(port) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=1):
            return True
    except OSError:
        return False


def sweep_file(tmp_path, seeds, activity=BENCH, extra=""):
    p = tmp_path / "sweep.yaml"
    p.write_text(f"activity: {activity}\nvary:\n  seed: {list(seeds)}\n{extra}")
    return p


def rows_of(out):
    import pyarrow.parquet as pq

    return pq.read_table(out / "results.parquet").to_pylist()


def test_separate_scheduler_and_workers_and_a_variant_equals_flexdrake_plan(tmp_path):
    with dask_cluster(2) as (addr, workers):
        out = tmp_path / "out"
        p = flexdrake(
            "sweep", sweep_file(tmp_path, range(4)), "-o", out, "--scheduler", addr, "--json"
        )
        so, se = p.communicate(timeout=900)
        assert p.returncode == 0, se
        summary = json.loads(so)
        assert summary["workers"] == 2 and summary["counts"] == {"ok": 4}
        rows = rows_of(out)
        assert [r["variant"] for r in rows] == [f"v000{i}" for i in range(4)]
        pids = {int(r["worker"].rsplit(":", 1)[1]) for r in rows}
        assert pids <= {w.pid for w in workers}
        built = {}
        for r in rows:
            built[r["worker"]] = built.get(r["worker"], 0) + bool(r["world_built"])
        assert set(built.values()) == {1}  # once per worker, not per task
    # the sweep's variant v0002 (seed 2) against `flexdrake plan` of its activity, --seed 2
    q = flexdrake(
        "plan",
        out / "variants" / "v0002.yaml",
        "--seed",
        2,
        "--json",
        "--no-html",
        "-o",
        tmp_path / "plan",
    )
    so, se = q.communicate(timeout=600)
    assert q.returncode == 0, se
    plan = json.loads(so)
    r = rows[2]
    assert plan["duration_s"] == r["optimal_s"]
    row = json.loads((out / "done" / "v0002.json").read_text())
    assert {s["name"]: s["duration_s"] for s in plan["steps"]} == row["steps_s"]
    assert plan["min_clearance_m"] == row["min_clearance_m"]


def test_a_worker_killed_mid_sweep_every_variant_exactly_once(tmp_path):
    with dask_cluster(2) as (addr, workers):
        out = tmp_path / "out"
        p = flexdrake(
            "sweep", sweep_file(tmp_path, range(6)), "-o", out, "--scheduler", addr, "--json"
        )
        done = out / "done"
        wait_for(lambda: done.is_dir() and list(done.glob("v*.json")), 600, "a first result")
        n_before = len(list(done.glob("v*.json")))
        victim = workers[0]
        os.kill(victim.pid, signal.SIGKILL)
        assert victim.wait(30) == -signal.SIGKILL
        _, se = p.communicate(timeout=900)
        assert p.returncode == 0, se
        assert n_before < 6  # it was killed mid-sweep
        rows = rows_of(out)
        assert sorted(r["variant"] for r in rows) == [f"v000{i}" for i in range(6)]
        assert all(r["status"] == "ok" for r in rows)
        assert len(list(done.glob("v*.json"))) == 6
        survivor = f":{workers[1].pid}"
        late = [r for r in rows if r["worker"].endswith(f":{victim.pid}")]
        assert len(late) <= n_before  # nothing finished on the dead worker after its death
        assert any(r["worker"].endswith(survivor) for r in rows)


def test_resume_after_the_sweep_process_is_killed_plans_no_finished_variant(tmp_path):
    out = tmp_path / "out"
    s = sweep_file(tmp_path, range(5))
    log1, log2 = tmp_path / "plans1.log", tmp_path / "plans2.log"
    p = flexdrake(
        "sweep",
        s,
        "-o",
        out,
        "--scheduler",
        "none",
        "--json",
        env=env(FLEXDRAKE_SWEEP_PLAN_LOG=str(log1)),
    )
    done = out / "done"
    wait_for(lambda: done.is_dir() and len(list(done.glob("v*.json"))) >= 2, 600, "two results")
    os.kill(p.pid, signal.SIGKILL)
    p.wait(30)
    finished = {f.stem for f in done.glob("v*.json")}
    assert 2 <= len(finished) < 5
    before = {v: json.loads((done / f"{v}.json").read_text()) for v in finished}
    q = flexdrake(
        "sweep",
        s,
        "-o",
        out,
        "--scheduler",
        "none",
        "--json",
        "--resume",
        env=env(FLEXDRAKE_SWEEP_PLAN_LOG=str(log2)),
    )
    so, se = q.communicate(timeout=900)
    assert q.returncode == 0, se
    planned = [line.split()[0] for line in log2.read_text().splitlines()]
    everything = {f"v000{i}" for i in range(5)}
    assert sorted(planned) == sorted(everything - finished)  # each missing one once, no other
    summary = json.loads(so)
    assert summary["resumed"] == len(finished) and summary["planned_now"] == 5 - len(finished)
    assert {r["variant"] for r in rows_of(out)} == everything
    for v, r in before.items():  # the finished rows are the first run's, untouched
        assert json.loads((done / f"{v}.json").read_text()) == r


def test_place_ranks_poses_and_placed_yaml_plans_ok(tmp_path):
    out = tmp_path / "place"
    p = flexdrake(
        "place",
        DRIVE,
        "--step",
        "above",
        "--region",
        0,
        -0.4,
        0.6,
        0.4,
        "--steps",
        2,
        "-o",
        out,
        "--workers",
        2,
        "--json",
    )
    so, se = p.communicate(timeout=900)
    assert p.returncode == 0, se
    r = json.loads(so)
    assert r["drive"] == "to_spot" and len(r["candidates"]) == 4
    ok = [c for c in r["candidates"] if c["status"] == "ok"]
    assert [c["duration_s"] for c in ok] == sorted(c["duration_s"] for c in ok)
    assert r["best"]["verified"] and (out / "placed.yaml").is_file()
    q = flexdrake("plan", out / "placed.yaml", "--json", "--no-html", "-o", tmp_path / "plan")
    so, se = q.communicate(timeout=600)
    assert q.returncode == 0, se
    plan = json.loads(so)
    assert plan["status"] == "ok" and plan["duration_s"] == r["best"]["whole_duration_s"]
    drive = next(s for s in plan["steps"] if s["name"] == "to_spot")
    assert drive["status"] == "ok"


def test_start_map_marks_the_pillar_colliding_and_open_floor_free(tmp_path):
    """bench_room.obj: a 0.4 m square pillar centred at (2.2, 1.4); the crawler (about
    1 m long) standing on its centre touches it, standing 2 m from it does not."""
    out = tmp_path / "start"
    p = flexdrake(
        "place",
        DRIVE,
        "--step",
        "start",
        "--region",
        0.2,
        1.4,
        2.2,
        1.4,
        "--steps",
        3,
        "--yaw-steps",
        2,
        "-o",
        out,
        "--scheduler",
        "none",
        "--json",
    )
    so, se = p.communicate(timeout=900)
    assert p.returncode == 0, se
    r = json.loads(so)
    cells = {(round(c["x_m"], 3), round(c["y_m"], 3), c["yaw_deg"]): c for c in r["candidates"]}
    assert len(cells) == 3 * 2  # y0 == y1: one row of three x, at two headings
    on = [c for (x, y, _), c in cells.items() if (x, y) == (2.2, 1.4)]
    far = [c for (x, y, _), c in cells.items() if (x, y) == (0.2, 1.4)]
    assert on and all(c["status"] == "colliding" and "environment" in c["blocked_by"] for c in on)
    assert far and all(c["status"] == "ok" and c["clearance_m"] >= 0.02 for c in far)
    assert (out / "start_map.png").is_file() and (out / "start_map.html").is_file()


def test_schedule_plan_all_equals_plan_by_id_and_a_row_not_ok_changes_nothing(tmp_path):
    sched = ROOT / "examples" / "schedule_plan.csv"
    a = flexdrake(
        "schedule",
        "update",
        sched,
        "--plan",
        "all",
        "--workers",
        2,
        "-o",
        tmp_path / "all.csv",
        "--json",
    )
    b = flexdrake(
        "schedule", "update", sched, "--plan", "P20", "-o", tmp_path / "one.csv", "--json"
    )
    (sa, ea), (sb, eb) = a.communicate(timeout=900), b.communicate(timeout=900)
    assert a.returncode == 0 and b.returncode == 0, ea + eb
    ra, rb = json.loads(sa), json.loads(sb)
    ca, cb = ra["changed"], rb["changed"]
    assert [c["id"] for c in ca] == ["P20"] == [c["id"] for c in cb]
    assert ca[0]["new_duration_h"] == cb[0]["new_duration_h"] < 5.0
    assert ra["finish_after_h"] == rb["finish_after_h"]
    assert (tmp_path / "all.csv").read_text() == (tmp_path / "one.csv").read_text()
    # a row whose activity is not ok: exit 1, named, nothing written
    far = tmp_path / "far.yaml"
    far.write_text(
        BENCH.read_text()
        .replace("target_m: [2.3, 0.0, 0.5]", "target_m: [9, 0, 0.5]")
        .replace("bench_room.obj", str(BENCH.parent / "bench_room.obj"))
    )
    s2 = tmp_path / "s2.csv"
    s2.write_text(
        f"id,name,duration_h,predecessors,activity\nP20,a,5,,{BENCH}\nP30,b,3,P20,{far}\n"
    )
    c = flexdrake(
        "schedule",
        "update",
        s2,
        "--plan",
        "all",
        "--scheduler",
        "none",
        "-o",
        tmp_path / "s2_out.csv",
    )
    _, ec = c.communicate(timeout=900)
    assert c.returncode == 1, ec
    assert "--plan P30:" in ec and "--plan P20" not in ec
    assert not (tmp_path / "s2_out.csv").exists()
