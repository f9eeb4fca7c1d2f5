"""The lazy roadmap (flexdrake.planning.roadmap) and the batched path checks under it
(flexdrake.world.paths): the displacement bound against Drake's own kinematics, the batched
verdicts against ``check_path``, and roadmap paths past a pillar checked independently."""

import itertools

import numpy as np
import pytest
import trimesh


@pytest.fixture(scope="module")
def robot():
    from flexdrake.robot import build

    return build()


@pytest.fixture(scope="module")
def pillar_world(robot):
    from flexdrake.world.build import build_world

    pillar = trimesh.creation.box(extents=[0.4, 0.4, 1.5])
    pillar.apply_translation([2.2, 1.4, 0.75])
    floor = trimesh.creation.box(extents=[5.0, 5.0, 0.1])
    floor.apply_translation([0.8, 0.0, -0.05])
    return build_world(robot, {"pillar": pillar, "floor": floor}, margin_m=0.02)


def _random_arm(robot, rng, n):
    Q = np.tile(robot.q_default(), (n, 1))
    for i, name in enumerate(robot.position_names):
        if not name.startswith("crawler") and name != "grip":
            Q[:, i] = rng.uniform(robot.q_lower[i], robot.q_upper[i], n)
    return Q


def _drake_points(robot, world, q):
    """World positions (n, 3) of every sphere-tree centre, by Drake's plant (not by the
    world's own kinematics)."""
    plant = robot.plant
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    t = world.tree
    out = np.empty((len(t.radius), 3))
    for li, name in enumerate(world.kin.link_names):
        sel = np.flatnonzero(t.link == li)
        if len(sel) == 0:
            continue
        X = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName(name))
        out[sel] = (X.rotation().matrix() @ t.centre_L[sel].T).T + X.translation()
    return out


def test_the_displacement_bound_holds_for_every_point(robot, pillar_world):
    """``max_displacement`` bounds how far every sphere centre moves (by Drake's FK), over
    random pairs near and far; ``max_displacement_along`` gives the same bounds."""
    w = pillar_world
    rng = np.random.default_rng(5)
    Qa = _random_arm(robot, rng, 12)
    Qb = Qa + rng.uniform(-1.0, 1.0, Qa.shape) * rng.choice([0.01, 0.1, 0.5], (12, 1))
    Qb = np.clip(Qb, robot.q_lower, robot.q_upper)
    bound = w.max_displacement(Qa, Qb)
    for a, b, m in zip(Qa, Qb, bound, strict=True):
        moved = np.linalg.norm(_drake_points(robot, w, b) - _drake_points(robot, w, a), axis=1)
        assert moved.max() <= m + 1e-9
        assert m <= 50 * moved.max() + 1e-6  # a bound, not a blanket
    Q = np.vstack([Qa[0], Qb[0], Qa[1]])
    along = w.max_displacement_along(Q)
    assert np.allclose(along, w.max_displacement(Q[:-1], Q[1:]), rtol=0.0, atol=1e-12)


def test_batched_verdicts_never_free_where_check_path_is_not(robot, pillar_world):
    """check_paths (a coarse pre-pass, then the fine samples coarse to fine): a path it
    calls free is free by check_path, and every path check_path blocks it blocks too;
    non-vacuous (both verdicts occur)."""
    w = pillar_world
    rng = np.random.default_rng(23)
    q_base = robot.q_from_dict({"swing2": 0.3, "swing1": 0.3})
    paths = []
    for _ in range(30):
        W = np.tile(q_base, (3, 1))
        W[:, robot.index("turn1")] = rng.uniform(-0.5, 1.6, 3)
        W[:, robot.index("swing2")] = rng.uniform(-0.3, 0.6, 3)
        paths.append(W)
    from flexdrake.world.paths import check_paths

    batch = check_paths(w, paths)
    single = np.array([w.check_path(W).free for W in paths])
    assert not (batch & ~single).any()
    # where only the batch blocks a path, a point of the path does touch (the pre-pass
    # samples points of the segments that check_path's samples step over)
    for i in np.flatnonzero(single & ~batch):
        u = np.linspace(0.0, 1.0, 2001)[:, None]
        W = paths[i]
        Q = np.vstack([W[k] + u * (W[k + 1] - W[k]) for k in range(len(W) - 1)])
        assert not w.check_many(Q).free.all(), i
    assert batch.any() and (~single).any()


def test_the_roadmap_finds_a_checked_path_past_the_pillar(robot, pillar_world):
    """The straight turn is blocked by the pillar; the roadmap's path ends at the start and
    the goal, keeps the limits, is free by check_path, and the same seed gives it again.
    Every node of the roadmap is free by the default check."""
    from flexdrake.planning import roadmap
    from flexdrake.planning.path import moving_indices

    w = pillar_world
    q0 = robot.q_from_dict({"swing2": 0.3, "turn1": 0.2, "swing1": 0.3})
    q1 = robot.q_from_dict({"swing2": 0.3, "turn1": 1.0, "swing1": 0.3})
    assert w.check_path(np.array([q0, q1])).colliding
    idx = moving_indices(robot, q0, q1)
    paths = []
    for _ in range(2):
        rm = roadmap.build_roadmap(w, q0, idx, seed=3, n_uniform=800)
        W, fig = roadmap.search(w, rm, q0, q1[None], time_s=120.0, max_rounds=800)
        assert W is not None, fig
        paths.append(W)
    W = paths[0]
    assert np.array_equal(W, paths[1])
    assert np.array_equal(W[0], q0) and np.array_equal(W[-1], q1)
    assert robot.limit_violation(W).max() <= 1e-9
    assert w.check_path(W).free
    assert w.check_many(rm.full(rm.X[: rm.n_fixed])).free.all()


def test_the_kto_first_guess_runs_along_the_path():
    """The KTO's first guess (refine._corner_guess): a clamped cubic B-spline (scipy's
    BSpline, not Drake's) through the control points stays on the polyline to rounding,
    passes every corner, and starts and ends at rest; random polylines in 5 dimensions."""
    from scipy.interpolate import BSpline

    from flexdrake.planning.refine import _corner_guess

    rng = np.random.default_rng(17)
    for k in (2, 3, 4, 5):
        W = rng.uniform(-1.0, 1.0, (k, 5))
        K = max(12, 4 + 3 * (k - 2) + (k - 1))
        C = _corner_guess(W, K)
        assert C.shape == (K, 5)
        knots = np.concatenate([[0.0] * 3, np.linspace(0.0, 1.0, K - 2), [1.0] * 3])
        curve = BSpline(knots, C, 3)
        u = np.linspace(0.0, 1.0, 2001)
        P = curve(u)

        def dist(p, W=W):
            best = np.inf
            for a, b in itertools.pairwise(W):
                t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
                best = min(best, np.linalg.norm(p - (a + t * (b - a))))
            return best

        assert max(dist(p) for p in P) <= 1e-12
        for w in W:  # every corner (and both ends) on the curve
            assert np.min(np.linalg.norm(P - w, axis=1)) <= 1e-3
        d = curve.derivative()(np.array([0.0, 1.0]))
        assert np.abs(d).max() <= 1e-12
    assert _corner_guess(rng.uniform(size=(6, 3)), 12) is None  # no room for 4 corners
