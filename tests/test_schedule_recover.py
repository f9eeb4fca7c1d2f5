"""Recovery (MILP) against brute force on random small cases."""

from __future__ import annotations

import itertools
import random

import pytest
from test_schedule_cpm import random_schedule  # tests/ is on sys.path (rootdir conftest)

from flexdrake.schedule.critical import cpm
from flexdrake.schedule.recovery import Option, apply_delays, recover


def brute_force(s, delays, options):
    """Every combination of options through the CPM: the least cost restoring the original
    finish, else the earliest finish and the least cost for it."""
    original = cpm(s).project_finish_h
    delayed = apply_delays(s, delays)
    extra = {a: h for a, k, h in delays if k == "duration"}
    ids = list(options)
    best = None
    for combo in itertools.product(*[range(len(options[a]) + 1) for a in ids]):
        t = delayed.copy()
        cost = 0.0
        for aid, k in zip(ids, combo, strict=True):
            if k:
                o = options[aid][k - 1]
                t.activities[aid].duration_h = o.duration_h + max(0.0, extra.get(aid, 0.0))
                cost += o.cost
        fin = cpm(t).project_finish_h
        key = (0.0 if fin <= original + 1e-9 else fin, cost)
        if best is None or key < best[0]:
            best = (key, fin, cost)
    (_, fin, cost) = best
    return fin <= original + 1e-9, fin, cost


@pytest.mark.parametrize("seed", range(25))
def test_recovery_matches_brute_force(seed):
    rng = random.Random(seed)
    s = random_schedule(rng.randint(4, 12), 1000 + seed)
    for a in s.activities.values():  # integral data: no ties lost to rounding
        a.duration_h = float(rng.randint(0, 8))
        for r in a.preds:
            r.lag_h = float(rng.randint(-3, 3))
    ids = list(s.activities)
    delays = [(rng.choice(ids), "duration", float(rng.randint(1, 10)))]
    if rng.random() < 0.3:
        delays.append((rng.choice(ids), "start", float(rng.randint(1, 5))))
    options = {}
    for aid in rng.sample(ids, min(len(ids), rng.randint(1, 4))):
        options[aid] = [
            Option(f"o{k}", float(rng.randint(0, 8)), float(rng.randint(0, 20)))
            for k in range(rng.randint(1, 3))
        ]
    r = recover(s, delays, options)
    ok, fin, cost = brute_force(s, delays, options)
    assert r.recoverable == ok
    assert r.finish_h == pytest.approx(fin, abs=1e-6) if not ok else r.finish_h <= fin + 1e-6
    assert r.cost == pytest.approx(cost, abs=1e-6)
    assert r.status.value == ("ok" if ok else "infeasible")


def test_no_options_cannot_recover():
    from flexdrake.schedule.model import Activity, Relation, Schedule

    s = Schedule({"A": Activity("A", "a", 2.0), "B": Activity("B", "b", 3.0, [Relation("A")])})
    r = recover(s, [("A", "duration", 5.0)], {})
    assert not r.recoverable and r.finish_h == pytest.approx(10.0) == r.delayed_finish_h
    assert r.cost == 0 and r.choices == {}
