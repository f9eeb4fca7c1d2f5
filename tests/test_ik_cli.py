"""``flexdrake ik`` habits: --out writes what `collide --configs` reads, unknown CSV columns
warn, a partial approach is an error naming the columns, the --controllers range is the same
in --help and in the error, defaults are shown, exit codes 0 / 1 / 2."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexdrake.ik import IkConfig


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build, load_spec

    return build(load_spec())


def run_ik(args) -> int:
    """The ``ik`` command's exit code, as click returns it (0 all ok, 1 a target not ok)."""
    from flexdrake.cli.ik import cli

    rc = cli.main(args=list(args), prog_name="ik", standalone_mode=False)
    return 0 if rc is None else rc


def main(args) -> int:
    from flexdrake.cli import main as flexdrake_main

    return flexdrake_main(["ik", *args])


TARGETS = [(2.0, 0.0, 1.0), (1.2, 1.4, 0.9), (-1.5, 0.8, 1.6)]


def test_out_writes_the_postures_collide_reads(tmp_path, capsys, robot):
    from flexdrake.world.configs import read_configs_csv

    t = tmp_path / "t.csv"
    t.write_text("x,y,z\n" + "".join(f"{x},{y},{z}\n" for x, y, z in TARGETS) + "9,0,1\n")
    out = tmp_path / "q.csv"
    assert run_ik(["--targets", str(t), "--out", str(out), "--json"]) == 1  # the far one
    res = json.loads(capsys.readouterr().out)
    assert [r["status"] for r in res] == ["ok", "ok", "ok", "unreachable"]
    Q = read_configs_csv(out, robot)
    assert Q.shape == (3, robot.nq)
    np.testing.assert_allclose(Q, [r["q_vector"] for r in res[:3]], atol=0)
    header = out.read_text().splitlines()[0].split(",")
    assert header == robot.position_names
    for q, p in zip(Q, TARGETS, strict=True):
        assert np.linalg.norm(robot.p_WTcp(q) - np.array(p)) <= 1e-4
    # all ok: exit 0
    t.write_text("x,y,z\n" + "".join(f"{x},{y},{z}\n" for x, y, z in TARGETS[:1]))
    assert run_ik(["--targets", str(t), "-o", str(out)]) == 0
    assert len(out.read_text().splitlines()) == 2


def test_unknown_columns_warn_and_a_partial_approach_is_an_error(tmp_path, capsys):
    t = tmp_path / "t.csv"
    t.write_text("x,y,z,weight,label\n2,0,1,3,a\n")
    assert main(["--targets", str(t), "--json"]) == 0
    cap = capsys.readouterr()
    assert "weight" in cap.err and "label" in cap.err and "warning" in cap.err
    assert json.loads(cap.out)[0]["status"] == "ok"
    t.write_text("x,y,z,ax,ay\n2,0,1,0,0\n")
    assert main(["--targets", str(t), "--json"]) == 2
    err = capsys.readouterr().err
    assert "'ax', 'ay'" in err and "'az'" in err and "Traceback" not in err
    t.write_text("x,y,z,ax,ay,az\n2,0,1,1,0,\n")
    assert main(["--targets", str(t), "--json"]) == 2
    err = capsys.readouterr().err
    assert "t.csv:2" in err and "az" in err


def test_controllers_range_and_defaults_in_help(capsys):
    from flexdrake.ik.config import N_CONTROLLERS

    lo, hi = N_CONTROLLERS
    with pytest.raises(SystemExit):
        from flexdrake.cli.ik import cli

        cli.main(args=["--help"], prog_name="ik")
    help_text = " ".join(capsys.readouterr().out.split())
    assert f"({lo}..{hi})" in help_text
    assert f"default: ({IkConfig().n_controllers}" in help_text
    assert f"default: ({IkConfig().approach_tol_deg})" in help_text
    assert main(["--target", "2", "0", "1", "--controllers", str(hi + 1)]) == 2
    err = capsys.readouterr().err
    assert f"{lo}<=x<={hi}" in err
    # the library says the same range
    from flexdrake.errors import SpecError

    with pytest.raises(SpecError, match=f"{lo}..{hi}"):
        IkConfig(n_controllers=hi + 1).validate()


def test_single_target_text_output_names_units_and_exit_codes(capsys):
    assert main(["--target", "2", "0", "1"]) == 0
    out = capsys.readouterr().out
    assert ": ok," in out and " deg" in out and " m\n" in out
    assert main(["--target", "9", "0", "1", "--json"]) == 1  # unreachable: ran, not ok
    assert json.loads(capsys.readouterr().out)["status"] == "unreachable"
    assert main(["--target", "2", "0"]) == 2  # usage


@pytest.mark.slow
def test_env_makes_the_postures_free_in_the_room(tmp_path, capsys, robot):
    """--env: a block mesh where the free-space solution's arm passes."""
    import trimesh

    from flexdrake.ik import solve
    from flexdrake.world import build_world

    target = np.array([2.2, 0.5, 0.8])
    q = solve(robot, target).q_vector
    block = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
    block.apply_translation(robot.arm_points_W(q)[2])
    path = tmp_path / "block.obj"
    block.export(path)
    rc = run_ik(["--target", *map(str, target), "--env", str(path), "--json"])
    res = json.loads(capsys.readouterr().out)
    world = build_world(robot, [str(path)])
    assert world.check(q).colliding
    if res["status"] == "ok":
        assert rc == 0 and world.check(np.array(res["q_vector"])).free
    else:
        assert rc == 1


def test_targets_reader_never_raises_anything_but_a_flexdrake_error(tmp_path):
    """Random bytes, truncations, NaN/inf, huge values, stray columns: a result or a
    FlexdrakeError (the CLI's one-line error), never another exception."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from flexdrake.errors import FlexdrakeError
    from flexdrake.ik.batch import read_targets_csv

    path = tmp_path / "t.csv"
    good = b"x,y,z,ax,ay,az\n1,2,3,0,0,-1\n1.5,0,2,,,\n"
    cells = st.sampled_from(["1", "-2.5", "nan", "inf", "-inf", "1e308", "1e-320", "", "x", " 3 "])

    def check(data: bytes):
        path.write_bytes(data)
        try:
            targets, approaches = read_targets_csv(path, with_approach=True, warn=lambda t: None)
        except FlexdrakeError:
            return
        assert targets.ndim == 2 and targets.shape[1] == 3
        assert np.isfinite(targets).all()
        assert len(approaches) == len(targets)
        for a in approaches:
            assert a is None or (len(a) == 3 and np.isfinite(a).all())

    @settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
    @given(st.binary(max_size=200), st.integers(0, len(good)))
    def random_bytes(data, cut):
        check(data)
        check(good[:cut])
        check(good[:cut] + data)

    @settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
    @given(
        st.lists(st.sampled_from(["x", "y", "z", "ax", "ay", "az", "w", "X"]), max_size=7),
        st.lists(st.lists(cells, max_size=8), max_size=4),
    )
    def random_tables(header, rows):
        text = ",".join(header) + "\n" + "".join(",".join(r) + "\n" for r in rows)
        check(text.encode())

    random_bytes()
    random_tables()
