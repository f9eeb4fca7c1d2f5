"""Issue 11 §2, §4, §5: bad inputs give one line and exit code 2, never garbage, a traceback or
a replaced output; a poor result exits 1. Run through the real entry point (in-process
``main`` or a subprocess where the terminal output itself is the property)."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from flexdrake import scans
from flexdrake.cli import main
from flexdrake.config import load_typed, write_atomic
from flexdrake.errors import InputError, SpecError

REPO = Path(__file__).resolve().parents[1]
SMALL_E57 = REPO / "scans" / "test_field_small.e57"


def run(*args, cwd=REPO):
    """The CLI in a subprocess: (exit code, stdout, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.run(
        [sys.executable, "-m", "flexdrake", *map(str, args)],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=300,
    )
    return p.returncode, p.stdout, p.stderr


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("flexdrake: error: "), err
    assert "Traceback" not in err
    return lines[0]


# --- §2 non-finite coordinates, in every format ----------------------------------------


POINTS = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.5], [np.inf, 0.0, 1.0], [0.0, 1.0, np.nan],
                   [2.0, 1.5, 1.0], [-np.inf, 2.0, 2.0]])  # fmt: skip
FINITE = POINTS[np.isfinite(POINTS).all(axis=1)]


def _ascii_ply(path):
    head = f"ply\nformat ascii 1.0\nelement vertex {len(POINTS)}\n"
    head += "property float x\nproperty float y\nproperty float z\nend_header\n"
    body = "".join(" ".join(repr(float(v)) for v in p) + "\n" for p in POINTS)
    path.write_text(head + body.replace("inf", "inf"))


def _binary_ply(path):
    head = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(POINTS)}\n"
    head += "property double x\nproperty double y\nproperty double z\nend_header\n"
    path.write_bytes(head.encode() + b"".join(struct.pack("<3d", *p) for p in POINTS))


def _ascii_pcd(path):
    head = (
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
        f"WIDTH {len(POINTS)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
        f"POINTS {len(POINTS)}\nDATA ascii\n"
    )
    path.write_text(head + "".join(" ".join(str(v) for v in p) + "\n" for p in POINTS))


def _xyz(path):
    path.write_text("".join(" ".join(str(v) for v in p) + "\n" for p in POINTS))


def _pts(path):
    path.write_text(
        f"{len(POINTS)}\n" + "".join(f"{p[0]} {p[1]} {p[2]} 0.5 1 2 3\n" for p in POINTS)
    )


@pytest.mark.parametrize(
    ("name", "make"),
    [("a.ply", _ascii_ply), ("b.ply", _binary_ply), ("a.pcd", _ascii_pcd), ("a.xyz", _xyz),
     ("a.pts", _pts)],
)  # fmt: skip
def test_non_finite_points_dropped_and_counted(tmp_path, name, make):
    # (E57: pye57 cannot write NaN points; E57 reading drops them the same way, see
    # test_inputs_properties for random E57 content)
    path = tmp_path / name
    make(path)
    with pytest.warns(scans.DroppedPointsWarning, match=f"dropped 3 of {len(POINTS)}"):
        cloud = scans.read(path)
    np.testing.assert_allclose(cloud.points, FINITE, rtol=1e-6)  # the same points, in order
    assert cloud.dropped == 3


def test_ascii_ply_with_inf_through_the_cli(tmp_path):
    path = tmp_path / "inf.ply"
    _ascii_ply(path)
    code, out, err = run("scan", "info", path, "--json", "--no-floor")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["total_points"] == 3 and summary["dropped_invalid"] == 3
    assert summary["scans"][0]["max_m"] == [2.0, 1.5, 1.0]
    assert "dropped 3 of 6" in err and "state plane" not in err


def test_garbage_coordinates_do_not_blame_a_unit(tmp_path):
    path = tmp_path / "huge.xyz"
    path.write_text("0 0 0\n1 0 0\n3e35 1 1\n")
    with pytest.warns(UserWarning, match="not plausible for a scan in any unit") as record:
        scans.read(path)
    text = " ".join(str(w.message) for w in record)
    assert "state plane" not in text and "pass unit" not in text


def test_far_cloud_warns_georeferenced(tmp_path):
    path = tmp_path / "far.xyz"
    rng = np.random.default_rng(0)
    np.savetxt(path, np.add(rng.uniform(0, 5, (100, 3)), [5e5, 4e6, 100.0]))
    with pytest.warns(UserWarning, match="km from the origin"):
        scans.read(path)


@pytest.mark.parametrize("count", ["-5", "0"])
def test_virtual_points_must_be_positive(tmp_path, count, capsys):
    out = tmp_path / "v.e57"
    assert main(["scan", "virtual", "--points", count, "-o", str(out)]) == 2
    assert "--points" in capsys.readouterr().err
    assert not out.exists()


# --- §4 crashes and tracebacks -------------------------------------------------------------


def _two_clouds(tmp_path, shift=(0.0, 0.0, 0.0)):
    rng = np.random.default_rng(1)
    pts = rng.uniform(0, 3, (4000, 3))
    pts[:, 2] *= 0.01  # a floor patch with some relief
    a, b = tmp_path / "a.pcd", tmp_path / "b.pcd"
    scans.write(a, scans.PointCloud(pts))
    scans.write(b, scans.PointCloud(pts[::2] + shift))
    return a, b


def test_merge_without_icp_writes_and_reports(tmp_path, capsys):
    a, b = _two_clouds(tmp_path)
    out = tmp_path / "X.ply"
    assert main(["scan", "merge", str(a), str(b), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["status"] == "ok" and report["refined"] is False
    assert report["points"] == 6000 and len(scans.read(out)) == 6000
    assert [s["fitness_after"] for s in report["scans"]] == [None, None]


def test_merge_failure_leaves_the_old_output(tmp_path, capsys):
    a, _ = _two_clouds(tmp_path)
    out = tmp_path / "X.ply"
    out.write_bytes(b"precious")
    bad = tmp_path / "bad.pcd"
    bad.write_text("not a pcd\n")
    assert main(["scan", "merge", str(a), str(bad), "-o", str(out)]) == 2
    assert out.read_bytes() == b"precious"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".X.ply")]


def test_poor_merge_exits_one(tmp_path, capsys):
    a, b = _two_clouds(tmp_path, shift=(40.0, 0.0, 0.0))  # no overlap at all
    out = tmp_path / "X.ply"
    code = main(["scan", "merge", str(a), str(b), "-o", str(out), "--icp", "--json"])
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert code == 1 and report["status"] == "failed"
    assert report["scans"][1]["fitness_after"] < 0.3
    assert "overlaps poorly" in captured.err


@pytest.mark.parametrize(
    ("text", "expect"),
    [
        ("name: x\narm:\n  joints_per_set: [1\n", r"s\.yaml:3: YAML syntax error"),
        ("name: flexarm\ncrawler:\n  length_", r"s\.yaml:3: field 'crawler'"),
        ("arm:\n  joints_per_set: two\n", r"s\.yaml:2: field 'arm\.joints_per_set' = 'two': "
         "expected an integer"),
        ("arm:\n  sets:\n    - name: a\n      lenght_m: 3\n", r"unknown field 'arm\.sets\[0\]\."
         "lenght_m'"),
        ("crawler:\n  length_m:\n", r"field 'crawler\.length_m' = nothing"),
        ("- 1\n- 2\n", r"s\.yaml:1: expected a mapping of RobotSpec fields"),
        ("name: no\n", r"s\.yaml:1: field 'name' = 'no': expected a string \(YAML reads 'no' as "
         r"bool: quote it\)"),
        ("column:\n  swing1: {lower_deg: 30, upper_deg: -30}\n",
         r"'column\.swing1\.lower_deg' = 30\.0: expected <= column\.swing1\.upper_deg "
         r"\(-30\.0 deg\)"),
    ],
)  # fmt: skip
def test_spec_errors_are_one_line_naming_file_line_field(tmp_path, capsys, text, expect):
    spec = tmp_path / "s.yaml"
    spec.write_text(text)
    assert main(["model", "info", "--spec", str(spec)]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert str(spec) in line
    import re

    assert re.search(expect, line), line


def test_sdf_as_spec_is_one_line(capsys):
    assert main(["model", "info", "--spec", str(REPO / "models" / "flexarm.sdf")]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "flexarm.sdf" in line and "YAML" in line


def test_config_errors_in_other_commands(tmp_path, capsys):
    bad = tmp_path / "field.yaml"
    bad.write_text("seed: 1\nn_points: lots\n")
    assert main(["scan", "virtual", "--config", str(bad), "-o", str(tmp_path / "v.ply")]) == 2
    line = one_error_line(capsys.readouterr().err)
    assert "field.yaml:2: field 'n_points' = 'lots': expected an integer" in line
    bad.write_text("seed: 1\nstations: [[0, 0, 1.5], [1, 1\n")  # truncated
    assert main(["scan", "virtual", "--config", str(bad), "-o", str(tmp_path / "v.ply")]) == 2
    assert "YAML syntax error" in one_error_line(capsys.readouterr().err)


def test_load_typed_precedence_and_unknown_keys():
    from flexdrake.robot.spec import RobotSpec

    spec = load_typed(RobotSpec, data="arm: {joints_per_set: 3}", overrides="name: other")
    assert spec.arm.joints_per_set == 3 and spec.name == "other"
    assert spec.crawler.length_m == RobotSpec().crawler.length_m  # untouched default
    with pytest.raises(SpecError, match=r"<overrides>:1: unknown field 'nmae'"):
        load_typed(RobotSpec, overrides="nmae: x")


def test_unwritable_output_is_one_line_naming_the_output(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    code, _, err = run("scan", "convert", SMALL_E57, blocker / "sub" / "x.ply")
    line = one_error_line(err)
    assert code == 2 and str(blocker / "sub" / "x.ply") in line and ".tmp" not in line
    code, _, err = run("model", "export", "--out-dir", blocker / "models")
    assert code == 2 and "flexarm.sdf" in one_error_line(err)


def test_writer_errors_name_the_output_not_the_temporary(tmp_path):
    cloud = scans.PointCloud(
        np.zeros((2, 3)), grid_shape=(1, 70000), grid_index=[[0, 0], [0, 69999]]
    )
    out = tmp_path / "big.e57"
    with pytest.raises(InputError) as info:
        scans.write(out, cloud)  # E57 stores grid indices as uint16
    assert str(info.value).startswith(f"{out}: ") and ".tmp" not in str(info.value)
    assert list(tmp_path.iterdir()) == []  # no partial or temporary file left


def test_read_only_output_is_never_replaced(tmp_path, capsys):
    out = tmp_path / "kept.ply"
    out.write_bytes(b"keep me")
    out.chmod(0o444)
    assert main(["scan", "convert", str(SMALL_E57), str(out)]) == 2
    assert "read-only" in one_error_line(capsys.readouterr().err)
    assert out.read_bytes() == b"keep me" and (out.stat().st_mode & 0o777) == 0o444
    with pytest.raises(InputError, match="read-only"):
        write_atomic(out, "new")
    # a writable file is replaced, and keeps being a regular file
    other = tmp_path / "other.txt"
    other.write_text("old")
    write_atomic(other, "new")
    assert other.read_text() == "new"


def test_truncated_e57_is_one_line(tmp_path):
    trunc = tmp_path / "t.e57"
    trunc.write_bytes(SMALL_E57.read_bytes()[:200_000])
    code, out, err = run("scan", "info", trunc)
    assert code == 2 and out == ""
    assert "t.e57: not a readable E57 file" in one_error_line(err)


def test_virtual_scan_prints_no_library_noise(tmp_path):
    code, out, err = run("scan", "virtual", "--points", "3000", "-o", tmp_path / "v.e57", "--json")
    assert code == 0, err
    assert json.loads(out)["points"] == 3000
    assert [line for line in err.splitlines() if line.strip()] == []


def test_native_stdout_goes_to_stderr(tmp_path):
    """A command whose native code writes to fd 1 (as Open3D does) still gives clean JSON,
    and an OSError inside a command is one line naming the file."""
    mod = tmp_path / "noisy_cmd.py"
    mod.write_text(
        "import json, os, click\n"
        "from flexdrake.cli import emit\n"
        "@click.command()\n"
        "@click.option('--json', 'as_json', is_flag=True)\n"
        "@click.option('--fail', is_flag=True)\n"
        "def cli(as_json, fail):\n"
        "    os.write(1, b'[Open3D INFO] native noise\\n')\n"
        "    if fail:\n"
        "        raise PermissionError(13, 'Permission denied', '/some/out.ply')\n"
        "    emit(json.dumps({'status': 'ok'}))\n"
    )
    script = (
        "import sys\n"
        f"sys.path.insert(0, {str(tmp_path)!r})\n"
        "from flexdrake import cli\n"
        "cli.SUBCOMMANDS['noisy'] = ('noisy_cmd', 'test')\n"
        "sys.exit(cli.main(sys.argv[1:]))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.run([sys.executable, "-c", script, "noisy", "--json"], capture_output=True,
                       text=True, env=env, timeout=120)  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert json.loads(p.stdout) == {"status": "ok"}
    assert "native noise" in p.stderr
    p = subprocess.run([sys.executable, "-c", script, "noisy", "--fail"], capture_output=True,
                       text=True, env=env, timeout=120)  # fmt: skip
    assert p.returncode == 2
    assert "flexdrake: error: /some/out.ply: Permission denied" in p.stderr
    assert "Traceback" not in p.stderr


# --- §5 help shows defaults; progress is quiet under --json -------------------------------


def _leaf_commands():
    import click

    from flexdrake.cli import SUBCOMMANDS, cli

    root = click.Context(cli, info_name="flexdrake", **{"show_default": True})
    for name in cli.list_commands(root):
        cmd = cli.get_command(root, name)
        stack = [(cmd, click.Context(cmd, info_name=name, parent=root), name)]
        while stack:
            c, ctx, path = stack.pop()
            if isinstance(c, click.Group):
                for sub in c.list_commands(ctx):
                    sc = c.get_command(ctx, sub)
                    stack.append(
                        (sc, click.Context(sc, info_name=sub, parent=ctx), f"{path} {sub}")
                    )
            else:
                yield path, c, ctx
    assert SUBCOMMANDS


def test_help_shows_every_default():
    """Every option with a default shows it in --help (show_default on the root group)."""
    missing = []
    for path, cmd, ctx in _leaf_commands():
        for param in cmd.params:
            if not hasattr(param, "get_help_record") or param.name == "help":
                continue
            default = param.default
            unset = type(default).__name__ == "Sentinel"  # click >= 8.3: no default given
            if getattr(param, "is_flag", False) or default is None or unset or param.required:
                continue
            if callable(default) or default == () or default == []:
                continue
            record = param.get_help_record(ctx)
            if record is None or "default:" not in record[1]:
                missing.append(f"{path} {param.opts[-1]}")
    assert not missing, missing


def test_my_commands_document_every_unset_default():
    """In scan and model, an option without a value default says in its help what happens
    when it is not given."""
    missing = []
    for path, cmd, _ in _leaf_commands():
        if not path.startswith(("scan", "model")):
            continue
        for param in cmd.params:
            if param.param_type_name != "option" or param.name == "help" or param.required:
                continue
            if getattr(param, "is_flag", False) or param.default is not None:
                continue
            if "default" not in (param.help or "").lower():
                missing.append(f"{path} {param.opts[-1]}")
    assert not missing, missing


def test_progress_quiet_under_json_and_without_tty():
    from flexdrake import progress

    with progress.quiet():
        assert not progress.enabled()
        assert progress.bar(range(3)).disable
    # pytest's captured stderr is not a terminal
    assert not sys.stderr.isatty() and progress.bar(range(3)).disable


def test_read_spec_warning_free():
    """The default spec loads without warnings (the checker adds none of its own)."""
    from flexdrake.robot import load_spec

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_spec()


def test_short_out_option_on_convert(tmp_path, capsys):
    out = tmp_path / "c.xyz"
    assert main(["scan", "convert", str(SMALL_E57), "-o", str(out)]) == 0
    assert len(scans.read(out)) == sum(len(c) for c in scans.read_scans(SMALL_E57))
    assert main(["scan", "convert", str(SMALL_E57)]) == 2  # no output at all
    assert "give the output once" in capsys.readouterr().err
