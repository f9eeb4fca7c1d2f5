"""Spline IK on the real robot model: random reachable targets (from forward kinematics of
random in-limit postures), the plant's limits, two solvers agreeing, invariance under a moved
base, unreachable targets against the straight arm's reach, the interactive mode, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from flexdrake.errors import InputError, SpecError
from flexdrake.ik import IkConfig, fit_curve, follow, solve
from flexdrake.ik.chain import arm_chain
from flexdrake.nurbs import NurbsCurve


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build, load_spec

    return build(load_spec())


def random_reachable(robot, rng, n, cfg=None, z_min=0.3):
    """Targets by forward kinematics of random postures within the plant's limits (the free
    joints random, the others at the default pose), free of self-collision and the floor so
    that the IK can find a free posture, with the tcp above ``z_min``."""
    from flexdrake.ik.free import free_check

    chain = arm_chain(robot)
    cfg = cfg or IkConfig()
    free = chain.free_mask(cfg.free_joints)
    q0 = robot.q_default()
    out = []
    while len(out) < n:
        q = np.where(free, robot.random_q(rng), q0)
        assert robot.limit_violation(q) == 0.0
        p = robot.p_WTcp(q)
        if p[2] > z_min and free_check(chain, q, cfg).free:
            out.append((q, p))
    return out


def assert_within_limits(robot, q):
    """The one feasible set: the plant's box, robot.limit_violation."""
    assert robot.limit_violation(np.asarray(q)) <= 1e-9


def run_ik(args) -> int:
    """The ``ik`` command's exit code (0 all ok, 1 a target not ok), as click returns it."""
    from flexdrake.cli.ik import cli

    rc = cli.main(args=list(args), prog_name="ik", standalone_mode=False)
    return 0 if rc is None else rc


def test_random_reachable_targets_are_reached_within_limits(robot):
    rng = np.random.default_rng(2024)
    cases = random_reachable(robot, rng, 25)
    errors = []
    for _, p in cases:
        r = solve(robot, p)
        errors.append(r.tcp_error_m)
        assert r.status in ("ok", "failed", "colliding")
        assert_within_limits(robot, r.q_vector)
        # The result's q is the dict of the vector, keyed by Drake's position names.
        assert list(r.q) == robot.position_names
        np.testing.assert_array_equal(list(r.q.values()), r.q_vector)
        # Independent FK: the reported error is the real one.
        assert r.tcp_error_m == pytest.approx(
            np.linalg.norm(robot.p_WTcp(r.q_vector) - p), abs=1e-9
        )
        if r.status == "ok":
            # Fixed joints stay where they were.
            for name in ("crawler_x", "crawler_y", "crawler_qz", "grip"):
                assert r.q[name] == robot.q_default()[robot.index(name)]
            # The curve has few controllers, starts at the arm root, and the arm follows it.
            assert r.curve.control_points.shape == (4, 3)
            pts = robot.arm_points_W(r.q_vector)
            np.testing.assert_allclose(r.curve.evaluate(np.array([0.0]))[0], pts[0], atol=1e-9)
            s = robot.arm_arc_lengths
            L = r.curve.length()
            on_curve = r.curve.point_at_length(np.minimum(s, L))
            if s[-1] > L:  # the arm reaches past the curve's end: along its end tangent
                tan = r.curve.derivative(np.array([1.0]))[0]
                on_curve[-1] += (s[-1] - L) * tan / np.linalg.norm(tan)
            rms = np.sqrt(np.mean(np.sum((pts - on_curve) ** 2, axis=1)))
            assert r.curve_fit_rms_m == pytest.approx(rms, abs=1e-9)
            assert rms < 0.01
    errors = np.array(errors)
    assert np.mean(errors < 1e-3) >= 0.96


def test_exactly_straight_seed_is_no_problem(robot):
    """The straight arm is singular for a Jacobian IK (det J = 0); the geometric seed is not."""
    rng = np.random.default_rng(5)
    q_straight = robot.q_default()
    solved = 0
    for _, p in random_reachable(robot, rng, 8):
        r = solve(robot, p, q_seed=q_straight)
        solved += r.status == "ok" and r.tcp_error_m < 1e-3
    assert solved >= 7


def test_snopt_and_ipopt_agree(robot):
    rng = np.random.default_rng(11)
    for _, p in random_reachable(robot, rng, 4):
        a = solve(robot, p, config=IkConfig(solver="snopt", fallback_solver="", newton_first=False))
        b = solve(robot, p, config=IkConfig(solver="ipopt", fallback_solver="", newton_first=False))
        assert a.status == b.status == "ok"
        assert a.solver == "snopt" and b.solver == "ipopt"
        for r in (a, b):
            assert np.linalg.norm(robot.p_WTcp(r.q_vector) - p) < 1e-4
            assert_within_limits(robot, r.q_vector)
        # Same costs, same constraints: the same optimum, up to IPOPT's looser tolerance (1e-4).
        np.testing.assert_allclose(a.q_vector, b.q_vector, atol=2e-2)


def test_moving_the_base_moves_the_solution_rigidly(robot):
    rng = np.random.default_rng(3)
    chain = arm_chain(robot)
    free = chain.free_mask(IkConfig().free_joints)
    for _, p in random_reachable(robot, rng, 3):
        x, y, yaw = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)
        c, s = np.cos(yaw), np.sin(yaw)
        p_moved = np.array([c * p[0] - s * p[1] + x, s * p[0] + c * p[1] + y, p[2]])
        q_base = robot.q_from_dict({"crawler_x": x, "crawler_y": y, "crawler_qz": yaw})
        a = solve(robot, p, q_seed=robot.q_default())
        b = solve(robot, p_moved, q_seed=q_base)
        assert a.status == b.status == "ok"
        np.testing.assert_allclose(b.q_vector[:3], [x, y, yaw])
        # Equal up to the solver's tolerance (a frame mistake would be off by far more).
        np.testing.assert_allclose(a.q_vector[free], b.q_vector[free], atol=1e-3)
        assert a.curve_fit_rms_m == pytest.approx(b.curve_fit_rms_m, abs=1e-4)


def test_unreachable_target_is_a_result_with_the_nearest_point(robot):
    """With the column fixed, the farthest tcp along the straight arm's axis is the straight
    arm with the suspension fully extended: the nearest point to a target beyond it."""
    cfg = IkConfig(free_joints=["arm*", "swing3", "suspension", "turn2"])
    q0 = robot.q_default()
    axis = robot.X_WTcp(q0).rotation().matrix()[:, 2]
    stroke = robot.q_upper[robot.index("suspension")]
    p_far = robot.p_WTcp(q0) + stroke * axis
    target = p_far + 3.0 * axis
    r = solve(robot, target, config=cfg)
    assert r.status == "unreachable"
    assert "outside an outer bound" in r.reason
    assert 0 < r.reach_excess_m <= r.remaining_distance_m + 1e-9
    assert r.remaining_distance_m == pytest.approx(3.0, abs=1e-4)
    assert r.remaining_distance_m == pytest.approx(np.linalg.norm(target - r.nearest_p_W), abs=1e-9)
    np.testing.assert_allclose(r.nearest_p_W, robot.p_WTcp(r.q_vector), atol=1e-9)
    np.testing.assert_allclose(r.nearest_p_W, p_far, atol=1e-3)
    assert_within_limits(robot, r.q_vector)
    # With the column free too, the target is still out of reach, but less so.
    r2 = solve(robot, target)
    assert r2.status == "unreachable"
    assert 0.0 < r2.remaining_distance_m < r.remaining_distance_m


def test_approach_direction_is_met(robot):
    rng = np.random.default_rng(8)
    cfg = IkConfig(approach_tol_deg=3.0)
    for q_true, p in random_reachable(robot, rng, 4):
        axis = robot.X_WTcp(q_true).rotation().matrix()[:, 2]
        r = solve(robot, p, approach=axis, config=cfg)
        assert r.status == "ok"
        got = robot.X_WTcp(r.q_vector).rotation().matrix()[:, 2]
        assert np.degrees(np.arccos(np.clip(got @ axis, -1, 1))) <= 3.0 + 1e-3
        assert r.tcp_error_m < 1e-4


def test_follow_reproduces_a_posture_from_its_curve(robot):
    """Interactive mode: controllers fitted to a known posture's joint origins bring the arm
    back to that posture, starting from the straight arm."""
    rng = np.random.default_rng(21)
    chain = arm_chain(robot)
    cfg = IkConfig(free_joints=["arm*"])
    for q_true, _ in random_reachable(robot, rng, 3, cfg):
        pts = robot.arm_points_W(q_true)
        curve, rms = fit_curve(chain, q_true, n_controllers=5, degree=3)
        r = follow(robot, curve, q_seed=robot.q_default(), config=cfg)
        assert r.status == "ok"
        got = robot.arm_points_W(r.q_vector)
        assert np.sqrt(np.mean(np.sum((got - pts) ** 2, axis=1))) < rms + 2e-3
        assert_within_limits(robot, r.q_vector)


def test_follow_a_circular_arc_from_the_root(robot):
    """A user's arc (exact NURBS quarter-circle pieces) in the vertical plane: every joint
    origin lands near the arc, at its arc length."""
    q0 = robot.q_default()
    p0 = robot.arm_points_W(q0)[0]
    R = 3.0  # radius, m; 1.9 m of arc bends 36 deg, within the two cones
    c = p0 + np.array([0.0, 0.0, -R])
    w = np.sqrt(0.5)
    ctrl = [p0, p0 + np.array([R, 0, 0]), c + np.array([R, 0, 0])]
    curve = NurbsCurve(ctrl, weights=[1, w, 1], degree=2)
    r = follow(robot, curve, q_seed=q0, config=IkConfig(free_joints=["arm*"]))
    got = robot.arm_points_W(r.q_vector)
    np.testing.assert_allclose(np.linalg.norm(got - c, axis=1), R, atol=2e-3)
    assert r.curve_fit_rms_m < 3e-3


def test_bad_inputs_name_the_field(robot):
    with pytest.raises(InputError, match="target_p_W"):
        solve(robot, [1.0, 2.0])
    with pytest.raises(InputError, match="free_joints"):
        solve(robot, [2.0, 0, 1.5], config=IkConfig(free_joints=["elbow"]))
    with pytest.raises(SpecError, match=r"IkConfig.solver = 'cplex'"):
        solve(robot, [2.0, 0, 1.5], config=IkConfig(solver="cplex"))
    with pytest.raises(SpecError, match="n_controllers"):
        solve(robot, [2.0, 0, 1.5], config=IkConfig(n_controllers=9))
    with pytest.raises(InputError, match="approach"):
        solve(robot, [2.0, 0, 1.5], approach=[0, 0, 0])
    line = [[0.5, 0.0, 1.95], [1.5, 0.0, 1.95], [2.4, 0.0, 1.95]]
    with pytest.raises(InputError, match="approach"):  # the interactive mode too
        follow(robot, line, approach=[0, 0, 0])
    with pytest.raises(InputError, match="q_seed"):
        solve(robot, [2.0, 0, 1.5], q_seed=np.zeros(3))


def test_cli_single_target_and_csv(tmp_path, capsys, robot):
    from flexdrake.cli import main

    rng = np.random.default_rng(9)
    cases = random_reachable(robot, rng, 3)
    p = cases[0][1]
    assert main(["ik", "--target", *map(str, p), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "ok" and out["tcp_error_m"] < 1e-4
    csv = tmp_path / "targets.csv"
    rows = [c[1] for c in cases] + [np.array([20.0, 0.0, 2.0])]
    csv.write_text("x,y,z\n" + "".join(f"{a},{b},{c}\n" for a, b, c in rows))
    assert run_ik(["--targets", str(csv), "--json"]) == 1  # one target not ok
    out = json.loads(capsys.readouterr().out)
    assert [o["status"] for o in out] == ["ok"] * 3 + ["unreachable"]
    for o, row in zip(out, rows, strict=True):
        np.testing.assert_allclose(o["target_p_W"], row)
    # Per-row approach columns (empty cells: none).
    q_true, p = cases[1]
    a = robot.X_WTcp(q_true).rotation().matrix()[:, 2]
    both = tmp_path / "approach.csv"
    both.write_text(
        f"x,y,z,ax,ay,az\n{p[0]},{p[1]},{p[2]},{a[0]},{a[1]},{a[2]}\n{p[0]},{p[1]},{p[2]},,,\n"
    )
    assert main(["ik", "--targets", str(both), "--json", "--approach-tol-deg", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [o["status"] for o in out] == ["ok", "ok"]
    assert out[0]["approach_error_rad"] <= np.radians(1.0) + 1e-4
    got = robot.X_WTcp(np.array(out[0]["q_vector"])).rotation().matrix()[:, 2]
    assert np.degrees(np.arccos(np.clip(got @ a, -1, 1))) <= 1.0 + 1e-2
    bad = tmp_path / "bad.csv"
    bad.write_text("x,y,z\n1,2,oops\n")
    assert main(["ik", "--targets", str(bad), "--json"]) == 2
    err = capsys.readouterr().err
    assert "bad.csv:2" in err and "Traceback" not in err


def test_move_base_reaches_what_the_fixed_base_cannot(robot, tmp_path, capsys):
    from flexdrake.cli import main

    target = np.array([6.0, 2.0, 1.5])
    fixed = solve(robot, target)
    assert fixed.status == "unreachable" and fixed.remaining_distance_m > 1.0
    moved = solve(robot, target, config=IkConfig(move_base=True))
    assert moved.status == "ok" and moved.tcp_error_m < 1e-4
    assert np.linalg.norm(moved.q_vector[:2]) > 1.0  # the crawler drove
    assert_within_limits(robot, moved.q_vector)
    # The CLI: --move-base, and an IkConfig YAML.
    cfg = tmp_path / "ik.yaml"
    cfg.write_text("n_controllers: 5\napproach_tol_deg: 2.0\n")
    argv = ["ik", "--target", "6", "2", "1.5", "--json", "--config", str(cfg)]
    assert main([*argv, "--move-base"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "ok"
    assert len(out["curve"]["control_points"]) == 5
    assert run_ik(argv[1:]) == 1
    assert json.loads(capsys.readouterr().out)["status"] == "unreachable"
    cfg.write_text("n_controlers: 5\n")
    assert main(argv) == 2
    assert "n_controlers" in capsys.readouterr().err


def test_follow_with_a_tcp_target_and_a_short_curve(robot):
    """Mode (b) with the tcp target as a hard constraint; a curve shorter than the arm leaves
    the arm's rest straight along the curve's end tangent."""
    rng = np.random.default_rng(31)
    chain = arm_chain(robot)
    (q_true, p), *_ = random_reachable(robot, rng, 1)
    curve, _ = fit_curve(chain, q_true, n_controllers=4, degree=3)
    r = follow(robot, curve, q_seed=robot.q_default(), target_p_W=p)
    assert r.status == "ok" and r.tcp_error_m < 1e-4
    assert r.curve_fit_rms_m < 0.02
    q0 = robot.q_default()
    p0 = robot.arm_points_W(q0)[0]
    offsets = np.array([[0, 0, 0], [0.3, 0, 0], [0.6, 0, -0.05], [0.9, 0, -0.15]])
    short = NurbsCurve(p0 + offsets)
    r2 = follow(robot, short, q_seed=q0, config=IkConfig(free_joints=["arm*"]))
    got = robot.arm_points_W(r2.q_vector)
    end = short.evaluate(np.array([1.0]))[0]
    tan = short.derivative(np.array([1.0]))[0]
    tan /= np.linalg.norm(tan)
    beyond = robot.arm_arc_lengths > short.length() + 0.3
    # Joints well past the end lie on the end tangent's line.
    off = got[beyond] - end
    perp = off - np.outer(off @ tan, tan)
    assert np.all(np.linalg.norm(perp, axis=1) < 0.02)
    assert r2.curve_fit_rms_m < 0.02


def test_other_arm_layouts(robot):
    """Three joints a set (six in all) and a longer forearm: nothing is tuned to one model."""
    from flexdrake.robot import build, load_spec

    other = build(
        load_spec(
            overrides="arm: {joints_per_set: 3, sets: [{name: a, length_m: 1.0}, "
            "{name: b, length_m: 1.4}]}"
        )
    )
    assert len(other.arm_joints) == 6
    rng = np.random.default_rng(41)
    for _, p in random_reachable(other, rng, 6):
        r = solve(other, p)
        assert r.status == "ok" and r.tcp_error_m < 1e-4
        assert_within_limits(other, r.q_vector)
        assert r.curve_fit_rms_m < 0.01


def test_geometric_seed_walks_a_polyline_exactly(robot):
    """On the degree-1 curve through a posture's joint origins, each sphere of a segment's
    length meets the curve at the next origin, so the seed recovers the bend angles."""
    rng = np.random.default_rng(51)
    chain = arm_chain(robot)
    cfg = IkConfig(free_joints=["arm*"])
    for q_true, _ in random_reachable(robot, rng, 5, cfg):
        pts = robot.arm_points_W(q_true)
        polyline = NurbsCurve(
            pts, degree=1, knots=np.r_[0, robot.arm_arc_lengths, robot.arm_arc_lengths[-1]]
        )
        q = chain.seed_from_curve(polyline, robot.q_default())
        np.testing.assert_allclose(robot.arm_points_W(q), pts, atol=1e-4)
        np.testing.assert_allclose(q[chain.qx], q_true[chain.qx], atol=5e-4)
        np.testing.assert_allclose(q[chain.qy], q_true[chain.qy], atol=5e-4)


def test_approach_out_of_reach_is_never_called_unreachable(robot):
    """Gripper straight down at random reachable positions: some can, some cannot. The outer
    bound is about positions, so an approach that cannot be met is ``failed`` (nothing
    proven), never ``unreachable``; an ok result meets the approach."""
    rng = np.random.default_rng(4)
    cfg = IkConfig(approach_tol_deg=5.0, max_attempts=3)
    down = np.array([0.0, 0.0, -1.0])
    statuses = []
    for _, p in random_reachable(robot, rng, 10):
        r = solve(robot, p, approach=down, config=cfg)
        statuses.append(r.status)
        assert_within_limits(robot, r.q_vector)
        assert r.status != "unreachable"
        if r.status == "ok":
            axis = robot.X_WTcp(r.q_vector).rotation().matrix()[:, 2]
            assert np.degrees(np.arccos(np.clip(axis @ down, -1, 1))) <= 5.0 + 0.01
            assert r.tcp_error_m < 1e-4
        elif r.status == "failed":
            assert "not proven unreachable" in r.reason
    assert "ok" in statuses


def test_extra_constraints_hook(robot):
    """A caller's constraint (here: the wrist stays above a height) is added to every program
    and decides success together with the tcp target."""
    rng = np.random.default_rng(61)
    (q_true, p), *_ = random_reachable(robot, rng, 1)
    while p[2] < 0.3:  # a target above the floor, as a real one is
        (q_true, p), *_ = random_reachable(robot, rng, 1)
    z_tip = robot.X_WF(q_true, robot.arm_tip_frame).translation()[2]
    z_min = z_tip - 0.05

    def above(ik):
        big = 1e3
        b = ik.AddPositionConstraint(
            robot.arm_tip_frame,
            np.zeros(3),
            robot.plant.world_frame(),
            np.array([-big, -big, z_min]),
            np.array([big, big, big]),
        )
        return [b]

    r = solve(robot, p, extra_constraints=above)
    assert r.status == "ok" and r.tcp_error_m < 1e-4
    assert robot.X_WF(r.q_vector, robot.arm_tip_frame).translation()[2] >= z_min - 1e-5
    # Impossible together with the target: failed (the hook is no geometry the outer bound
    # knows), with the reason saying so.
    p_low = p.copy()

    def too_high(ik):
        return [
            ik.AddPositionConstraint(
                robot.tcp_frame,
                np.zeros(3),
                robot.plant.world_frame(),
                np.array([-1e3, -1e3, p_low[2] + 0.5]),
                np.array([1e3, 1e3, 1e3]),
            )
        ]

    r2 = solve(robot, p_low, extra_constraints=too_high, config=IkConfig(max_attempts=2))
    assert r2.status == "failed"
    assert "not proven unreachable" in r2.reason and r2.reach_excess_m <= 0
