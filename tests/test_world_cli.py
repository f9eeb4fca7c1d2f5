"""``flexdrake collide``: CSV in, JSON out, named errors."""

from __future__ import annotations

import json

import numpy as np
import trimesh

from flexdrake.cli import main


def _room(path):
    """A 4 m x 4 m floor slab with one wall at x = 2 (an OBJ file)."""
    floor = trimesh.creation.box(extents=[4.0, 4.0, 0.2])
    floor.apply_translation([0, 0, -0.1])
    wall = trimesh.creation.box(extents=[0.1, 4.0, 2.0])
    wall.apply_translation([2.05, 0, 1.0])
    trimesh.util.concatenate([floor, wall]).export(path)


def test_collide_json_rows_in_order(tmp_path, capsys):
    env = tmp_path / "room.obj"
    _room(env)
    csv = tmp_path / "q.csv"
    # row 0: arm raised, clear of the wall; row 1: arm straight along +x into the wall
    csv.write_text("swing2,crawler_x\n-0.6,-0.5\n0.0,0.0\n")
    rc = main(["collide", "--env", str(env), "--configs", str(csv), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["row"] for r in out] == [0, 1]
    assert out[0]["colliding"] is False and out[1]["colliding"] is True
    assert any(c["other"] == "room" and c["kind"] == "environment" for c in out[1]["contacts"])
    for r in out:
        assert set(r) >= {"colliding", "min_clearance_m", "contacts"}
    # the exact verifier gives the same verdicts
    rc = main(["collide", "--env", str(env), "--configs", str(csv), "--exact", "--json"])
    exact = json.loads(capsys.readouterr().out)
    assert [r["colliding"] for r in exact] == [False, True]
    assert np.isfinite(exact[1]["min_clearance_m"])


def test_collide_bad_inputs_exit_2(tmp_path, capsys):
    env = tmp_path / "room.obj"
    _room(env)
    bad_col = tmp_path / "bad.csv"
    bad_col.write_text("swing2,elbow\n0,0\n")
    assert main(["collide", "--env", str(env), "--configs", str(bad_col)]) == 2
    assert "elbow" in capsys.readouterr().err
    nan = tmp_path / "nan.csv"
    nan.write_text("swing2\nnan\n")
    assert main(["collide", "--env", str(env), "--configs", str(nan)]) == 2
    assert "not finite" in capsys.readouterr().err
    empty = tmp_path / "empty.stl"
    empty.write_bytes(b"")
    good = tmp_path / "q.csv"
    good.write_text("swing2\n0\n")
    assert main(["collide", "--env", str(empty), "--configs", str(good)]) == 2
    assert "empty" in capsys.readouterr().err
