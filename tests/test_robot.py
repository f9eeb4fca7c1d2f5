"""The robot model: real Drake Parser, hand-computed kinematics, spec validation."""

import math

import numpy as np
import pytest
from pydrake.geometry import Role
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from flexdrake.errors import SpecError
from flexdrake.robot import (
    DEFAULT_SPEC_PATH,
    MODELS_DIR,
    bend_from_strokes,
    build,
    generate_sdf,
    generate_urdf,
    load_spec,
    piston_strokes,
)
from flexdrake.robot.description import describe

NAMES = dict(add_model_instance_prefix=False, always_add_suffix=False)


@pytest.fixture(scope="module")
def spec():
    return load_spec()


@pytest.fixture(scope="module")
def robot(spec):
    return build(spec)


def test_committed_sdf_and_urdf_match_the_yaml(spec):
    assert (MODELS_DIR / "flexarm.sdf").read_text() == generate_sdf(spec)
    assert (MODELS_DIR / "flexarm.urdf").read_text() == generate_urdf(spec)


def test_sdf_file_loads_with_drakes_parser_and_matches_spec(spec):
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(MODELS_DIR / "flexarm.sdf"))
    plant.Finalize()
    expected = {j.name: j for j in describe(spec).joints}
    types = {
        "planar": "planar",
        "revolute": "revolute",
        "prismatic": "prismatic",
        "universal": "universal",
    }
    for name, j in expected.items():
        joint = plant.GetJointByName(name)
        assert joint.type_name() == types[j.type]
        assert joint.num_positions() == len(j.lower)
        if j.type in ("revolute", "prismatic"):  # Drake reads these limits from the file
            np.testing.assert_allclose(joint.position_lower_limits(), j.lower)
            np.testing.assert_allclose(joint.position_upper_limits(), j.upper)
            np.testing.assert_allclose(joint.velocity_upper_limits(), j.rate)
            np.testing.assert_allclose(joint.acceleration_upper_limits(), j.accel)
    n_arm = spec.arm.joints_per_set * len(spec.arm.sets)
    assert n_arm == 4
    names = plant.GetPositionNames(**NAMES)
    assert names[:6] == ["crawler_x", "crawler_y", "crawler_qz", "turn1", "swing1", "swing2"]
    assert names[6:14] == [f"arm{i}_{a}" for i in range(n_arm) for a in ("qx", "qy")]
    assert names[14:] == ["swing3", "suspension", "turn2", "grip"]


def test_built_robot_limits_are_the_specs(spec, robot):
    b = math.radians(spec.arm.bend_limit_deg)
    for i in range(spec.arm.n_joints):
        for axis in ("qx", "qy"):
            k = robot.index(f"arm{i}_{axis}")
            assert robot.q_lower[k] == pytest.approx(-b) and robot.q_upper[k] == pytest.approx(b)
            assert robot.v_max[k] == pytest.approx(math.radians(10.0))
    k = robot.index("swing1")
    assert robot.q_upper[k] == pytest.approx(math.radians(spec.column.swing1.upper_deg))
    k = robot.index("suspension")
    assert robot.v_max[k] == pytest.approx(spec.wrist.suspension.rate_m_s)
    k = robot.index("crawler_x")
    assert robot.v_max[k] == pytest.approx(spec.crawler.forward_rate_m_s)
    assert np.isinf(robot.q_upper[k])
    # And Drake's own IK sees the same limits.
    from pydrake.multibody.inverse_kinematics import InverseKinematics

    ik = InverseKinematics(robot.plant, with_joint_limits=True)
    lo = np.concatenate([b.evaluator().lower_bound() for b in ik.prog().bounding_box_constraints()])
    assert np.isclose(lo, -b).sum() >= 2 * spec.arm.n_joints


def test_straight_at_zero_and_tcp_by_hand(spec, robot):
    q0 = robot.q_default()
    c, col, arm, w = spec.crawler, spec.column, spec.arm, spec.wrist
    x = (
        col.mount_x_m
        + arm.root_length_m
        + sum(s.length_m for s in arm.sets)
        + w.length_m
        + w.slider_length_m
        + w.palm_length_m
        + 0.5 * w.finger_length_m
    )
    z = c.height_m + col.turntable_height_m + col.length_m
    np.testing.assert_allclose(robot.p_WTcp(q0), [x, 0.0, z], atol=1e-9)
    pts = robot.arm_points_W(q0)
    assert np.allclose(pts[:, 1:], [0.0, z], atol=1e-9)  # all on one straight line along x
    np.testing.assert_allclose(np.diff(pts[:, 0]), arm.segment_lengths(), atol=1e-9)
    assert pts[-1, 0] - pts[0, 0] == pytest.approx(arm.length)
    assert arm.length == pytest.approx(1.9)


@pytest.mark.parametrize("axis", ["qx", "qy"])
def test_a_set_bends_exactly_45_degrees_at_its_limits(spec, robot, axis):
    per_set = spec.arm.joints_per_set
    for s in range(len(spec.arm.sets)):
        q = robot.q_default()
        for i in range(s * per_set, (s + 1) * per_set):
            q[robot.index(f"arm{i}_{axis}")] = robot.q_upper[robot.index(f"arm{i}_{axis}")]
        first, last = robot.arm_joints[s * per_set], robot.arm_joints[(s + 1) * per_set - 1]
        z_in = robot.X_WF(q, first.frame_on_parent()).rotation().matrix()[:, 2]
        z_out = robot.X_WF(q, last.frame_on_child()).rotation().matrix()[:, 2]
        assert math.degrees(math.acos(np.clip(z_in @ z_out, -1, 1))) == pytest.approx(45.0)
    # The whole arm at every limit: 90 degrees.
    q = robot.q_default()
    for i in range(spec.arm.n_joints):
        q[robot.index(f"arm{i}_{axis}")] = robot.q_lower[robot.index(f"arm{i}_{axis}")]
    z_in = robot.X_WF(q, robot.arm_joints[0].frame_on_parent()).rotation().matrix()[:, 2]
    z_out = robot.X_WF(q, robot.arm_tip_frame).rotation().matrix()[:, 2]
    assert math.degrees(math.acos(np.clip(z_in @ z_out, -1, 1))) == pytest.approx(90.0)


def test_piston_strokes_round_trip_and_geometry(spec):
    rng = np.random.default_rng(1)
    r, h = spec.arm.piston_offset_m, spec.arm.piston_span_m
    b = math.radians(spec.arm.bend_limit_deg)
    q = rng.uniform(-b, b, (2000, 2))
    s = piston_strokes(q[:, 0], q[:, 1], r, h)
    qx, qy = bend_from_strokes(s, r, h)
    np.testing.assert_allclose(qx, q[:, 0], atol=1e-12)
    np.testing.assert_allclose(qy, q[:, 1], atol=1e-12)
    np.testing.assert_allclose(piston_strokes(0.0, 0.0, r, h), 0.0, atol=1e-15)
    # Independent check by points: bend down (qy > 0) about y by t: the down piston's
    # child point (r, 0, h/2) rotates to (r cos t + h/2 sin t, 0, -r sin t + h/2 cos t).
    t = 0.3
    child = np.array(
        [r * math.cos(t) + h / 2 * math.sin(t), 0, -r * math.sin(t) + h / 2 * math.cos(t)]
    )
    length = np.linalg.norm(child - np.array([r, 0, -h / 2]))
    up, down, left, right = piston_strokes(0.0, t, r, h)
    assert down == pytest.approx(length - h) and down < 0 < up  # the inside piston shortens
    assert left == pytest.approx(right)


def test_crawler_collision_shapes_clear_the_floor_by_10_mm(spec, robot):
    from pydrake.geometry import Box, Capsule, Cylinder, Sphere

    inspector = robot.scene_graph.model_inspector()
    rng = np.random.default_rng(2)
    body = robot.plant.GetBodyByName("crawler_body")
    gids = inspector.GetGeometries(robot.plant.GetBodyFrameIdOrThrow(body.index()), Role.kProximity)
    assert len(gids) >= 3
    for _ in range(5):
        q = robot.random_q(rng, base_range_m=3.0)
        robot.set_q(q)
        X_WB = body.EvalPoseInWorld(robot.plant_context)
        z_min = np.inf
        for g in gids:
            shape, X_BG = inspector.GetShape(g), inspector.GetPoseInFrame(g)
            X_WG = X_WB @ X_BG
            if isinstance(shape, Box):
                corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
                pts = corners * 0.5 * np.array([shape.width(), shape.depth(), shape.height()])
                z_min = min(z_min, (X_WG.multiply(pts.T)).T[:, 2].min())
            else:
                assert isinstance(shape, Capsule | Cylinder | Sphere)
        assert z_min == pytest.approx(spec.crawler.floor_clearance_m, abs=1e-9)
        assert z_min >= 0.01 - 1e-9


def test_no_self_collision_at_zero_and_adjacent_links_filtered(robot):
    q0 = robot.q_default()
    robot.set_q(q0)
    query = robot.plant.get_geometry_query_input_port().Eval(robot.plant_context)
    assert query.ComputePointPairPenetration() == []
    inspector = robot.scene_graph.model_inspector()

    def geoms(name):
        body = robot.plant.GetBodyByName(name)
        return inspector.GetGeometries(
            robot.plant.GetBodyFrameIdOrThrow(body.index()), Role.kProximity
        )

    for a, b in [
        ("column", "boom"),
        ("boom", "segment0"),
        ("segment0", "segment1"),
        ("segment3", "wrist"),
        ("wrist", "slider"),
        ("slider", "hand"),
        ("hand", "jaw"),
    ]:
        assert inspector.CollisionFiltered(geoms(a)[0], geoms(b)[0]), (a, b)
    assert not inspector.CollisionFiltered(geoms("crawler_body")[0], geoms("segment2")[0])


def test_wrist_extremes_keep_the_hand_clear_of_the_arm(robot):
    """swing3 and the suspension at their limits: no self-contact closer than 20 mm."""
    query_port = robot.plant.get_geometry_query_input_port()
    inspector = robot.scene_graph.model_inspector()
    for swing3 in (robot.q_lower[robot.index("swing3")], robot.q_upper[robot.index("swing3")]):
        for susp in (robot.q_lower[robot.index("suspension")], 0.0):
            robot.set_q(robot.q_from_dict({"swing3": swing3, "suspension": susp}))
            query = query_port.Eval(robot.plant_context)
            pairs = query.ComputeSignedDistancePairwiseClosestPoints(0.02)
            names = [(inspector.GetName(p.id_A), inspector.GetName(p.id_B)) for p in pairs]
            assert not pairs, (swing3, susp, names)


def test_urdf_export_has_the_same_kinematics(spec, robot, tmp_path):
    path = tmp_path / "flexarm.urdf"
    path.write_text(generate_urdf(spec))
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(path))
    plant.Finalize()
    names = plant.GetPositionNames(**NAMES)
    assert sorted(names) == sorted(robot.position_names)
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    for _ in range(10):
        q = robot.random_q(rng, base_range_m=2.0)
        plant.SetPositions(ctx, np.array([q[robot.index(n)] for n in names]))
        p = plant.GetFrameByName("tcp").CalcPoseInWorld(ctx).translation()
        np.testing.assert_allclose(p, robot.p_WTcp(q), atol=1e-9)


def test_moving_the_crawler_moves_the_tcp_rigidly(robot):
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = robot.random_q(rng)
        q[robot.index("crawler_qz")] = 0.0  # base at the origin; then moved by X
        x, y, yaw = rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-np.pi, np.pi)
        q2 = q.copy()
        q2[robot.index("crawler_x")], q2[robot.index("crawler_y")] = x, y
        q2[robot.index("crawler_qz")] = yaw
        X = RigidTransform(RotationMatrix.MakeZRotation(yaw), [x, y, 0.0])
        np.testing.assert_allclose(robot.p_WTcp(q2), X.multiply(robot.p_WTcp(q)), atol=1e-9)


def test_console_parts_move_the_hand_the_named_way(robot):
    q0 = robot.q_default()
    p0 = robot.p_WTcp(q0)
    from flexdrake.cli.model import q_from_parts

    def moved(part, stroke=0.1):
        return robot.p_WTcp(q_from_parts(robot, {part: stroke}, q0)) - p0

    assert moved("bend_up")[2] > 0.05 and moved("bend_down")[2] < -0.05
    assert moved("bend_left")[1] > 0.05 and moved("bend_right")[1] < -0.05
    assert moved("swing2")[2] < -0.05 and moved("swing3")[2] < -0.01
    assert moved("swing1")[0] > 0.05  # tilts the column forward
    assert moved("turn1")[1] > 0.05  # yaw to the left
    assert moved("suspension", 0.1)[0] == pytest.approx(0.1)
    assert moved("crawler_forward", 0.5)[0] == pytest.approx(0.5)
    q = q_from_parts(robot, {"grip": 0.05}, robot.q_from_dict({"grip": 0.2}))
    assert q[robot.index("grip")] == pytest.approx(0.15)  # grip closes the jaws
    for part in robot.parts.values():
        for name, sign in part.positions:
            assert name in robot.position_names and sign in (-1.0, 1.0)


@pytest.mark.parametrize(
    "override, field",
    [
        ("arm: {root_length_m: -0.2}", "arm.root_length_m"),
        ("arm: {sets: [{name: a, length_m: -1.0}]}", "arm.sets[0].length_m"),
        ("arm: {bend_limit_deg: 95.0}", "arm.bend_limit_deg"),
        ("column: {swing1: {lower_deg: 10.0, upper_deg: -10.0}}", "column.swing1.lower"),
        ("wrist: {grip: {rate_m_s: 0.0}}", "wrist.grip.rate_m_s"),
        ("arm: {lenght_m: 1.0}", "lenght_m"),
        ("crawler: {floor_clearance_m: -0.01}", "crawler.floor_clearance_m"),
        ("arm: {piston_offset_m: 0.2}", "arm.piston_offset_m"),
    ],
)
def test_bad_spec_names_the_field(override, field):
    with pytest.raises(SpecError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_spec(overrides=override)


def test_bad_spec_file(tmp_path):
    with pytest.raises(SpecError, match="file not found"):
        load_spec(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        DEFAULT_SPEC_PATH.read_text().replace("bend_limit_deg: 22.5", "bend_limit_deg: 120")
    )
    with pytest.raises(SpecError, match=r"bad.yaml.*arm.bend_limit_deg"):
        load_spec(bad)


def test_joints_per_set_is_a_parameter():
    spec = load_spec(overrides="arm: {joints_per_set: 3}")
    robot = build(spec)
    assert len(robot.arm_joints) == 6 and "arm5_qy" in robot.position_names
    assert robot.arm_arc_lengths[-1] == pytest.approx(spec.arm.length)


def test_robot_holds_its_description_and_fresh_contexts(robot, spec):
    """The robot carries describe(spec), made once; new_context gives independent contexts
    of the same diagram (one per thread); cached makes a value once."""
    desc = robot.description
    assert [link.name for link in desc.links] == [link.name for link in describe(spec).links]
    for link in desc.links:
        assert robot.plant.HasBodyNamed(link.name, robot.instance)
    ctx_a, pc_a = robot.new_context()
    ctx_b, pc_b = robot.new_context()
    assert ctx_a is not ctx_b and ctx_a is not robot.context
    q = robot.q_default()
    q[robot.index("turn1")] = 0.7
    robot.plant.SetPositions(pc_a, q)
    np.testing.assert_array_equal(robot.plant.GetPositions(pc_a), q)
    np.testing.assert_array_equal(robot.plant.GetPositions(pc_b), robot.q_default())
    made = []
    first = robot.cached("test.key", lambda: made.append(1) or object())
    assert robot.cached("test.key", lambda: made.append(1) or object()) is first
    assert made == [1]
