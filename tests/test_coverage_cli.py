"""``flexdrake scan coverage``: the click command on a small virtual scan of the occluded
pocket field written as E57 (stations kept) and as XYZ (stations from --station)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from flexdrake.cli.coverage import CoverageOptions, cli, run

ROOM = ["-2.4", "-2.4", "0.0", "2.4", "2.4", "2.0"]
FAST = ["--spacing", "1.0", "--samples", "300"]


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    from flexdrake.scans.e57 import write_e57
    from flexdrake.scans.pocket import pocket_test_field
    from flexdrake.scans.scene import DEFAULT_STATIONS
    from flexdrake.scans.virtual import VirtualScanConfig, scan
    from flexdrake.scans.writers import write

    scene, lo, hi = pocket_test_field()
    clouds = scan(scene, DEFAULT_STATIONS, VirtualScanConfig(target_points=60_000))
    d = tmp_path_factory.mktemp("coverage")
    e57 = d / "pocket.e57"
    write_e57(e57, clouds)
    xyz = d / "one.xyz"
    write(xyz, clouds[1])
    return {"e57": e57, "xyz": xyz, "lo": lo, "hi": hi, "clouds": clouds}


@pytest.mark.slow
def test_json_report_of_the_room(scans):
    runner = CliRunner()
    res = runner.invoke(cli, [str(scans["e57"]), "--region", *ROOM, *FAST, "--json"])
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert list(d)[:2] == ["status", "reason"] and d["status"] == "ok"
    total = d["free_fraction"] + d["occupied_fraction"] + d["unknown_fraction"]
    assert abs(total - 1.0) < 1e-9
    # the room's middle was seen from three stations: mostly free, some unknown (the pocket,
    # the shadows of the pipes) -- and the stations survived the E57 round trip
    assert d["free_fraction"] > 0.6 and 0.0 < d["unknown_fraction"] < 0.3
    assert len(d["stations_m"]) == 3
    np.testing.assert_allclose(
        sorted(map(tuple, d["stations_m"])),
        sorted(tuple(c.scanner_position_W) for c in scans["clouds"]),
        atol=1e-6,
    )
    assert d["suggested_station_m"] is not None and d["revealed_volume_m3"] > 0


def test_the_unseen_pocket_is_unknown(scans):
    runner = CliRunner()
    # the cavity no station sees is entirely unknown
    lo, hi = scans["lo"] + 0.05, scans["hi"] - np.array([0.05, 0.05, 0.3])
    region = [f"{v}" for v in [*lo, *hi]]
    pocket = json.loads(
        runner.invoke(cli, [str(scans["e57"]), "--region", *region, *FAST, "--json"]).stdout
    )
    assert pocket["status"] == "ok"
    assert pocket["unknown_fraction"] == 1.0 and pocket["free_fraction"] == 0.0
    assert pocket["unknown_volume_m3"] == pytest.approx(float(np.prod(hi - lo)), rel=0.05)


@pytest.mark.slow
def test_table_and_station_for_a_format_without_one(scans):
    runner = CliRunner()
    res = runner.invoke(cli, [str(scans["e57"]), "--region", *ROOM, *FAST])
    assert res.exit_code == 0, res.output
    assert "known free" in res.stdout and "unknown" in res.stdout
    assert "next station" in res.stdout
    # XYZ keeps no station: refused without --station, and with it the same map as the
    # library built from the same cloud and station
    bare = runner.invoke(cli, [str(scans["xyz"]), "--region", *ROOM])
    assert bare.exit_code == 2
    assert "--station" in bare.stderr and len(bare.stderr.strip().splitlines()) == 1
    s = scans["clouds"][1].scanner_position_W
    res = runner.invoke(
        cli, [str(scans["xyz"]), "--region", *ROOM, *FAST, "--station", *map(str, s), "--json"]
    )
    assert res.exit_code == 0, res.output
    one = json.loads(res.stdout)
    e57_only = run(
        config=CoverageOptions(
            scans=[str(scans["e57"])],
            region_m=[float(v) for v in ROOM],
            candidate_spacing_m=1.0,
            samples=300,
        )
    )
    # one station sees less of the room than three
    assert one["unknown_fraction"] > e57_only.unknown_fraction


@pytest.mark.parametrize(
    "args, word",
    [
        (["{tmp}/missing.e57", "--region", *ROOM], "missing.e57"),
        (["{e57}", "--region", "0", "0", "0", "-1", "1", "1"], "region"),
        (["{e57}", "--region", *ROOM, "--resolution", "0"], "resolution"),
        (["{e57}", "--region", *ROOM, "--samples", "0"], "samples"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(scans, args, word, tmp_path):
    args = [a.format(e57=scans["e57"], tmp=tmp_path) for a in args]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("flexdrake: error:") and word in lines[0]
    assert res.stdout == ""
