"""The moment of contact (issue 23, section 1): a robot shape that cuts the room's triangles is
touching, however deep; a closed room gives the depth as a negative clearance, an open one
(a scan) says that its figure is a distance to the surface.

Every verdict is compared with an independent measure of the same geometry:

* triangles against primitives: a barycentric grid on each triangle and the primitive's
  analytic signed distance (1-Lipschitz, so the grid's minimum is within a grid step of the
  truth);
* postures: the robot moved along +x into a wall at x = X_W, whose true signed clearance is
  X_W minus the robot's support in +x (from the primitives' poses, in closed form); and the
  arm lowered into a box, whose true clearance is the analytic box distance over dense
  samples of the primitives (spacing 2.5 mm: within its cover of the truth, and the minimum
  of a box's convex distance over a convex primitive that does not reach the box's centre
  lies on the primitive's surface).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from trimesh.transformations import rotation_matrix, translation_matrix

from flexdrake.results import Status
from flexdrake.world import WorldConfig
from flexdrake.world.field import F32_EPS_M
from flexdrake.world.intersect import triangle_depth
from flexdrake.world.shapes import signed_distance, surface_samples
from flexdrake.world.verify import PROVEN_M

#: the exact verifier does not use the field: a coarse one builds fast
COARSE = WorldConfig(grid_m=0.05)
SLACK = 4 * F32_EPS_M  # open3d's float32 geometry (distances and closest points)
X_W = 3.37  # the wall's face: 50 mm beyond the finger at the default posture (x = 3.32)


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build, load_spec

    return build(load_spec())


def _grid_plane(x, y0, y1, z0, z1, step):
    """An open triangulated plane x = const (a scan's wall: not watertight)."""
    ys = np.arange(y0, y1 + 1e-9, step)
    zs = np.arange(z0, z1 + 1e-9, step)
    Y, Z = np.meshgrid(ys, zs, indexing="ij")
    V = np.column_stack([np.full(Y.size, x), Y.ravel(), Z.ravel()])
    nz = len(zs)
    F = []
    for i in range(len(ys) - 1):
        for j in range(nz - 1):
            a = i * nz + j
            F += [[a, a + nz, a + 1], [a + 1, a + nz, a + nz + 1]]
    return trimesh.Trimesh(V, np.array(F), process=False)


def _slab():
    """A closed wall 0.4 m thick from x = X_W (a solid)."""
    return trimesh.creation.box(
        extents=[0.4, 2.0, 2.0], transform=translation_matrix([X_W + 0.2, 0, 1.95])
    )


def _support_x(world, q):
    """max over the robot's primitives of x (closed forms per kind), metres."""
    R, p = world.kin.poses(q[None])
    best = -math.inf
    for s in world.shapes:
        Rs = R[0, s.link] @ s.R_LS
        c = R[0, s.link] @ s.p_LS + p[0, s.link]
        d = s.dims
        if s.kind == "box":
            m = c[0] + 0.5 * np.abs(Rs[0]) @ np.asarray(d[:3])
        elif s.kind == "capsule":
            m = c[0] + 0.5 * d[1] * abs(Rs[0, 2]) + d[0]
        elif s.kind == "cylinder":
            m = c[0] + 0.5 * d[1] * abs(Rs[0, 2]) + d[0] * math.sqrt(max(0.0, 1 - Rs[0, 2] ** 2))
        else:
            m = c[0] + d[0]
        best = max(best, m)
    return best


@pytest.fixture(scope="module")
def walls(robot):
    from flexdrake.world import build_world

    closed = build_world(robot, {"slab": _slab()}, config=COARSE)
    open_ = build_world(
        robot, {"wall": _grid_plane(X_W, -1.0, 1.0, 0.95, 2.95, 0.05)}, config=COARSE
    )
    return closed, open_


# -- triangles against primitives ------------------------------------------------------------


@pytest.mark.parametrize(
    "kind,dims",
    [
        ("box", (0.3, 0.26, 0.1)),
        ("cylinder", (0.3, 0.15)),
        ("capsule", (0.09, 0.5)),
        ("sphere", (0.1,)),
    ],
)
def test_triangle_depth_against_a_barycentric_grid(kind, dims):
    rng = np.random.default_rng(23)
    n, k = 400, 60
    T = rng.normal(scale=0.25, size=(n, 3, 3))
    T[n // 2 :] = T[n // 2 :, :1] + 0.05 * rng.normal(size=(n - n // 2, 3, 3))  # small ones
    hit, depth = triangle_depth(kind, dims, T)
    i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    keep = i + j <= k
    a, b = (i[keep] / k), (j[keep] / k)
    for t, h, dep in zip(T, hit, depth, strict=True):
        P = t[0] + a[:, None] * (t[1] - t[0]) + b[:, None] * (t[2] - t[0])
        sd = signed_distance(kind, dims, P).min()
        # every point of the triangle is within (longest edge) / k of a grid point
        step = max(np.linalg.norm(t[1] - t[0]), np.linalg.norm(t[2] - t[0])) / k + 1e-12
        if sd < 0:
            assert h, "a grid point inside the primitive: the triangle meets it"
        if h:
            assert sd <= step, "a hit needs a point of the triangle in the primitive"
            assert 0.0 <= dep <= -sd + step + 1e-12, "the depth is a lower bound"
        else:
            assert dep == 0.0
    if kind in ("capsule", "sphere"):  # exact there: r minus the core's distance
        for t, dep in zip(T[hit], depth[hit], strict=True):
            P = t[0] + a[:, None] * (t[1] - t[0]) + b[:, None] * (t[2] - t[0])
            step = max(np.linalg.norm(t[1] - t[0]), np.linalg.norm(t[2] - t[0])) / k
            assert dep >= -signed_distance(kind, dims, P).min() - 1e-12
            assert dep <= -signed_distance(kind, dims, P).min() + step


# -- pushing into a wall -----------------------------------------------------------------------


def test_push_into_a_closed_wall_and_an_open_one(robot, walls):
    closed, open_ = walls
    assert closed.clearance_kind == "signed" and open_.clearance_kind == "unsigned_distance"
    cover = closed.verifier.cover_m
    ix = robot.index("crawler_x")
    seen_touch = 0
    for dx in np.linspace(0.0, 0.25, 11):
        q = robot.q_default()
        q[ix] = dx
        true = X_W - _support_x(closed, q)  # signed clearance to the half-space x >= X_W
        rc, ro = closed.verify(q), open_.verify(q)
        # closed: the deepest sample, within the cover above the truth (both signs)
        assert true - SLACK <= rc.env_clearance_m <= true + cover + SLACK
        assert rc.clearance_kind == "signed"
        if abs(true) > SLACK:
            assert rc.touching == (true < 0) == (rc.min_clearance_m < 0)
            assert ro.touching == (true < 0) == (ro.min_clearance_m < 0)
        if true > SLACK:  # clear: an open wall's distance is the same distance
            assert true - SLACK <= ro.env_clearance_m <= true + cover + SLACK
        elif true < -SLACK:
            seen_touch += 1
            assert rc.status == ro.status == Status.COLLIDING
            assert ro.clearance_kind == "unsigned_distance"
            # the surface's depth in the robot: proven, and at most the penetration
            assert -ro.env_clearance_m >= PROVEN_M
            assert -ro.env_clearance_m <= -true + SLACK
            assert any(c.other == "wall" for c in ro.contacts)
            assert any(c.other == "slab" for c in rc.contacts)
            # the fast check never calls it free, and never clear of touching
            for w in (closed, open_):
                chk = w.check(q)
                assert chk.status == Status.COLLIDING and chk.touching in (True, None)
    assert seen_touch >= 6


def test_a_shape_wholly_inside_a_closed_solid_is_touching(robot):
    """A block around the hand (no triangle crosses the palm or the fingers): touching."""
    from flexdrake.world import build_world

    q = robot.q_default()
    block = trimesh.creation.box(
        extents=[0.8, 0.8, 0.8], transform=translation_matrix([3.1, 0, 1.95])
    )
    world = build_world(robot, {"block": block}, config=COARSE)
    R, p = world.kin.poses(q[None])
    res, _ = world.verifier.shape_results(R[0], p[0], 0.05)
    by = {r.shape: r for r in res}
    lo, hi = np.array([2.7, -0.4, 1.55]), np.array([3.5, 0.4, 2.35])
    for s in world.shapes:
        if s.link_name not in ("hand", "jaw"):
            continue
        # the primitive's corners, in the world: all inside the block
        h = 0.5 * np.asarray(s.dims[:3])
        corners = np.array(np.meshgrid(*[[-1, 1]] * 3, indexing="ij")).reshape(3, -1).T * h
        W = corners @ (R[0, s.link] @ s.R_LS).T + (R[0, s.link] @ s.p_LS + p[0, s.link])
        assert np.all((W > lo) & (W < hi))
        sd_corner = np.maximum(lo - W, W - hi).max(axis=1)  # analytic (inside: negative)
        r = by[s.name]
        assert r.touching and r.signed
        # every point of the primitive is at least as deep as its shallowest corner (the
        # box's signed distance is convex); the figure is the depth of a point of it
        assert r.distance_m <= sd_corner.max() + SLACK
        g = np.linspace(-1, 1, 21)
        P = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T * h
        P = P @ (R[0, s.link] @ s.R_LS).T + (R[0, s.link] @ s.p_LS + p[0, s.link])
        step = float(np.linalg.norm(h)) / 10
        assert r.distance_m >= np.maximum(lo - P, P - hi).max(axis=1).min() - step - SLACK
    rep = world.verify(q)
    assert rep.touching and rep.min_clearance_m < 0 and rep.status == Status.COLLIDING
    assert world.check(q).status == Status.COLLIDING


def test_same_figures_after_a_rigid_motion_of_room_and_robot(robot, walls):
    """Rotate the open wall and the crawler's base about z and move them: the same figures."""
    from flexdrake.world import build_world

    _, open_ = walls
    yaw, shift = 0.7, np.array([1.3, -2.1, 0.0])
    X = translation_matrix(shift) @ rotation_matrix(yaw, [0, 0, 1])
    wall = _grid_plane(X_W, -1.0, 1.0, 0.95, 2.95, 0.05)
    wall.apply_transform(X)
    moved = build_world(robot, {"wall": wall}, config=COARSE)
    for dx in (0.02, 0.08, 0.2):
        q = robot.q_default()
        q[robot.index("crawler_x")] = dx
        q2 = q.copy()
        q2[robot.index("crawler_qz")] = yaw
        q2[robot.index("crawler_x")], q2[robot.index("crawler_y")] = (
            X[:3, :3] @ np.array([dx, 0.0, 0.0]) + shift
        )[:2]
        a, b = open_.verify(q), moved.verify(q2)
        assert a.touching == b.touching
        assert b.env_clearance_m == pytest.approx(a.env_clearance_m, abs=2 * SLACK + 1e-6)


# -- the command line --------------------------------------------------------------------------


def test_collide_exact_reports_touching_and_the_kind(robot, tmp_path, capsys):
    from flexdrake.cli.collide import cli as collide_cli

    wall, slab = tmp_path / "wall.obj", tmp_path / "slab.obj"
    _grid_plane(X_W, -1.0, 1.0, 0.95, 2.95, 0.1).export(wall)
    _slab().export(slab)
    csv = tmp_path / "q.csv"
    csv.write_text("crawler_x\n0.0\n0.089\n")  # clear by 50 mm; 39 mm deep
    cfg = tmp_path / "world.yaml"
    cfg.write_text("grid_m: 0.05\n")
    for env, kind in ((wall, "unsigned_distance"), (slab, "signed")):
        rc = collide_cli.main(
            args=[
                "--env",
                str(env),
                "--configs",
                str(csv),
                "--config",
                str(cfg),
                "--exact",
                "--json",
            ],
            standalone_mode=False,
        )
        out = json.loads(capsys.readouterr().out)
        assert rc == 1 and out["exact"]
        clear, deep = out["rows"]
        assert clear["status"] == "ok" and clear["touching"] is False
        assert clear["env_clearance_m"] == pytest.approx(0.05, abs=0.005)
        assert deep["status"] == "colliding" and deep["touching"] is True
        assert deep["clearance_kind"] == kind and deep["env_clearance_m"] < 0
        if kind == "signed":
            assert deep["env_clearance_m"] == pytest.approx(-0.039, abs=0.005)
        else:  # the wall's depth in the 30 mm finger: at most the penetration
            assert -0.039 - SLACK <= deep["env_clearance_m"] <= -PROVEN_M


# -- the manual run ----------------------------------------------------------------------------

#: a box below the hand's arc while swing2 lowers the arm (closed), and the same box open
#: (no bottom face: a scan sees only its top and sides)
BOX_LO, BOX_HI = np.array([2.3, -0.5, 0.2]), np.array([3.5, 0.5, 1.1])
OPS_LOWER = "part,amount,unit,duration_s,note\nswing2,40,deg,,lower the arm into the box\n"


def _box_mesh(open_bottom: bool):
    m = trimesh.creation.box(
        extents=BOX_HI - BOX_LO, transform=translation_matrix(0.5 * (BOX_LO + BOX_HI))
    )
    if open_bottom:
        keep = ~(np.asarray(m.triangles_center)[:, 2] < BOX_LO[2] + 1e-9)
        m = trimesh.Trimesh(m.vertices, m.faces[keep], process=False)
        assert not m.is_watertight
    return m


def _box_truth(world, Q, spacing=0.0025):
    """(n,) the robot's clearance to the box: min over dense surface samples of the
    primitives of the analytic box distance, and the samples' cover (m)."""
    out = np.full(len(Q), np.inf)
    cover = 0.0
    smp = {}
    for s in world.shapes:
        pts, cv = surface_samples(s.kind, s.dims, spacing)
        smp[s.name] = pts
        cover = max(cover, cv)
    centre, half = 0.5 * (BOX_LO + BOX_HI), 0.5 * (BOX_HI - BOX_LO)
    for i, q in enumerate(Q):
        R, p = world.kin.poses(q[None])
        for s in world.shapes:
            if s.link_name in world.floor_links:
                continue  # the crawler stays far from the box
            c = R[0, s.link] @ s.p_LS + p[0, s.link]
            d = np.abs(c - centre) - half
            sd_c = np.linalg.norm(np.maximum(d, 0.0)) + min(d.max(), 0.0)
            if sd_c - s.bounding_radius > min(out[i], 0.1):
                continue  # every point of the shape is farther (1-Lipschitz)
            W = smp[s.name] @ (R[0, s.link] @ s.R_LS).T + c
            d = np.abs(W - centre) - half
            sd = np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)
            out[i] = min(out[i], float(sd.min()))
    return out, cover


@pytest.mark.parametrize("open_bottom", [False, True])
def test_manual_first_contact_when_lowering_into_a_box(robot, open_bottom):
    from flexdrake.manual import ConsoleConfig, ops, simulate
    from flexdrake.world import build_world

    world = build_world(robot, {"box": _box_mesh(open_bottom)}, config=COARSE)
    cfg = ConsoleConfig(dt_s=0.02)
    run = simulate(ops.read_csv_text(OPS_LOWER, robot), world, robot.q_default(), cfg)
    assert run.status == Status.COLLIDING and run.first_contact_s is not None
    k = int(np.argmin(np.abs(run.t - run.first_contact_s)))
    kmin = int(np.argmin(np.abs(run.t - run.t_s)))
    # the truth up to a few samples past the first touch, and at the deepest exact check
    upto = min(k + 5, len(run.t))
    truth = np.full(len(run.t), np.nan)
    truth[:upto], cover = _box_truth(world, run.Q[:upto])
    truth[kmin] = _box_truth(world, run.Q[kmin : kmin + 1])[0][0]
    assert truth[0] > world.margin_m and truth[kmin] < -0.02  # it goes in deep
    # the truth lies in [sampled - cover, sampled]: before k nothing certainly touches, and
    # at k nothing is certainly clear
    assert np.all(truth[:k] > -SLACK)
    assert truth[k] < cover + SLACK
    # the first certain touch of the independent measure is not later than k either
    assert (truth[:upto] < -SLACK).any()
    assert k <= int(np.argmax(truth[:upto] < -SLACK))
    first = run.contacts[0]
    assert first["touching"] and first["first_touch_s"] == pytest.approx(run.first_contact_s)
    assert "box" in first["parts"] and len(first["p_W"]) == 3
    assert first["clearance_kind"] == ("unsigned_distance" if open_bottom else "signed")
    assert run.clearance_kind == first["clearance_kind"]
    assert run.min_clearance_m < 0 and run.min_clearance_lower_m <= run.min_clearance_m
    if not open_bottom:  # the depth of the deepest exact check: a signed clearance
        c_v = world.verifier.cover_m
        assert truth[kmin] - cover - SLACK <= run.min_clearance_m <= truth[kmin] + c_v + SLACK
    d = run.to_dict()
    assert d["first_contact_s"] == run.first_contact_s and d["clearance_kind"]
    assert d["first_within_margin_s"] <= d["first_contact_s"]


# -- the exact pass only where the bounds straddle the margin ----------------------------------


def test_check_many_same_verdicts_with_the_exact_pass_where_it_can_decide(robot, walls):
    """``check_many`` skips the exact pass where the field's upper bound is below the margin
    and stops at a configuration's first leaf that stays below it: the room verdicts equal
    those of the full exact pass on every row (random postures pushed at the closed wall)."""
    from flexdrake.world.exact import env_lower

    closed, _ = walls
    rng = np.random.default_rng(2312)
    Q = np.array([robot.random_q(rng, 0.3) for _ in range(300)])
    Q[:, robot.index("crawler_x")] = rng.uniform(-0.2, 0.6, len(Q))
    Q = Q[robot.limit_violation(Q) <= closed.config.limit_tol]
    many = closed.check_many(Q)
    R, p = closed.kin.poses(Q)
    fast = closed._env(R, p, decide=True, horizon=0.0)[0]
    full = np.maximum(fast, env_lower(closed, R, p))
    m = closed.margin_m
    assert np.array_equal(many.env_clearance_m >= m, full >= m)
    assert 0 < (full < m).sum() < len(Q)  # both verdicts occur
    assert np.all(many.env_clearance_m <= np.maximum(full, m) + 1e-12)  # lower bounds


def test_a_held_object_through_an_open_wall_is_touching(robot, walls):
    """A cylinder held along the gripper axis, 0.15 m beyond the fingers, pushed through the
    open wall: touching as soon as its end crosses the wall (the robot itself stays clear),
    and its figure is the wall's depth in the cylinder, min(r, penetration) here (the wall is
    perpendicular to the axis: the depth at the axis, exact)."""
    from flexdrake.world.held import HeldObject, with_held

    _, open_ = walls
    r, height = 0.04, 0.3
    X = np.eye(4)
    X[2, 3] = robot.spec.tcp_offset_m + 0.1
    hw = with_held(open_, HeldObject("cylinder", (r, height), "hand", X, None))
    q = robot.q_default()
    R, p = open_.kin.poses(q[None])
    k = open_.kin.link_names.index("hand")
    axis = R[0, k] @ X[:3, 2]
    centre = R[0, k] @ X[:3, 3] + p[0, k]
    assert abs(axis[0]) == pytest.approx(1.0)  # along +x at the default posture
    tip = centre[0] + 0.5 * height
    for pen in (-0.01, 0.005, 0.02, 0.05):
        qq = q.copy()
        qq[robot.index("crawler_x")] = X_W - tip + pen
        assert _support_x(open_, qq) < X_W - 0.05  # the robot itself is clear
        rep = hw.verify(qq)
        assert rep.touching == (pen > 0)
        if pen > 0:
            assert rep.min_clearance_m == pytest.approx(-min(r, pen), abs=SLACK)
            assert rep.status == Status.COLLIDING
        else:
            assert rep.min_clearance_m == pytest.approx(-pen, abs=hw._cover + SLACK)
