"""The way back a plan knows (issue 20 §5): when no path is found from where the plan stands,
the planner may go back along the free polylines it came by (``path._retreats``)."""

import numpy as np
import pytest

from flexdrake.planning.path import _retreats


def _poly(rng, a, n, nq=4):
    return np.vstack([a, a + np.cumsum(rng.normal(0.0, 0.1, (n - 1, nq)), axis=0)])


def test_retreats_go_back_along_the_history_step_by_step():
    rng = np.random.default_rng(0)
    P1 = _poly(rng, np.zeros(4), 3)
    P2 = _poly(rng, P1[-1], 4)
    P3 = _poly(rng, P2[-1], 2)
    back = list(_retreats([P1, P2, P3], P3[-1]))
    assert len(back) == 3
    # each way back starts where the plan stands and ends where an earlier step started
    for R, start in zip(back, (P3[0], P2[0], P1[0]), strict=True):
        assert np.array_equal(R[0], P3[-1]) and np.array_equal(R[-1], start)
    # the longest is the history reversed, vertex by vertex (no vertex dropped or added)
    whole = np.vstack([P1, P2[1:], P3[1:]])[::-1]
    assert np.array_equal(back[-1], whole)
    # at most ``most`` steps back
    assert len(list(_retreats([P1, P2, P3], P3[-1], most=2))) == 2


@pytest.mark.parametrize("case", ["elsewhere", "gap", "empty"])
def test_no_retreat_without_a_connected_way_back(case):
    rng = np.random.default_rng(1)
    P1 = _poly(rng, np.zeros(4), 3)
    P2 = _poly(rng, P1[-1] + (0.5 if case == "gap" else 0.0), 3)
    q0 = P2[-1] + (0.3 if case == "elsewhere" else 0.0)
    hist = [] if case == "empty" else [P1, P2]
    back = list(_retreats(hist, q0))
    if case == "gap":  # back along P2 only: P1 does not end where P2 starts
        assert len(back) == 1 and np.array_equal(back[0][-1], P2[0])
    else:
        assert back == []


@pytest.fixture(scope="module")
def pillar_world(tmp_path_factory):
    import trimesh

    from flexdrake.planning import Activity, load_world

    folder = tmp_path_factory.mktemp("pillar")
    pillar = trimesh.creation.box(extents=[0.4, 0.4, 1.5])
    pillar.apply_translation([2.2, 1.4, 0.75])
    floor = trimesh.creation.box(extents=[5.0, 5.0, 0.1])
    floor.apply_translation([0.8, 0.0, -0.05])
    trimesh.util.concatenate([pillar, floor]).export(folder / "room.stl")
    (folder / "a.yaml").write_text(
        "environment:\n  - {file: room.stl}\nmargin_m: 0.02\n"
        "start:\n  base: {x_m: 0.0, y_m: 0.0, yaw_deg: 0}\n  posture_deg: {swing2: -45}\n"
        "steps:\n  - {name: home, kind: posture, posture_deg: {swing2: -30}}\n"
    )
    _, _, world = load_world(Activity.load(folder / "a.yaml"))
    return world


def test_a_path_back_the_way_the_plan_came_when_nothing_else_is_found(pillar_world):
    """q0 -> q1 is blocked by the pillar, the plan came to q0 from h, and h -> q1 is free:
    with the RRTs and the roadmap given no budget, the path found goes back to h and on to
    q1, and the one path checker passes it whole."""
    from flexdrake.planning.path import plan_path

    world = pillar_world
    robot = world.robot
    rng = np.random.default_rng(4)
    arm = [i for i, n in enumerate(robot.position_names) if not n.startswith("crawler")]
    arm = [i for i in arm if robot.position_names[i] != "grip"]

    def draw():
        q = robot.q_from_dict({"swing2": -0.6})
        q[arm] = rng.uniform(robot.q_lower[arm], robot.q_upper[arm]) * 0.6
        return q if world.check(q).free else None

    def free(a, b):
        return world.check_path(np.array([a, b])).free

    case = None
    for _ in range(4000):
        h, q0, q1 = draw(), draw(), draw()
        if h is None or q0 is None or q1 is None:
            continue
        if free(q0, h) and free(h, q1) and not free(q0, q1):
            case = h, q0, q1
            break
    assert case is not None, "no such triple drawn in the pillar room"
    h, q0, q1 = case
    pr = plan_path(
        world, q0, q1, direct=False, iterations=0, roadmap_rounds=0, history=[np.array([h, q0])]
    )
    assert pr.status == "ok" and pr.planner == "retrace", pr.reason
    W = pr.waypoints
    assert np.array_equal(W[0], q0) and np.array_equal(W[-1], q1)
    assert any(np.array_equal(w, h) for w in W)
    assert world.check_path(W).free
