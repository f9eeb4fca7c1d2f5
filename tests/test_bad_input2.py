"""Issue 24: bad input, second round. Each case of the issue is a test (the schedule's are in
test_bad_input2_schedule.py): no hang, no traceback, one line and exit 2 for bad input, 1 for
a result that is not ok, and no "ok" that is not. Run through the real entry point
(``flexdrake.cli.main`` in-process, or a subprocess where the terminal output itself is the
property)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexdrake.cli import main

REPO = Path(__file__).resolve().parents[1]
SMALL_E57 = REPO / "scans" / "test_field_small.e57"
BENCH = REPO / "examples" / "activities" / "bench_reach.yaml"


def run(args, capsys):
    """The CLI in-process: (exit code, stdout, stderr)."""
    code = main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def subprocess_run(*args, timeout=300):
    """The CLI in a subprocess: (exit code, stdout, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.run(
        [sys.executable, "-m", "flexdrake", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=timeout,
    )
    return p.returncode, p.stdout, p.stderr


def one_error_line(err: str) -> str:
    """The one line of a bad-input error (nothing else on stderr but warnings)."""
    lines = [ln for ln in err.splitlines() if ln.strip() and "warning:" not in ln]
    assert len(lines) == 1, err
    assert lines[0].startswith("flexdrake: error: "), err
    assert "Traceback" not in err
    return lines[0]


def _floor_xyz(path, scale=1.0, station=False):
    """A 3 m x 3 m floor of points at 3 cm (an XYZ file in 1/scale m), or a PCD whose
    VIEWPOINT is a station 1.5 m above its centre."""
    g = np.arange(-1.5, 1.5, 0.03)
    x, y = np.meshgrid(g, g)
    pts = np.c_[x.ravel(), y.ravel(), np.zeros(x.size)] * scale
    if not station:
        np.savetxt(path, pts, fmt="%.6f")
        return path
    head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 {1.5 * scale} 1 0 0 0\n"
        f"POINTS {len(pts)}\nDATA ascii\n"
    )
    path.write_text(head + "".join(f"{a:.6f} {b:.6f} {c:.6f}\n" for a, b, c in pts))
    return path


def _activity(tmp_path, body: str, name="a.yaml") -> Path:
    path = tmp_path / name
    path.write_text(body)
    return path


# --- case 11: usage errors are one line ---------------------------------------------------


@pytest.mark.parametrize(
    "args, word",
    [
        (["collide", "--unknown", "maybe"], "--unknown"),
        (["manual", "ops.csv"], "--activity"),
        (["plan", "--seed", "abc", "x.yaml"], "--seed"),
        (["nope"], "nope"),
        (["schedule", "nope"], "nope"),
    ],
)
def test_usage_errors_are_one_line_exit_2(args, word, capsys):
    code, out, err = run(args, capsys)
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert word in line and "--help" in line


def test_usage_error_in_a_subprocess_is_one_line():
    code, out, err = subprocess_run("collide", "--unknown", "maybe", timeout=120)
    assert code == 2 and out == ""
    assert "'maybe'" in one_error_line(err)


# --- case 2: a file in the wrong unit stops, unless forced ---------------------------------


def test_scan_in_the_wrong_unit_stops_collide(tmp_path, capsys):
    """The committed scan read as millimetres is a 5.5 mm room: an error at once (it used to
    go on and crash in the occupancy map); the error names the file and the likely unit."""
    csv = tmp_path / "q.csv"
    csv.write_text("swing2\n0\n")
    code, out, err = run(
        ["collide", "--env", SMALL_E57, "--configs", csv, "--unit", "mm", "--json"], capsys
    )
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert "test_field_small.e57" in line and "'m'" in line and "--force" in line


def test_forced_wrong_unit_runs_and_says_not_free(tmp_path, capsys):
    """With --force the 5 mm room (its rays cover less than a voxel: the case that raised
    IndexError in insert_misses) is used as it is: a warning, and no configuration called
    free where nothing is known."""
    scan = _floor_xyz(tmp_path / "floor.pcd", scale=1.0, station=True)
    csv = tmp_path / "q.csv"
    csv.write_text("swing2\n0\n")
    args = ["collide", "--env", scan, "--configs", csv, "--unit", "mm", "--json"]
    code, out, err = run(args, capsys)
    assert code == 2 and "--force" in one_error_line(err)
    code, out, err = run([*args, "--force"], capsys)
    assert code in (0, 1) and "Traceback" not in err, err
    assert "implausible" in err or "plausible range" in err
    d = json.loads(out)
    assert d["n_configs"] == 1


def test_cad_mesh_in_the_wrong_unit_stops_plan(tmp_path, capsys):
    """A CAD mesh given ``unit: mm`` (a 5 mm bench) used to plan "ok"; it is an error naming
    the file, and ``force: true`` lets it through."""
    body = BENCH.read_text().replace(
        "{file: bench_room.obj}", f"{{file: {BENCH.parent / 'bench_room.obj'}, unit: mm}}"
    )
    act = _activity(tmp_path, body)
    code, out, err = run(["plan", act, "-o", tmp_path / "out", "--json"], capsys)
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert "bench_room.obj" in line and "unit='mm'" in line
    assert not (tmp_path / "out" / "plan.json").exists()


def test_placement_force_must_be_a_bool():
    from flexdrake.errors import SpecError
    from flexdrake.scans.placement import Placement

    with pytest.raises(SpecError, match=r"Placement\.force"):
        Placement(force="yes").validate()


# --- case 10: collide --unknown free warns -------------------------------------------------


def test_collide_unknown_free_warns(tmp_path, capsys):
    scan = _floor_xyz(tmp_path / "floor.pcd", station=True)
    csv = tmp_path / "q.csv"
    csv.write_text("swing2\n0\n")
    args = ["collide", "--env", scan, "--configs", csv, "--json", "--unknown", "free"]
    code, out, err = run(args, capsys)
    assert code in (0, 1), err
    d = json.loads(out)
    assert any("unknown='free'" in w for w in d["warnings"])
    assert "flexdrake: warning: unknown='free'" in err


def test_misses_in_a_room_smaller_than_a_voxel():
    """A scan read in the wrong unit and forced (a 5 mm room): every no-return ray stops
    within a voxel of the station, so no ray clears anything (this raised IndexError in
    ``insert_misses``); the map stays unknown around it, never free."""
    from flexdrake.occupancy.map import FREE, OccupancyConfig, OccupancyMap
    from flexdrake.scans import PointCloud

    rng = np.random.default_rng(24)
    station = np.array([0.001, 0.002, 0.0015])
    pts = rng.uniform(0.0, 0.005, (500, 3))
    dirs = rng.normal(size=(300, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    cloud = PointCloud(points=pts, scanner_position_W=station, miss_directions=dirs, source="t")
    m = OccupancyMap(OccupancyConfig(resolution_m=0.05, miss_range_m=4.0))
    m.insert_cloud(cloud)
    assert m.insert_misses(station, dirs) == len(dirs)
    lo, hi = m.bounds
    g = m.grid(station - 1.0, station + 1.0)
    far = station + dirs * 0.5
    assert not np.any(g.classify(far) == FREE)
    assert np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))


# --- case 12: bad values ----------------------------------------------------------------


@pytest.mark.parametrize(
    "args, word",
    [
        (["teleop", "--port", "99999"], "--port 99999"),
        (["teleop", "--port", "-1"], "--port -1"),
        (["teleop", "--duration", "-1"], "--duration"),
        (["mirror", "--listen", "127.0.0.1:0", "--duration", "-1"], "--duration -1"),
        (["mirror", "--listen", "127.0.0.1:0", "--duration", "nan"], "--duration nan"),
        (["mirror", "--listen", "127.0.0.1:0", "--duration", "0"], "--duration 0"),
        (["mirror", "--listen", "127.0.0.1:0", "--port", "70000"], "--port 70000"),
    ],
)
def test_bad_session_values_are_one_line(args, word, capsys):
    code, out, err = run(args, capsys)
    assert code == 2 and out == ""
    assert word in one_error_line(err)


# --- also seen: outputs checked first; a BOM; the ops file before the world -------------


def _read_only(path: Path) -> Path:
    path.write_text("keep\n")
    path.chmod(0o444)
    return path


def test_read_only_outputs_stop_before_the_work(tmp_path, capsys):
    """Each command names the read-only output before it reads anything else: the activity
    given here does not even exist, so an error about it would mean the work had started."""
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    missing = tmp_path / "nope.yaml"
    rec = _read_only(tmp_path / "rec.csv")
    ops = tmp_path / "ops.csv"
    ops.write_text("part,amount,unit,duration_s,note\nwait,,,1,\n")
    for name, args in (
        ("plan.json", ["plan", missing, "-o", out_dir]),
        ("manual.json", ["manual", ops, "--activity", missing, "-o", out_dir]),
        ("compare.json", ["compare", missing, "-o", out_dir]),
        ("rec.csv", ["teleop", "--activity", missing, "--record", rec]),
        ("rec.csv", ["mirror", "--listen", "127.0.0.1:0", "--activity", missing, "--record", rec]),
    ):
        target = rec if name == "rec.csv" else _read_only(out_dir / name)
        code, out, err = run(args, capsys)
        assert code == 2 and out == ""
        line = one_error_line(err)
        assert "read-only" in line and str(target) in line, line
        assert target.read_text() == "keep\n"
        if target.parent == out_dir:
            target.chmod(0o644)
            target.unlink()


def test_check_writable_creates_nothing(tmp_path):
    from flexdrake.config import check_writable
    from flexdrake.errors import InputError

    deep = tmp_path / "a" / "b" / "c.json"
    check_writable(deep)
    assert not (tmp_path / "a").exists()
    (tmp_path / "f").write_text("")
    with pytest.raises(InputError, match="not a folder"):
        check_writable(tmp_path / "f" / "x.json")
    with pytest.raises(InputError, match="is a folder"):
        check_writable(tmp_path)


def test_manual_csv_with_a_bom_is_read(tmp_path):
    from flexdrake.manual import load_operations
    from flexdrake.robot.operations import parts_table

    parts = parts_table(4)
    text = "part,amount,unit,duration_s,note\nswing2,10,deg,,\nwait,,,2,\n"
    plain, bom = tmp_path / "a.csv", tmp_path / "b.csv"
    plain.write_text(text)
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert [o.to_dict() for o in load_operations(bom, parts)] == [
        o.to_dict() for o in load_operations(plain, parts)
    ]
    bad = tmp_path / "c.csv"
    bad.write_bytes(b"part,amount\n\xff\xfe\n")
    with pytest.raises(Exception, match="not UTF-8"):
        load_operations(bad, parts)


@pytest.mark.parametrize("cmd", ["manual", "compare"])
def test_the_ops_file_is_checked_before_the_world(tmp_path, capsys, cmd):
    """The activity's room file is not a mesh: when the operation file's error comes out,
    it was checked before the world was built (which would have failed on the room)."""
    (tmp_path / "room.obj").write_text("not a mesh\n")
    steps = "steps:\n  - {name: w, kind: wait, seconds: 1}\n"
    act = _activity(tmp_path, "environment:\n  - {file: room.obj}\n" + steps)
    ops = tmp_path / "ops.csv"
    ops.write_text("part,amount,unit,duration_s,note\nwait,,,1e9,\n")
    args = [ops, "--activity", act] if cmd == "manual" else [act, "--ops", ops]
    code, out, err = run([cmd, *args, "-o", tmp_path / "out"], capsys)
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert "ops.csv, line 2: duration_s" in line and "100000" in line


# --- case 4: a huge wait, memory bounded --------------------------------------------------


def test_a_run_longer_than_its_sample_bound_is_an_error_before_allocating():
    """The dense sampler (``sample``, for tests and small runs): two waits of 9,000 s each
    are 1.8 x 10^6 samples, more than a run may hold; the error comes before the (n, nq)
    array is made. The simulation's ``knots`` keeps 4 rows of that run (it never moves,
    tests/test_manual_still.py). A crawler drive of 10^9 m is an error in both."""
    from flexdrake.errors import InputError
    from flexdrake.manual.console import MAX_SAMPLES, ConsoleConfig, knots, sample, timeline
    from flexdrake.manual.ops import make_operation
    from flexdrake.robot import build, load_spec

    robot = build(load_spec())
    q0 = robot.q_default()
    for ops in (
        [make_operation(robot.parts, part="wait", duration_s=9000.0)] * 2,
        [make_operation(robot.parts, part="crawler_forward", amount=1e9, unit="m")],
    ):
        motions, _, _ = timeline(ops, robot, q0, ConsoleConfig())
        with pytest.raises(InputError, match="a run may hold"):
            sample(motions, q0, 0.01)
        if ops[0].part == "wait":
            assert len(knots(motions, q0, 0.01)[0]) == 4
        else:
            with pytest.raises(InputError, match="a run may last"):
                knots(motions, q0, 0.01)
    ok = [make_operation(robot.parts, part="wait", duration_s=5.0)]
    t, Q = sample(timeline(ok, robot, q0, ConsoleConfig())[0], q0, 0.01)
    assert len(t) == 501 <= MAX_SAMPLES and np.all(Q == q0)
    with pytest.raises(InputError, match="at most 100000 s"):
        make_operation(robot.parts, part="wait", duration_s="1e9")


# --- case 1: a held object larger than the room -------------------------------------------


@pytest.mark.parametrize(
    "kind, dims",
    [("cylinder", (10.0, 20.0)), ("box", (30.0, 30.0, 30.0)), ("cylinder", (1.0, 2.0))],
)
def test_large_sphere_trees_are_bounded_and_contain_the_shape(kind, dims):
    """A room-sized held object: the tree stays within its node budget, and still contains
    the shape (every surface sample lies in a leaf sphere), so it is never called free where
    it is not; its leaves' overshoot is what the coarser budget allows."""
    from scipy.spatial import cKDTree

    from flexdrake.world.shapes import RobotShape, surface_samples
    from flexdrake.world.spheres import MAX_NODES, build_sphere_tree

    s = RobotShape("held", 0, "hand", kind, dims, np.eye(3), np.zeros(3))
    tree = build_sphere_tree([s], 0.01, 0.15)
    assert len(tree.radius) <= 1.3 * MAX_NODES
    leaves = np.flatnonzero(tree.leaf)
    c, r = tree.centre_L[leaves], tree.radius[leaves]
    pts, _ = surface_samples(kind, dims, max(dims) / 60)
    near = cKDTree(c).query_ball_point(pts, r.max() + 1e-9)
    for p, idx in zip(pts, near, strict=True):
        idx = np.asarray(idx, int)
        assert np.any(np.linalg.norm(c[idx] - p, axis=1) <= r[idx] + 1e-9)


def test_robot_sphere_trees_keep_their_full_accuracy():
    """The budget leaves robot-sized shapes alone: every robot shape keeps the requested leaf
    overshoot (the trees are the ones built before the budget)."""
    from flexdrake.world.spheres import tree_budget

    for kind, dims in (("box", (1.288, 0.38, 0.485)), ("box", (1.4, 0.25, 0.35)),
                       ("box", (1.288, 0.9, 0.04)), ("cylinder", (0.3, 0.15)),
                       ("capsule", (0.12, 1.2)), ("cylinder", (0.139, 0.2))):  # fmt: skip
        assert tree_budget(kind, dims, 0.01, 0.4) == (0.01, 0.4, False)


def _bench_world():
    from flexdrake.planning import Activity, load_world

    return load_world(Activity.load(BENCH))


def test_a_held_object_larger_than_the_room_is_an_error_at_once():
    from flexdrake.errors import InputError
    from flexdrake.world.held import HeldObject, with_held

    robot, _, world = _bench_world()
    q = robot.q_default()
    with pytest.raises(InputError, match="cannot fit"):
        with_held(world, HeldObject.cylinder(robot, q, 10.0, 20.0))
    held = with_held(world, HeldObject.cylinder(robot, q, 0.139, 0.2))  # the example's cone
    assert len(held.tree.radius) < 20000


def test_plan_with_a_held_object_larger_than_the_room_exits_2(tmp_path, capsys):
    body = BENCH.read_text().replace(
        "{file: bench_room.obj}", f"{{file: {BENCH.parent / 'bench_room.obj'}}}"
    )
    body = body.replace(
        "  - {name: home,",
        "  - {name: grasp, kind: grip, width_m: 0.05, hold: {radius_m: 10, height_m: 20}}\n"
        "  - {name: lift, kind: move_tcp, delta_m: [0, 0, 0.3]}\n  - {name: home,",
    )
    act = _activity(tmp_path, body)
    code, out, err = run(["plan", act, "-o", tmp_path / "o", "--no-html", "--json"], capsys)
    assert code == 2 and out == ""
    assert "cannot fit" in one_error_line(err)
    assert not (tmp_path / "o" / "plan.json").exists()


# --- case 8: compare --ops that do not do the activity --------------------------------------


def test_compare_with_ops_that_miss_the_targets_is_infeasible(tmp_path, capsys):
    """One wait of 1 s for the bench activity: not "manual is 11 times faster" but
    infeasible, naming the first step it missed; no ratio. The derived sequence, given back
    as an operation file, does every step (status ok)."""
    ops = tmp_path / "ops.csv"
    ops.write_text("part,amount,unit,duration_s,note\nwait,,,1,\n")
    args = ["compare", BENCH, "--no-figures", "--no-html", "--json"]
    code, out, err = run([*args, "--ops", ops, "-o", tmp_path / "a"], capsys)
    assert code == 1, err
    d = json.loads(out)
    assert d["status"] == "infeasible" and d["plan_status"] == "ok"
    assert d["manual_status"] == "infeasible" and d["ratio"] is None
    assert "swing_out" in d["reason"] and "swing2" in d["reason"]
    assert [m["step"] for m in d["manual_missed"]] == ["swing_out", "above"]
    # the manual duration of this comparison is refused by the schedule
    sched = tmp_path / "s.csv"
    sched.write_text("id,name,duration_h,predecessors\nA,a,1,\n")
    code, _, err = run(
        ["schedule", "update", sched, "--set", f"A={tmp_path / 'a' / 'compare.json'}:manual"],
        capsys,
    )
    assert code == 2 and "infeasible" in one_error_line(err)
    code, out, err = run([*args, "-o", tmp_path / "b"], capsys)
    assert code == 0, err
    derived = tmp_path / "b" / "manual_ops.csv"
    code, out, err = run([*args, "--ops", derived, "-o", tmp_path / "c"], capsys)
    assert code == 0, err
    d = json.loads(out)
    assert d["status"] == "ok" and d["manual_missed"] == [] and d["ratio"] > 0


# --- view of an infeasible plan --------------------------------------------------------------


def test_view_of_an_infeasible_plan_says_so_and_where(tmp_path, capsys):
    body = BENCH.read_text().replace(
        "{file: bench_room.obj}", f"{{file: {BENCH.parent / 'bench_room.obj'}}}"
    )
    act = _activity(tmp_path, body.replace("[2.3, 0.0, 0.5]", "[20.0, 0.0, 0.5]"))
    code, _, err = run(["plan", act, "-o", tmp_path / "p", "--no-html", "--json"], capsys)
    assert code == 1, err
    html = tmp_path / "v.html"
    code, out, err = run(["view", tmp_path / "p" / "plan.json", "-o", html, "--json"], capsys)
    assert code == 1, err
    d = json.loads(out)
    assert d["status"] == "infeasible" and "'above'" in d["reason"]
    assert "infeasible" in err and html.is_file()


# --- case 9: mirror marks postures beyond the limits --------------------------------------


def test_mirror_counts_and_records_states_beyond_the_limits(tmp_path):
    import socket
    import threading
    import time

    import trimesh

    from flexdrake.cli.mirror import MirrorConfig
    from flexdrake.cli.mirror import run as mirror_run

    floor = trimesh.creation.box([6, 6, 0.02])
    floor.apply_translation([0, 0, -0.01])
    room = tmp_path / "floor.stl"
    floor.export(room)
    states = [
        {"t": 0.0, "q": {"swing1": 0.1}},
        {"t": 0.1, "q": {"arm0_qx": 1.2}},  # limit +-0.39 rad
        {"t": 0.2, "q": {"arm0_qx": 0.0, "turn1": 3.1}},  # limit +-2.97 rad
        {"t": 0.3, "q": {"turn1": 0.0, "swing2": 1e308}},
        {"t": 0.4, "q": {"swing2": -0.5}},
    ]
    record = tmp_path / "rec.csv"
    cfg = MirrorConfig(listen="127.0.0.1:0", record=str(record), environment=[str(room)],
                       duration_s=60.0, max_states=len(states))  # fmt: skip
    addr, ready, out = {}, threading.Event(), {}

    def target():
        out["res"] = mirror_run(config=cfg, on_ready=lambda a, m: (addr.update(a=a), ready.set()))

    th = threading.Thread(target=target)
    th.start()
    assert ready.wait(120)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for s in states:
        sock.sendto(json.dumps(s).encode(), addr["a"])
        time.sleep(0.05)
    th.join(60)
    sock.close()
    assert not th.is_alive()
    res = out["res"]
    d = res.to_dict()
    assert d["status"] == "invalid" and d["invalid"] == 3
    assert "arm0_qx" in d["first_invalid"] and "beyond the joint limits" in d["reason"]
    rec = np.loadtxt(record, delimiter=",", skiprows=1)
    header = record.read_text().splitlines()[0].split(",")
    assert header[-1] == "valid" and rec.shape == (len(states), len(header))
    assert rec[:, -1].tolist() == [1.0, 0.0, 0.0, 0.0, 1.0]
    # the clearance is of valid postures only (1e308 never got one)
    assert res.min_clearance_m is None or np.isfinite(res.min_clearance_m)


def test_a_bare_group_shows_its_help(capsys):
    code, out, err = run(["schedule"], capsys)
    assert code == 2 and out == ""
    assert "Commands:" in err and "cpm" in err and not err.startswith("flexdrake: error")


def test_scan_in_the_wrong_unit_stops_plan(tmp_path, capsys):
    act = _activity(
        tmp_path,
        f"environment:\n  - {{file: {SMALL_E57}, unit: mm}}\n"
        "steps:\n  - {name: w, kind: wait, seconds: 1}\n",
    )
    code, out, err = run(["plan", act, "-o", tmp_path / "o", "--json"], capsys)
    assert code == 2 and out == ""
    line = one_error_line(err)
    assert "test_field_small.e57" in line and "probably in m" in line


def test_compare_ops_with_an_infeasible_plan_names_the_plan_not_the_manual(tmp_path, capsys):
    """A plan that is not ok has no goals past its failure: the operations are not checked
    against steps they may not belong to (the verdict is the plan's)."""
    body = BENCH.read_text().replace(
        "{file: bench_room.obj}", f"{{file: {BENCH.parent / 'bench_room.obj'}}}"
    )
    act = _activity(tmp_path, body.replace("[2.3, 0.0, 0.5]", "[20.0, 0.0, 0.5]"))
    ops = tmp_path / "ops.csv"
    ops.write_text("part,amount,unit,duration_s,note\nswing2,30,deg,,step swing_out\n")
    args = ["compare", act, "--ops", ops, "--no-figures", "--no-html", "--json"]
    code, out, err = run([*args, "-o", tmp_path / "o"], capsys)
    assert code == 1, err
    d = json.loads(out)
    assert d["plan_status"] == "infeasible" and d["status"] == "infeasible"
    assert d["manual_missed"] == [] and "plan: step 'above'" in d["reason"]
