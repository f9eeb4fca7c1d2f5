"""Every registered command run with ``--json`` in a subprocess: its stdout parses as JSON
(whatever Open3D, Drake or libE57 print goes to stderr), and the exit code follows the rule
(0 ok, 1 a result not ok, 2 bad input or usage).

Commands are found by walking ``flexdrake.cli.SUBCOMMANDS``. Those listed in ``KNOWN`` run
with small real inputs; every other command with a ``--json`` option (a new one, not yet
listed here) runs as bare ``CMD --json`` and must then either give parseable JSON or fail
as a usage/input error with an empty stdout. Add a line to ``KNOWN`` for a new command.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import click
import pytest

REPO = Path(__file__).resolve().parents[1]
SMALL_E57 = REPO / "scans" / "test_field_small.e57"

#: command path -> arguments; {tmp}, {e57}, {box}, {csv} are filled in by the test.
KNOWN: dict[str, list[str]] = {
    "model info": ["--json"],
    "model export": ["--out-dir", "{tmp}/models", "--json"],
    "ik": ["--target", "2.5", "0", "1.5", "--json"],
    "scan info": ["{e57}", "--json"],
    "scan convert": ["{e57}", "{tmp}/c.ply", "--level-floor", "--json"],
    "scan merge": ["{e57}", "-o", "{tmp}/m.ply", "--json"],
    "scan virtual": ["--points", "2000", "-o", "{tmp}/v.e57", "--json"],
    "mesh": ["{e57}", "--out", "{tmp}/m.obj", "--json"],
    "collide": ["--env", "{box}", "--configs", "{csv}", "--json"],
    "plan": ["{activity}", "-o", "{tmp}/plan", "--no-html", "--json"],
    "teleop": ["--duration", "0.5", "--json"],
    "mirror": ["--listen", "127.0.0.1:0", "--duration", "0.5", "--json"],
    "schedule cpm": ["{sched}", "--json"],
    "schedule recover": ["{sched}", "--delay", "B=+2", "--json"],
}


def json_commands() -> list[str]:
    """Every leaf command (``"scan info"``, ``"ik"``, ...) that has a ``--json`` option."""
    from flexdrake.cli import cli

    root = click.Context(cli, info_name="flexdrake")
    found = []
    stack = [(cli.get_command(root, n), n) for n in cli.list_commands(root)]
    while stack:
        cmd, path = stack.pop()
        if isinstance(cmd, click.Group):
            ctx = click.Context(cmd, info_name=path)
            stack += [(cmd.get_command(ctx, s), f"{path} {s}") for s in cmd.list_commands(ctx)]
        elif any("--json" in getattr(p, "opts", ()) for p in cmd.params):
            found.append(path)
    return sorted(found)


COMMANDS = json_commands()
#: Over ~10 s on a loaded 2-core machine (world build, meshing, planning, a Meshcat server):
#: in the slow suite.
SLOW = {"collide", "mesh", "plan", "teleop", "mirror"}


def _run(args: list[str], cwd: Path, timeout: float = 600):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run(
        [sys.executable, "-m", "flexdrake", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    import trimesh

    d = tmp_path_factory.mktemp("json_inputs")
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    box.apply_translation([20.0, 0.0, 0.5])  # far from the robot: a free configuration
    box.export(d / "box.obj")
    (d / "q.csv").write_text("crawler_x\n0\n")
    (d / "s.csv").write_text("id,name,duration_h,predecessors\nA,setup,2,\nB,work,3,A\n")
    return {
        "e57": str(SMALL_E57),
        "box": str(d / "box.obj"),
        "csv": str(d / "q.csv"),
        "sched": str(d / "s.csv"),
        "activity": str(REPO / "examples" / "rubble_removal.yaml"),
    }


def test_known_invocations_are_registered_commands():
    assert set(KNOWN) <= set(COMMANDS), set(KNOWN) - set(COMMANDS)
    assert {"scan info", "scan merge", "scan virtual", "model info"} <= set(COMMANDS)


@pytest.mark.parametrize(
    "command",
    [pytest.param(c, marks=pytest.mark.slow) if c in SLOW else c for c in COMMANDS],
)
def test_json_stdout_parses(command, inputs, tmp_path):
    if command in KNOWN:
        fill = {**inputs, "tmp": str(tmp_path)}
        args = [a.format(**fill) for a in KNOWN[command]]
        p = _run([*command.split(), *args], cwd=tmp_path)
        assert p.returncode in (0, 1), p.stderr[-2000:]
        json.loads(p.stdout)  # the whole stdout, nothing else
        assert "Traceback" not in p.stderr
        return
    # not listed yet: bare `CMD --json` is JSON, or a one-line usage/input error
    try:
        p = _run([*command.split(), "--json"], cwd=tmp_path, timeout=180)
    except subprocess.TimeoutExpired:
        pytest.fail(f"`flexdrake {command} --json` runs on: add an invocation to KNOWN")
    assert "Traceback" not in p.stderr, p.stderr[-2000:]
    if p.returncode == 2:
        assert p.stdout.strip() == ""
    else:
        assert p.returncode in (0, 1), p.stderr[-2000:]
        json.loads(p.stdout)
