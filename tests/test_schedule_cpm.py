"""CPM against an independent longest-path computation, a textbook example, calendars."""

from __future__ import annotations

import datetime as dt
import random

import numpy as np
import pytest

from flexdrake.schedule.calendars import parse_calendar
from flexdrake.schedule.critical import cpm
from flexdrake.schedule.model import Activity, Relation, Schedule

TYPES = ("FS", "SS", "FF", "SF")


def random_schedule(n: int, seed: int, *, max_preds: int = 3) -> Schedule:
    """n activities, every relation type, lags in [-6, 6] h (often negative), some
    durations 0 (milestones); file order shuffled so the CPM must sort."""
    rng = random.Random(seed)
    ids = [f"T{k}" for k in range(n)]
    acts = []
    for k in range(n):
        preds = []
        for i in rng.sample(range(k), min(k, rng.randint(0, max_preds))):
            lag = rng.choice([0.0, 0.0, rng.uniform(-6, 6), float(rng.randint(-4, 4))])
            preds.append(Relation(ids[i], rng.choice(TYPES), round(lag, 3)))
        d = 0.0 if rng.random() < 0.05 else round(rng.uniform(0.1, 12.0), 3)
        acts.append(Activity(ids[k], f"task {k}", d, preds))
    rng.shuffle(acts)
    return Schedule({a.id: a for a in acts})


def longest_path_reference(s: Schedule):
    """Independent: the event graph (a start node and a finish node per activity, a source
    and a sink) solved by Bellman-Ford longest paths, vectorised, until nothing changes.

    Returns es, ef, ls, lf, total float, free float (dicts) and the finish."""
    ids = list(s.activities)
    k = {a: i for i, a in enumerate(ids)}
    n = len(ids)
    S = lambda i: i  # noqa: E731
    F = lambda i: n + i  # noqa: E731
    src, snk = 2 * n, 2 * n + 1
    u, v, w = [], [], []

    def edge(a, b, c):
        u.append(a)
        v.append(b)
        w.append(c)

    for a in s.activities.values():
        j, d = k[a.id], a.duration_h
        edge(S(j), F(j), d)
        edge(F(j), S(j), -d)
        edge(src, S(j), 0.0)
        edge(F(j), snk, 0.0)
        for r in a.preds:
            i = k[r.pred]
            frm = F(i) if r.type[0] == "F" else S(i)
            to = S(j) if r.type[1] == "S" else F(j)
            edge(frm, to, r.lag_h)
    u, v, w = np.array(u), np.array(v), np.array(w)

    def longest(uu, vv, start):
        dist = np.full(2 * n + 2, -np.inf)
        dist[start] = 0.0
        for _ in range(2 * n + 2):
            cand = dist[uu] + w
            new = dist.copy()
            np.maximum.at(new, vv, cand)
            if np.array_equal(new, dist):
                return dist
            dist = new
        raise AssertionError("positive cycle")

    fwd = longest(u, v, src)
    back = longest(v, u, snk)  # longest path from each node to the sink
    finish = fwd[snk]
    es = {a: fwd[S(k[a])] for a in ids}
    ef = {a: fwd[F(k[a])] for a in ids}
    ls = {a: finish - back[S(k[a])] for a in ids}
    lf = {a: finish - back[F(k[a])] for a in ids}
    tf = {a: lf[a] - ef[a] for a in ids}
    # free float as P6's: the least slack to a successor; to the project finish only without
    # one (a negative or start lag can let an activity run past the finish)
    has_succ = {r.pred for a in s.activities.values() for r in a.preds}
    ff = {a: np.inf if a in has_succ else finish - ef[a] for a in ids}
    for a in s.activities.values():
        for r in a.preds:
            own = ef[r.pred] if r.type[0] == "F" else es[r.pred]
            other = es[a.id] if r.type[1] == "S" else ef[a.id]
            ff[r.pred] = min(ff[r.pred], other - r.lag_h - own)
    return es, ef, ls, lf, tf, ff, finish


@pytest.mark.parametrize(
    "n,seed", [(1, 0), (2, 1), (5, 2), (12, 3), (30, 4), (80, 5), (200, 6), (500, 7), (500, 8)]
)
def test_cpm_matches_longest_paths(n, seed):
    s = random_schedule(n, seed)
    r = cpm(s)
    es, ef, ls, lf, tf, ff, finish = longest_path_reference(s)
    assert r.project_finish_h == pytest.approx(finish, abs=1e-5)
    for a in r.activities:
        for got, want in (
            (a.es_h, es[a.id]), (a.ef_h, ef[a.id]), (a.ls_h, ls[a.id]), (a.lf_h, lf[a.id]),
            (a.total_float_h, tf[a.id]), (a.free_float_h, ff[a.id]),
        ):  # fmt: skip
            assert got == pytest.approx(want, abs=1e-5), a
        assert a.critical == (tf[a.id] <= 1e-6)
    assert set(r.critical_path) == {a for a in tf if tf[a] <= 1e-6}
    assert r.critical_path  # a finite network always has a critical activity


def test_every_relation_type_and_negative_lag_in_the_sample():
    s = random_schedule(500, 7)
    rels = [r for a in s.activities.values() for r in a.preds]
    assert {r.type for r in rels} == set(TYPES)
    assert any(r.lag_h < 0 for r in rels) and any(r.lag_h > 0 for r in rels)


def test_textbook_reliable_construction():
    """Hillier & Lieberman, *Introduction to Operations Research* (McGraw-Hill), chapter
    "Project management with PERT/CPM": the Reliable Construction Co. project, 14
    activities in weeks. The book gives a 44-week project, the critical path
    A-B-C-E-F-J-L-N, and the slacks D 4, G 4, H 4, I 2, K 1, M 4 (ES/LS as below)."""
    rows = {
        "A": (2, ""), "B": (4, "A"), "C": (10, "B"), "D": (6, "C"), "E": (4, "C"),
        "F": (5, "E"), "G": (7, "D"), "H": (9, "E;G"), "I": (7, "C"), "J": (8, "F;I"),
        "K": (4, "J"), "L": (5, "J"), "M": (2, "H"), "N": (6, "K;L"),
    }  # fmt: skip
    acts = {
        k: Activity(k, k, d, [Relation(p) for p in ps.split(";") if p])
        for k, (d, ps) in rows.items()
    }
    r = cpm(Schedule(acts)).by_id()
    book = {  # activity: (ES, LS) in weeks, from the book's table of slacks
        "A": (0, 0), "B": (2, 2), "C": (6, 6), "D": (16, 20), "E": (16, 16), "F": (20, 20),
        "G": (22, 26), "H": (29, 33), "I": (16, 18), "J": (25, 25), "K": (33, 34),
        "L": (33, 33), "M": (38, 42), "N": (38, 38),
    }  # fmt: skip
    for k, (es, ls) in book.items():
        assert (r[k].es_h, r[k].ls_h) == (es, ls), k
    assert cpm(Schedule(acts)).project_finish_h == 44
    assert cpm(Schedule(acts)).critical_path == list("ABCEFJLN")


def test_5x8_calendar_dates_and_working_hour_floats():
    start = dt.datetime(2027, 1, 1, 8)  # a Friday
    acts = {
        "A": Activity("A", "a", 12.0),  # Fri 8-16 and Mon 8-12
        "B": Activity("B", "b", 4.0, [Relation("A", "FS", 0.0)]),  # Mon 12-16
        "C": Activity("C", "c", 2.0),  # float 14 working hours
        "D": Activity("D", "d", 8.0, [Relation("A", "FS", 8.0)]),
    }
    s = Schedule(acts, start=start)
    r = cpm(s, calendar="5x8").by_id()
    assert r["A"].ef_date == "2027-01-04T12:00:00"
    assert r["B"].es_date == "2027-01-04T12:00:00" and r["B"].ef_date == "2027-01-04T16:00:00"
    assert r["D"].es_date == "2027-01-05T12:00:00" and r["D"].ef_date == "2027-01-06T12:00:00"
    assert r["C"].total_float_h == pytest.approx(26.0)  # finish at 28 working hours
    # a holiday on Monday moves everything a day
    cal = parse_calendar("5x8", start=start, holidays=[dt.date(2027, 1, 4)])
    r2 = cpm(s, calendar=cal).by_id()
    assert r2["A"].ef_date == "2027-01-05T12:00:00"
    assert r2["A"].ef_h == r["A"].ef_h  # the same working hours


def test_mixed_calendars_lag_on_predecessor_calendar():
    """A 7x24 predecessor with a 16 h lag before a 5x8 successor: the lag runs on the
    predecessor's (continuous) calendar, then the successor waits for its working time."""
    start = dt.datetime(2027, 1, 1, 8)  # Friday
    c24 = parse_calendar("continuous", start=start)
    c58 = parse_calendar("5x8", start=start)
    acts = {
        "P": Activity("P", "p", 10.0, calendar="round"),  # Fri 08:00 -> 18:00
        "S": Activity("S", "s", 4.0, [Relation("P", "FS", 16.0)], calendar="day"),
    }
    s = Schedule(acts, {"round": c24, "day": c58}, "round", start)
    r = cpm(s).by_id()
    assert r["P"].ef_date == "2027-01-01T18:00:00"
    # 18:00 + 16 h continuous = Sat 10:00 -> the 5x8 successor starts Mon 08:00
    assert r["S"].es_date == "2027-01-04T08:00:00" and r["S"].ef_date == "2027-01-04T12:00:00"
    # the same lag on a 5x8 predecessor would be two working days
    s2 = Schedule(
        {"P": Activity("P", "p", 8.0, calendar="day"), "S": acts["S"]},
        {"round": c24, "day": c58}, "day", start,
    )  # fmt: skip
    r2 = cpm(s2).by_id()
    assert r2["S"].es_date == "2027-01-06T08:00:00"


def test_in_progress_and_done_activities():
    start = dt.datetime(2027, 1, 4, 8)
    acts = {
        "A": Activity("A", "a", 10.0, remaining_h=0.0, done=True),
        "B": Activity("B", "b", 10.0, [Relation("A")], remaining_h=3.0),
        "C": Activity("C", "c", 2.0, [Relation("B")]),
    }
    s = Schedule(acts, start=start, data_date=start + dt.timedelta(hours=5))
    r = cpm(s).by_id()
    assert r["B"].es_h == 5.0 and r["B"].ef_h == 8.0  # from the data date, remaining 3 h
    assert r["C"].ef_h == 10.0
