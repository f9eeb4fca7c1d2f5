"""``flexdrake collide``: CSV in, one result shape out, honest verdicts, named errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from flexdrake.cli import main
from flexdrake.cli.collide import cli as collide_cli

REPO = Path(__file__).resolve().parents[1]


def _room(path, scale=1.0):
    """A 4 m x 4 m floor slab with one wall at x = 2 (an OBJ file, in 1/scale m units)."""
    floor = trimesh.creation.box(extents=[4.0, 4.0, 0.2])
    floor.apply_translation([0, 0, -0.1])
    wall = trimesh.creation.box(extents=[0.1, 4.0, 2.0])
    wall.apply_translation([2.05, 0, 1.0])
    room = trimesh.util.concatenate([floor, wall])
    room.apply_scale(scale)
    room.export(path)


@pytest.fixture(scope="module")
def coarse(tmp_path_factory):
    """A WorldConfig YAML with a coarser field (faster builds; verdicts stay conservative)."""
    path = tmp_path_factory.mktemp("cfg") / "world.yaml"
    path.write_text("grid_m: 0.05\n")
    return str(path)


def _collide(args, capsys):
    """Run the command itself (its exit code) and parse its JSON stdout."""
    rc = collide_cli.main(args=[*args, "--json"], standalone_mode=False)
    return rc, json.loads(capsys.readouterr().out)


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    path = tmp_path_factory.mktemp("room") / "room.obj"
    _room(path)
    return path


def test_collide_json_rows_in_order(room, coarse, tmp_path, capsys):
    csv = tmp_path / "q.csv"
    # row 0: arm raised, clear of the wall; row 1: arm straight along +x into the wall
    csv.write_text("swing2,crawler_x\n-0.6,-0.5\n0.0,0.0\n")
    rc, out = _collide(["--env", str(room), "--configs", str(csv), "--config", coarse], capsys)
    assert rc == 1  # a row collides
    assert out["status"] == "colliding" and out["n_colliding"] == 1 and out["n_free"] == 1
    rows = out["rows"]
    assert [r["row"] for r in rows] == [0, 1]
    assert [r["status"] for r in rows] == ["ok", "colliding"]
    assert any(c["other"] == "room" and c["kind"] == "environment" for c in rows[1]["contacts"])
    for r in rows:
        assert list(r)[:4] == ["row", "name", "status", "reason"]
        assert {"env_clearance_m", "self_clearance_m", "self_clearance_is_bound"} <= set(r)
    # the exact verifier gives the same verdicts
    rc, exact = _collide(
        ["--env", str(room), "--configs", str(csv), "--exact", "--config", coarse], capsys
    )
    assert [r["status"] for r in exact["rows"]] == ["ok", "colliding"]
    assert np.isfinite(exact["rows"][1]["min_clearance_m"])
    # only free rows: exit 0
    free = tmp_path / "free.csv"
    free.write_text("swing2,crawler_x\n-0.6,-0.5\n")
    rc, out = _collide(["--env", str(room), "--configs", str(free), "--config", coarse], capsys)
    assert rc == 0 and out["status"] == "ok" and out["reason"] == ""


def test_beyond_the_limits_is_never_free(room, coarse, tmp_path, capsys):
    """Issue 11: arm0_qy = 5 rad, grip = -0.5 m, suspension = 2 m and degrees typed into a
    radian column were called free. Each stands in free space (arm raised, away from the
    wall), so only the limits can make them not free."""
    csv = tmp_path / "q.csv"
    csv.write_text(
        "name,crawler_x,swing2,arm0_qy,grip,suspension,swing1\n"
        "fine,-0.5,-0.6,0,0.1,0,0\n"
        "bend,-0.5,-0.6,5,0.1,0,0\n"
        "grip,-0.5,-0.6,0,-0.5,0,0\n"
        "suspension,-0.5,-0.6,0,0.1,2,0\n"
        "degrees,-0.5,-0.6,0,0.1,0,45\n"
    )
    rc, out = _collide(["--env", str(room), "--configs", str(csv), "--config", coarse], capsys)
    assert rc == 1 and out["status"] == "invalid" and out["n_invalid"] == 4
    rows = {r["name"]: r for r in out["rows"]}
    assert rows["fine"]["status"] == "ok"
    for name, position, value, limit in (
        ("bend", "arm0_qy", "5 rad", "22.5"),
        ("grip", "grip", "-0.5 m", "0.2"),
        ("suspension", "suspension", "2 m", "0.15"),
        ("degrees", "swing1", "45 rad", "60"),
    ):
        r = rows[name]
        assert r["status"] == "invalid", name
        (problem,) = r["limit_problems"]
        assert position in problem and value in problem and limit in problem, problem
        assert r["limit_violation"] > 0
    assert "swing1_deg" in rows["degrees"]["reason"]  # the hint for degrees in radians
    # the same through the whole command line (human output): exit 1, the unit named
    assert main(["collide", "--env", str(room), "--configs", str(csv), "--config", coarse]) in (
        0,
        1,
    )
    text = capsys.readouterr().out
    assert "invalid" in text and "deg" in text


def test_degree_columns_are_converted(room, coarse, tmp_path, capsys):
    rad = tmp_path / "rad.csv"
    deg = tmp_path / "deg.csv"
    rad.write_text(f"crawler_x,swing2,swing3\n-0.5,{math.radians(-35)},{math.radians(20)}\n")
    deg.write_text("crawler_x,swing2_deg,swing3_deg\n-0.5,-35,20\n")
    _, a = _collide(["--env", str(room), "--configs", str(rad), "--config", coarse], capsys)
    _, b = _collide(["--env", str(room), "--configs", str(deg), "--config", coarse], capsys)
    ra, rb = a["rows"][0], b["rows"][0]
    assert ra["status"] == rb["status"] == "ok"
    assert rb["env_clearance_m"] == pytest.approx(ra["env_clearance_m"], abs=1e-9)
    for text, word in (
        ("crawler_x_deg\n1\n", "length"),
        ("swing2,swing2_deg\n0,0\n", "twice"),
        ("elbow_deg\n0\n", "unknown"),
    ):
        bad = tmp_path / "bad.csv"
        bad.write_text(text)
        assert main(["collide", "--env", str(room), "--configs", str(bad)]) == 2
        assert word in capsys.readouterr().err


def test_unit_scales_the_environment(coarse, tmp_path, capsys):
    """The same room written in millimetres gives the same verdicts with --unit mm."""
    room_m, room_mm = tmp_path / "m.obj", tmp_path / "mm.obj"
    _room(room_m)
    _room(room_mm, scale=1000.0)
    csv = tmp_path / "q.csv"
    csv.write_text("swing2,crawler_x\n-0.6,-0.5\n0.0,0.0\n")
    _, a = _collide(["--env", str(room_m), "--configs", str(csv), "--config", coarse], capsys)
    _, b = _collide(
        ["--env", str(room_mm), "--configs", str(csv), "--unit", "mm", "--config", coarse], capsys
    )
    assert [r["status"] for r in b["rows"]] == [r["status"] for r in a["rows"]]
    assert b["rows"][0]["env_clearance_m"] == pytest.approx(a["rows"][0]["env_clearance_m"], 1e-3)
    assert b["unit"] == "mm"


def test_far_robot_is_free_but_warned(room, coarse, tmp_path, capsys):
    csv = tmp_path / "q.csv"
    csv.write_text("crawler_x,swing2\n1000000,-0.6\n")
    rc, out = _collide(["--env", str(room), "--configs", str(csv), "--config", coarse], capsys)
    assert rc == 0 and out["rows"][0]["status"] == "ok"
    assert out["rows"][0]["env_clearance_m"] > 9.9e5  # uncapped
    assert any("outside the environment's bounds" in w for w in out["warnings"])
    assert main(["collide", "--env", str(room), "--configs", str(csv), "--config", coarse]) == 0
    err = capsys.readouterr().err
    assert "outside the environment's bounds" in err


def test_collide_bad_inputs_exit_2(room, tmp_path, capsys):
    bad_col = tmp_path / "bad.csv"
    bad_col.write_text("swing2,elbow\n0,0\n")
    assert main(["collide", "--env", str(room), "--configs", str(bad_col)]) == 2
    assert "elbow" in capsys.readouterr().err
    nan = tmp_path / "nan.csv"
    nan.write_text("swing2\nnan\n")
    assert main(["collide", "--env", str(room), "--configs", str(nan)]) == 2
    assert "not finite" in capsys.readouterr().err
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    good = tmp_path / "q.csv"
    good.write_text("swing2\n0\n")
    assert main(["collide", "--env", str(empty), "--configs", str(good)]) == 2
    assert "empty" in capsys.readouterr().err
    assert main(["collide", "--env", str(room), "--configs", str(good), "--unit", "yd"]) == 2
    cfg = tmp_path / "world.yaml"
    cfg.write_text("margin_m: -1\n")
    assert main(["collide", "--env", str(room), "--configs", str(good), "--config", str(cfg)]) == 2
    assert "WorldConfig.margin_m = -1" in capsys.readouterr().err


@pytest.mark.slow
def test_the_readme_example_runs(capsys):
    """The documented example: the committed test-field scan and examples/configs.csv."""
    env = REPO / "scans" / "test_field_small.e57"
    configs = REPO / "examples" / "configs.csv"
    rc, out = _collide(["--env", str(env), "--configs", str(configs)], capsys)
    assert rc == 1
    status = {r["name"]: r["status"] for r in out["rows"]}
    assert status == {
        "transport": "ok",
        "arm_raised_turned": "ok",
        "hand_in_the_floor": "colliding",
        "bend_beyond_limit": "invalid",
        "degrees_in_radian_column": "invalid",
    }


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build

    return build()


def test_config_csv_reader_never_crashes(robot, tmp_path_factory):
    """Random bytes, truncations, NaN/inf and huge values: a table or a FlexdrakeError."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from flexdrake.errors import FlexdrakeError
    from flexdrake.world.configs import read_config_table

    folder = tmp_path_factory.mktemp("fuzz")
    good = "name,swing1_deg,crawler_x,grip\nrow,10,0.5,0.1\n"
    cells = st.one_of(
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.sampled_from(["", "nan", "-inf", "1e308", "1e-320", "abc", "10,", '"', "\x00"]),
    )
    header = st.lists(
        st.sampled_from(["swing1", "swing1_deg", "crawler_x", "crawler_x_deg", "name", "x"]),
        min_size=1,
        max_size=4,
    )

    @settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
    @given(
        data=st.one_of(
            st.binary(max_size=200),
            st.integers(0, len(good)).map(lambda n: good[:n].encode()),
            st.tuples(header, st.lists(cells, max_size=4)).map(
                lambda hc: (",".join(hc[0]) + "\n" + ",".join(hc[1]) + "\n").encode("utf-8")
            ),
        )
    )
    def check(data):
        path = folder / "q.csv"
        path.write_bytes(data)
        try:
            table = read_config_table(path, robot)
        except FlexdrakeError:
            return
        assert table.Q.shape[1] == robot.nq and np.isfinite(table.Q).all()

    check()


def test_transform_and_crop_place_the_room(coarse, tmp_path, capsys):
    """Issue 11 §3: --transform puts a room given in another frame into the robot's frame
    (same verdicts as the room in place), --crop keeps only a box (the wall cut away)."""
    placed, moved = tmp_path / "placed.obj", tmp_path / "moved.obj"
    _room(placed)
    room = trimesh.load(placed, force="mesh")
    room.apply_translation([5.0, 0.0, 0.0])
    room.export(moved)
    csv = tmp_path / "q.csv"
    csv.write_text("swing2,crawler_x\n-0.6,-0.5\n0.0,0.0\n")
    base = ["--configs", str(csv), "--config", coarse]
    _, a = _collide(["--env", str(placed), *base], capsys)
    _, b = _collide(["--env", str(moved), *base, "--transform", "-5", "0", "0", "0"], capsys)
    assert [r["status"] for r in a["rows"]] == ["ok", "colliding"]
    assert [r["status"] for r in b["rows"]] == ["ok", "colliding"]
    assert b["rows"][1]["env_clearance_m"] == pytest.approx(
        a["rows"][1]["env_clearance_m"], abs=1e-6
    )
    crop = ["--crop", "-3", "-3", "-1", "1.9", "3", "3"]
    _, c = _collide(["--env", str(placed), *base, *crop], capsys)
    assert [r["status"] for r in c["rows"]] == ["ok", "ok"]
