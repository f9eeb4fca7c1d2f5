"""The collision world against known geometry: the test field's CAD parts, a concave room.

Truth comes from the known meshes (trimesh's closest points, inside tests), independent of the
distance field and the sphere trees; the fast path must never call a touching pose free.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh

from flexdrake.errors import FlexdrakeError, InputError
from flexdrake.robot import build, load_spec
from flexdrake.scans.virtual import test_field_scene as field_scene
from flexdrake.world import WorldConfig, build_world
from flexdrake.world.field import FieldPart, build_field
from flexdrake.world.kinematics import Kinematics
from flexdrake.world.lattice import clip_above
from flexdrake.world.shapes import robot_shapes, signed_distance
from flexdrake.world.spheres import build_sphere_tree

GRID = 0.04
RUBBLE_APEX = np.array([-1.0, -1.6, 0.12])  # the test field's rubble cone


def _hand_over_rubble(robot, height):
    """q with the tcp ``height`` m above the rubble's apex and the gripper pointing down
    (least squares on the tcp pose; crawler north of the cone, facing south)."""
    from scipy.optimize import least_squares

    free = ["crawler_y", "turn1", "swing2", "swing3", "arm0_qy", "arm1_qy", "arm2_qy", "arm3_qy"]
    base = robot.q_from_dict({"crawler_x": -0.7, "crawler_qz": -math.pi / 2, "grip": 0.1})
    idx = [robot.index(n) for n in free]

    def q_of(x):
        q = base.copy()
        q[idx] = x
        return q

    def residual(x):
        X = robot.X_WTcp(q_of(x))
        z = X.rotation().matrix()[:, 2]
        err = X.translation() - (RUBBLE_APEX + np.array([0.0, 0.0, height]))
        return np.r_[err, 0.5 * (z + np.array([0.0, 0.0, 1.0])), 0.01 * x[2:]]

    lo = [-0.3, -1.0, -0.7, -1.5] + [-0.39] * 4
    hi = [0.1, 1.0, 1.5, 1.5] + [0.39] * 4
    x0 = np.array([0.0, 0.0, 0.3, 0.5, 0.2, 0.2, 0.2, 0.2])
    sol = least_squares(residual, x0, bounds=(lo, hi))
    q = q_of(sol.x)
    assert np.linalg.norm(residual(sol.x)[:3]) < 0.03
    return q


@pytest.fixture(scope="module")
def robot():
    return build(load_spec())


@pytest.fixture(scope="module")
def field_world(robot):
    return build_world(
        robot, field_scene(), config=WorldConfig(grid_m=GRID, verify_spacing_m=0.008)
    )


def _random_q(robot, rng, n, base_range=1.0):
    return np.array([robot.random_q(rng, base_range) for _ in range(n)])


def test_fk_matches_drake(robot):
    kin = Kinematics(robot)
    rng = np.random.default_rng(3)
    Q = _random_q(robot, rng, 10, 3.0)
    R, p = kin.poses(Q)
    for i, q in enumerate(Q):
        robot.set_q(q)
        for k, name in enumerate(kin.link_names):
            X = robot.plant.GetBodyByName(name).EvalPoseInWorld(robot.plant_context)
            assert np.abs(X.rotation().matrix() - R[i, k]).max() < 1e-9
            assert np.abs(X.translation() - p[i, k]).max() < 1e-9


def test_sphere_trees_contain_the_shapes(robot):
    kin = Kinematics(robot)
    shapes = robot_shapes(robot, kin.link_names)
    tree = build_sphere_tree(shapes)
    assert tree.leaf_overshoot_max <= 0.0105
    rng = np.random.default_rng(0)
    for si, s in enumerate(shapes):
        P = rng.uniform(-s.bounding_radius, s.bounding_radius, (1500, 3))
        P = P[signed_distance(s.kind, s.dims, P) <= 0]
        P_L = P @ s.R_LS.T + s.p_LS
        for nodes in (
            tree.roots[tree.shape[tree.roots] == si],
            np.flatnonzero(tree.leaf & (tree.shape == si)),
        ):
            gap = np.linalg.norm(P_L[:, None] - tree.centre_L[nodes][None], axis=2)
            assert (gap - tree.radius[nodes][None]).min(axis=1).max() <= 1e-12, s.name
        # overshoot: sphere surface points are within the stored overshoot of the shape
        leaves = np.flatnonzero(tree.leaf & (tree.shape == si))[:50]
        u = rng.normal(size=(len(leaves), 3))
        u /= np.linalg.norm(u, axis=1)[:, None]
        y_L = tree.centre_L[leaves] + tree.radius[leaves, None] * u
        y_S = (y_L - s.p_LS) @ s.R_LS
        assert (signed_distance(s.kind, s.dims, y_S) <= tree.overshoot[leaves] + 1e-12).all()


BOXES = [  # a U of three touching boxes (concave), lo and hi corners
    ((-0.5, -0.5, 0.0), (0.5, -0.3, 0.6)),
    ((-0.7, -0.5, 0.0), (-0.5, 0.5, 0.6)),
    ((-0.5, 0.3, 0.0), (0.5, 0.5, 0.6)),
]


def _box(lo, hi):
    lo, hi = np.array(lo), np.array(hi)
    return trimesh.creation.box(
        extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2)
    )


def _truth(x):
    """Signed distance to the U (inside: negative) and an open square shell of four walls
    x, y = +-1, z in [0, 1.2], computed analytically."""
    d = np.full(len(x), np.inf)
    inside = np.zeros(len(x), bool)
    for lo, hi in BOXES:
        c, e = (np.array(lo) + hi) / 2, np.array(hi) - lo
        sd = signed_distance("box", e, x - c)
        inside |= sd < 0
        d = np.minimum(d, np.abs(sd))
    for axis in (0, 1):
        other = 1 - axis
        for s in (-1.0, 1.0):
            gap_o = np.maximum(np.abs(x[:, other]) - 1.0, 0.0)
            gap_z = np.maximum(np.maximum(-x[:, 2], x[:, 2] - 1.2), 0.0)
            d = np.minimum(d, np.sqrt((x[:, axis] - s) ** 2 + gap_o**2 + gap_z**2))
    return np.where(inside, -d, d)


def test_field_bounds_bracket_the_true_distance():
    h = 0.05
    u = trimesh.util.concatenate([_box(lo, hi) for lo, hi in BOXES])
    tube = trimesh.creation.box(extents=[2.0, 2.0, 1.2])
    tube.apply_translation([0, 0, 0.6])
    keep = np.abs(tube.face_normals[:, 2]) < 0.5  # the four walls only: an open surface
    parts = [
        FieldPart("u", np.asarray(u.vertices), np.asarray(u.faces), "solid"),
        FieldPart("shell", np.asarray(tube.vertices), np.asarray(tube.faces)[keep], "surface"),
    ]
    fld = build_field(parts, h, band_m=0.15, pad_m=0.3)
    rng = np.random.default_rng(1)
    x = rng.uniform([-1.2, -1.2, -0.2], [1.2, 1.2, 1.4], (3000, 3))
    lo, hi = fld.bounds(x)
    d = _truth(x)
    assert (lo <= d + 1e-6).all()  # never above the truth
    assert (hi >= d - 1e-6).all()
    near = d < 0.15
    assert ((d - lo)[near] <= fld.worst_gap_m()).all()
    assert np.median((d - lo)[near & (d > 0)]) < 0.35 * h  # and usually much tighter


def test_clip_above_keeps_exactly_the_upper_part():
    box = trimesh.creation.box(extents=[1, 1, 1])
    V, F = clip_above(np.asarray(box.vertices), np.asarray(box.faces), 0.1)
    assert V[:, 2].min() >= 0.1 - 1e-12
    area = trimesh.Trimesh(V, F, process=False).area
    assert area == pytest.approx(1.0 + 4 * 0.4, rel=1e-9)  # top face + four side strips


def test_free_in_the_middle_and_touching_a_wall(robot, field_world):
    w = field_world
    # arm raised over the free middle of the field: clearly free
    q_free = robot.q_from_dict({"swing2": -0.6, "arm1_qy": -0.2, "swing3": 0.5})
    exact = w.verify(q_free)
    assert exact.free and exact.env_clearance_m > 0.15
    rep = w.check(q_free)
    assert rep.free and rep.env_clearance_m <= exact.env_clearance_m + 1e-6
    # the crawler driven 5 mm into the east wall (x = 2.5): colliding, with the wall named
    x_touch = 2.5 - 0.5 * robot.spec.crawler.length_m + 0.005
    q_wall = robot.q_from_dict({"crawler_x": x_touch, "turn1": math.pi / 2, "swing2": -0.6})
    rep = w.check(q_wall)
    assert rep.colliding
    assert ("crawler_body", "wall_1") in {(c.link, c.other) for c in rep.contacts}
    # standing on the floor is not a contact (the 10 mm floor rule) ...
    assert not any(c.other == "floor" for c in w.check(q_free).contacts)
    # ... but the hand in the floor is
    q_floor = robot.q_from_dict({"swing2": 1.2, "swing3": 0.3})
    rep = w.check(q_floor)
    assert w.verify(q_floor).colliding and rep.colliding


def test_random_configurations_no_false_free(robot, field_world):
    w = field_world
    rng = np.random.default_rng(7)
    Q = _random_q(robot, rng, 60, 1.2)
    many = w.check_many(Q)
    acc = w.check_many(Q, accurate=True)
    for i, q in enumerate(Q):
        exact = w.verify(q)
        if acc.free[i]:
            assert exact.min_clearance_m >= w.margin_m, i
        # the sampled exact clearance is >= the truth >= the fast lower bound (depths of
        # penetration are measured differently, so compare where nothing penetrates)
        if exact.min_clearance_m > 0:
            assert many.min_clearance_m[i] <= exact.min_clearance_m + 1e-6
        if many.free[i]:
            assert exact.min_clearance_m >= w.margin_m, i
    # clearances agree with the truth within the per-check deviation bound
    for i, q in enumerate(Q[:25]):
        rep = w.check(q)
        assert rep.colliding == acc.colliding[i]
        exact = w.verify(q)
        if 0 < exact.min_clearance_m < w.config.horizon_m:
            assert rep.min_clearance_m <= exact.min_clearance_m + 1e-6
            truth_low = exact.min_clearance_m - exact.deviation_m
            assert truth_low - rep.min_clearance_m <= rep.deviation_m + 1e-6
            assert rep.deviation_m <= w.deviation_bound_far_m + 1e-6
            if exact.min_clearance_m < w.near_band_m:
                assert truth_low - rep.min_clearance_m <= w.deviation_bound_m + 1e-6


def test_hand_touching_the_rubble_is_a_rubble_contact(robot, field_world):
    w = field_world
    q_down = _hand_over_rubble(robot, -0.03)  # jaws around the apex
    q_up = q_down.copy()
    q_up[robot.index("swing2")] -= 0.2  # the arm lifted: hand well above the cone
    assert w.check(q_up).free
    assert w.verify(q_down).colliding
    path = w.check_path(np.array([q_up, q_down]))
    assert path.status == "colliding" and path.index == 0 and 0 < path.t < 1
    first = {(c.link, c.other) for c in path.report.contacts}
    assert any(other == "rubble" and link in ("hand", "jaw") for link, other in first), first
    # the moment of contact: one step earlier the fast path still says free
    Q, _, _ = w.interpolate(np.array([q_up, q_down]), math.radians(0.5), 0.005)
    k = int(np.flatnonzero(np.all(np.isclose(Q, path.q), axis=1))[0])
    assert w.check(Q[k - 1]).free
    # and the exact verifier puts the hand within reach of the rubble there
    exact = w.verify(path.q)
    assert exact.env_clearance_m < w.margin_m + w.deviation_bound_m


def test_check_path_steps_bound_the_motion(robot, field_world):
    w = field_world
    qa = robot.q_from_dict({"swing2": -0.6})
    qb = robot.q_from_dict({"swing2": -0.6, "turn1": 0.3, "arm1_qx": 0.2})
    Q, _, _ = w.interpolate(np.array([qa, qb]), math.radians(0.5), 0.005)
    assert np.abs(np.diff(Q, axis=0)).max() <= math.radians(0.5) + 1e-12
    assert w.max_displacement(Q[:-1], Q[1:]).max() <= 0.005 + 1e-9
    path = w.check_path(np.array([qa, qb]))
    assert path.status == "ok" and path.n_checked == len(Q)


def test_invariance_under_a_rigid_motion_of_room_and_base(robot):
    rng = np.random.default_rng(11)
    theta, shift = 0.7, np.array([0.6, -0.4, 0.0])
    T = trimesh.transformations.rotation_matrix(theta, [0, 0, 1])
    T[:3, 3] = shift
    scene = field_scene()
    moved = {k: m.copy().apply_transform(T) for k, m in scene.items()}
    cfg = WorldConfig(grid_m=0.05)
    w0 = build_world(
        robot, {k: scene[k] for k in ("floor", "wall_1", "rubble", "pipe_3")}, config=cfg
    )
    w1 = build_world(
        robot, {k: moved[k] for k in ("floor", "wall_1", "rubble", "pipe_3")}, config=cfg
    )
    Q = _random_q(robot, rng, 40, 1.5)
    Q1 = Q.copy()
    ix, iy, iz = (robot.index(n) for n in ("crawler_x", "crawler_y", "crawler_qz"))
    xy = Q[:, [ix, iy]] @ T[:2, :2].T + shift[:2]
    Q1[:, ix], Q1[:, iy], Q1[:, iz] = xy[:, 0], xy[:, 1], Q[:, iz] + theta
    m0, m1 = w0.check_many(Q), w1.check_many(Q1)
    for i in range(len(Q)):
        e0, e1 = w0.verify(Q[i]), w1.verify(Q1[i])
        assert e0.colliding == e1.colliding
        assert e0.min_clearance_m == pytest.approx(e1.min_clearance_m, abs=2e-3)
        # the fast verdict may differ only where the truth is within the deviation bound
        if abs(e0.min_clearance_m - w0.margin_m) > w0.deviation_bound_m + 0.005:
            assert m0.colliding[i] == m1.colliding[i], i


def test_bad_input_gives_named_errors(robot, field_world, tmp_path):
    w = field_world
    with pytest.raises(InputError, match="shape"):
        w.check(np.zeros(robot.nq + 1))
    q = robot.q_default()
    q[3] = np.nan
    with pytest.raises(InputError, match="turn1"):
        w.check(q)
    with pytest.raises(InputError, match="Q"):
        w.check_many(np.zeros((3, robot.nq - 1)))
    empty = tmp_path / "empty.obj"
    empty.write_text("")
    with pytest.raises(FlexdrakeError, match="empty"):
        build_world(robot, str(empty))
    with pytest.raises(FlexdrakeError, match="not found"):
        build_world(robot, str(tmp_path / "missing.stl"))


def test_clearance_gradient_matches_finite_differences(robot, field_world):
    w = field_world
    # arm straight towards the east wall (x = 2.5): moving the crawler by +dx closes the gap
    q = robot.q_from_dict({"crawler_x": -0.95})
    cg = w.clearance_gradient(q)
    assert 0.02 < cg.env_clearance_m < 0.4, cg.env_clearance_m
    assert cg.env_gradient[robot.index("crawler_x")] == pytest.approx(-1.0, abs=0.03)
    assert abs(cg.env_gradient[robot.index("crawler_y")]) < 0.03
    # robot-robot: Drake's witness gradient against finite differences of the exact distance
    rng = np.random.default_rng(2)
    for _ in range(200):
        q = robot.random_q(rng, 0.0)
        cg = w.clearance_gradient(q)
        if cg.self_links[0] != "crawler_body" and 0.005 < cg.self_clearance_m < 0.09:
            break
    else:
        pytest.fail("no configuration with a nearby robot-robot pair")
    d = cg.self_gradient / np.linalg.norm(cg.self_gradient)

    def pair(qq):
        dists = [s.distance_m for s in w.self_pairs(qq, 0.3)]
        names = [(s.link_a, s.link_b) for s in w.self_pairs(qq, 0.3)]
        return dists[names.index(cg.self_links)]

    fd = (pair(q + 1e-5 * d) - pair(q - 1e-5 * d)) / 2e-5
    assert fd == pytest.approx(np.linalg.norm(cg.self_gradient), rel=1e-3)
