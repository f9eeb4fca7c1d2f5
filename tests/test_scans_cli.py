"""``flexdrake scan`` end to end through the real entry point."""

import json

import numpy as np

from flexdrake import scans
from flexdrake.cli import main


def test_info_json(shared_scans, capsys):
    assert main(["scan", "info", str(shared_scans / "pump_room.e57"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["total_points"] == 155_201
    (s,) = out["scans"]
    assert s["grid_shape"] == [1074, 345] and "intensity" in s["fields"]
    assert s["scanner_position_m"] == [0.0, 0.0, 0.0]
    assert s["extent_m"] == [round(float(x), 4) for x in np.ptp(scans.read(
        shared_scans / "pump_room.e57").points, axis=0)]  # fmt: skip


def test_info_unit_and_errors(shared_scans, tmp_path, capsys):
    assert main(["scan", "info", str(shared_scans / "milk_carton.pcd"), "--unit", "mm"]) == 0
    captured = capsys.readouterr()
    assert "13704 points" in captured.out and "warning" in captured.err  # 0.25 mm "carton"
    assert main(["scan", "info", str(tmp_path / "missing.e57")]) == 2
    assert "missing.e57: file not found" in capsys.readouterr().err


def test_virtual_convert_merge(tmp_path, capsys):
    scan = tmp_path / "field.e57"
    glb = tmp_path / "field.glb"
    args = ["scan", "virtual", "--points", "20000", "--seed", "4", "--out", str(scan)]
    assert main([*args, "--scene-out", str(glb), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["points"] == 20000 and len(summary["per_station"]) == 3
    clouds = scans.read_scans(scan)
    assert sum(len(c) for c in clouds) == 20000
    assert {"floor", "rubble", "marker", "valve"} <= set(scans.scene.read_scene(glb))
    # convert keeps the points; a bad output extension fails cleanly, leaving nothing
    assert main(["scan", "convert", str(scan), str(tmp_path / "field.xyz")]) == 0
    assert len(scans.read(tmp_path / "field.xyz")) == 20000
    assert main(["scan", "convert", str(scan), str(tmp_path / "field.obj")]) == 2
    assert not (tmp_path / "field.obj").exists()
    # the stations' poses are exact: ICP moves them little even on this sparse scan
    merged = tmp_path / "merged.ply"
    capsys.readouterr()
    assert main(["scan", "merge", str(scan), "--out", str(merged), "--icp", "--voxel", "0.05",
                 "--json"]) == 0  # fmt: skip
    report = json.loads(capsys.readouterr().out)
    assert report["points"] == 20000 and len(scans.read(merged)) == 20000
    for s in report["scans"]:
        T = np.array(s["correction"])
        assert np.abs(T[:3, 3]).max() < 0.02 and np.abs(T[:3, :3] - np.eye(3)).max() < 0.02
