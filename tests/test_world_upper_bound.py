"""The field's upper bound decides contacts without the exact pass (issue 23 §4): in a
cluttered closed room no test saw (a generated plant room), random configurations whose
upper bound is below the margin are not free for the exact verifier (and touching where it
is below zero), the exact second opinion runs only where the two bounds straddle the margin,
nothing is called free that the verifier finds within the margin, and check and check_many
agree."""

from __future__ import annotations

import numpy as np
import pytest

from flexdrake.world import WorldConfig, build_world, exact


@pytest.fixture(scope="module")
def plant():
    from flexdrake.robot import build, load_spec
    from flexdrake.scans.rooms import plant_room

    robot = build(load_spec())
    room = plant_room(17).scene.combined()  # tests use seeds < 1000 (benchmarks >= 1000)
    world = build_world(robot, {"room": room}, config=WorldConfig(grid_m=0.05))
    rng = np.random.default_rng(2023)
    lo, hi = room.bounds
    centre, half = 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo) - 1.2, 0.2)
    Q = np.array([robot.random_q(rng, 0.0) for _ in range(70)])
    for name, k in (("crawler_x", 0), ("crawler_y", 1)):
        Q[:, robot.index(name)] = rng.uniform(centre[k] - half[k], centre[k] + half[k], len(Q))
    # and postures near contact (where the bounds straddle the margin): along the segments
    # from the free ones to a few in contact
    m = world.margin_m
    lower, upper, _ = world._env(*world.kin.poses(Q), decide=True, horizon=0.0)
    t = np.linspace(0.0, 1.0, 41)[:, None]
    seg = np.vstack([a + t * (b - a) for a in Q[lower >= m] for b in Q[upper < m][:6]])
    lo_s, up_s, _ = world._env(*world.kin.poses(seg), decide=True, horizon=0.0)
    near = seg[(lo_s < m) & (up_s >= m)]
    return robot, world, np.vstack([Q, near[:12]])


def test_upper_bound_below_the_margin_is_a_contact_for_the_exact_verifier(plant, monkeypatch):
    robot, world, Q = plant
    margin = world.margin_m
    R, p = world.kin.poses(Q)
    lower, upper, _ = world._env(R, p, decide=True, horizon=0.0)
    certain = upper < margin
    straddle = (lower < margin) & ~certain
    assert certain.sum() >= 20 and straddle.sum() >= 5 and (lower >= margin).sum() >= 2
    # the exact second opinion is asked about the straddling rows only
    asked = []
    real = exact.env_lower

    def spy(w, R_, p_, *a, **k):
        asked.append(len(R_))
        return real(w, R_, p_, *a, **k)

    monkeypatch.setattr(exact, "env_lower", spy)
    within = robot.limit_violation(Q) <= world.config.limit_tol
    many = world.check_many(Q)
    assert sum(asked) == int((straddle & within).sum())
    monkeypatch.undo()
    assert not many.free[certain].any()
    for i in range(len(Q)):
        v = world.verify(Q[i])
        # the truth lies within the sample cover below the verifier's figure (when clear)
        truly_within = v.min_clearance_m < margin
        if many.free[i]:
            assert not truly_within, (i, v.min_clearance_m)
        if certain[i]:
            assert v.status != "ok", (i, upper[i], v.env_clearance_m)
            assert v.env_clearance_m - v.deviation_m <= upper[i] + 1e-6 or v.touching
        if upper[i] < 0:
            assert v.touching, (i, upper[i])
    # a single check gives the batch's verdicts
    for i in range(0, len(Q), 3):
        assert world.check(Q[i]).status == many.statuses[i], i
