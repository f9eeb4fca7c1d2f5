"""The CPM on mixed calendars (each activity on its own; FS, SS, FF, SF, lags of both signs)
against an independent computation on a 15-minute grid, and the relationships checked on
the wall clock.

The rule (flexdrake.schedule.critical._passes_mixed): a relationship's date (the
predecessor's finish for FS/FF, its start for SS/SF) is moved by the lag in working time of
the predecessor's calendar; it then bounds the successor's start (FS, SS: the next working
instant of the successor's calendar) or its finish (FF, SF: the bound itself when the
successor's calendar works there or a period ends there, else the start of its next working
period), and the start is the finish less the duration on the activity's own calendar. The
backward pass mirrors it. The reference below computes the same rule with its own
arithmetic (arrays of working 15-minute slots built from the calendar's week and
exceptions), not with :class:`flexdrake.schedule.calendars.Calendar`.
"""

from __future__ import annotations

import datetime as dt
import random

import numpy as np
import pytest
from test_schedule_cpm import random_schedule  # tests/ is on sys.path (rootdir conftest)

from flexdrake.schedule.calendars import parse_calendar
from flexdrake.schedule.critical import cpm

START = dt.datetime(2027, 1, 4, 8)  # a Monday
Q = 4  # slots per hour
DAYS = 160
PRE = 20  # days of the grid before START (negative lags reach back)
K0 = PRE * 24 * Q  # the instant of START


def mixed_network(seed: int, n: int = 25):
    s = random_schedule(n, seed)
    rng = random.Random(seed)
    hol = [dt.date(2027, 1, 6), dt.date(2027, 1, 15)]
    s.calendars = {
        "day": parse_calendar("5x8", start=START, holidays=hol),
        "long": parse_calendar("6x10", start=START),
        "night": parse_calendar("4x10", start=START, holidays=[dt.date(2027, 1, 7)]),
    }
    s.default_calendar, s.start = "day", START
    for a in s.activities.values():
        a.calendar = rng.choice(["day", "long", "night"])
        a.duration_h = round(a.duration_h * Q) / Q
        for r in a.preds:
            r.lag_h = float(round(r.lag_h))
    return s


class Slots:
    """A calendar as working 15-minute slots: slot k is [k/4, (k+1)/4) h from START less
    PRE days; instants are slot boundaries k (START is K0)."""

    def __init__(self, cal):
        k = np.arange((PRE + DAYS) * 24 * Q)
        hour = 8.0 + k / Q  # START is 08:00
        day = (hour // 24).astype(int) - PRE
        tod = hour - 24 * (day + PRE)
        work = np.zeros(k.size, bool)
        for d in range(-PRE, DAYS):
            date = START.date() + dt.timedelta(days=d)
            ivs = cal.exceptions.get(date, cal.week[date.weekday()])
            m = day == d
            for a, b in ivs:
                work[m & (tod >= a) & (tod + 1.0 / Q <= b)] = True
        self.working = work
        self.count = np.concatenate([[0], np.cumsum(work)])  # working slots before instant k

    def first(self, w):  # the earliest instant with w working slots before it
        return int(np.searchsorted(self.count, w, side="left"))

    def last(self, w):  # the latest one
        return int(np.searchsorted(self.count, w, side="right")) - 1

    def shift(self, k, lag_slots):
        if lag_slots == 0:
            return k
        w = self.count[k] + lag_slots
        return self.first(w) if lag_slots > 0 else self.last(w)

    def next_start(self, k):
        return self.last(self.count[k])

    def prev_finish(self, k):
        return self.first(self.count[k])

    def finish_on(self, k):
        return k if k > 0 and self.working[k - 1] else self.next_start(k)

    def start_on(self, k):
        return k if self.working[k] else self.prev_finish(k)


def reference(s):
    """ES, EF, LS, LF (instants, slots) by the rule in the module docstring."""
    import networkx as nx

    slots = {name: Slots(c) for name, c in s.calendars.items()}
    acts = s.activities
    g = nx.DiGraph()
    g.add_nodes_from(acts)
    g.add_edges_from((r.pred, a.id) for a in acts.values() for r in a.preds)
    order = list(nx.topological_sort(g))
    cal = {k: slots[a.calendar] for k, a in acts.items()}
    d = {k: round(a.duration_h * Q) for k, a in acts.items()}
    es, ef, ls, lf = {}, {}, {}, {}
    for j in order:
        c, fb = cal[j], None
        sb = c.next_start(K0)
        for r in acts[j].preds:
            t = cal[r.pred].shift(
                ef[r.pred] if r.type[0] == "F" else es[r.pred], round(r.lag_h * Q)
            )
            if r.type[1] == "S":
                sb = max(sb, c.next_start(t))
            else:
                fb = t if fb is None else max(fb, t)
        if d[j] == 0:
            es[j] = ef[j] = sb if fb is None else max(sb, c.next_start(fb))
            continue
        st = sb
        if fb is not None:
            st = max(st, c.last(c.count[c.finish_on(fb)] - d[j]))
        es[j] = st
        ef[j] = c.first(c.count[st] + d[j])
        if fb is not None:
            ef[j] = max(ef[j], c.finish_on(fb))
    finish = max(ef.values())
    succs = {k: [] for k in acts}
    for a in acts.values():
        for r in a.preds:
            succs[r.pred].append((a.id, r))
    for i in reversed(order):
        c, lsb = cal[i], None
        lfb = c.prev_finish(finish)
        for j, r in succs[i]:
            t = c.shift(ls[j] if r.type[1] == "S" else lf[j], -round(r.lag_h * Q))
            if r.type[0] == "F":
                lfb = min(lfb, c.prev_finish(t))
            else:
                lsb = t if lsb is None else min(lsb, t)
        if d[i] == 0:
            lf[i] = ls[i] = lfb if lsb is None else min(lfb, c.start_on(lsb))
            continue
        f = lfb
        if lsb is not None:
            f = min(f, c.first(c.count[c.start_on(lsb)] + d[i]))
        lf[i] = f
        ls[i] = c.last(c.count[f] - d[i])
        if lsb is not None:
            ls[i] = min(ls[i], c.start_on(lsb))
    return es, ef, ls, lf, cal


def _slot(iso: str) -> int:
    h = (dt.datetime.fromisoformat(iso) - START).total_seconds() / 3600.0
    assert abs(h * Q - round(h * Q)) < 1e-6
    return round(h * Q) + K0


@pytest.mark.parametrize("seed", range(12))
def test_mixed_calendars_match_the_slot_reference(seed):
    s = mixed_network(seed, 40)
    es, ef, ls, lf, _ = reference(s)
    got = cpm(s).by_id()
    bad = [
        (
            k,
            name,
            getattr(got[k], f"{name}_date"),
            str(START + dt.timedelta(hours=(ref[k] - K0) / Q)),
        )
        for k in s.activities
        for name, ref in (("es", es), ("ef", ef), ("ls", ls), ("lf", lf))
        if _slot(getattr(got[k], f"{name}_date")) != ref[k]
    ]
    assert not bad, bad


@pytest.mark.parametrize("seed", range(12, 20))
def test_mixed_calendars_keep_every_relationship_on_the_wall_clock(seed):
    """The early dates: each duration is worked on the activity's own calendar, starts and
    finishes fall on its working time, and every relationship holds as wall-clock times
    (the lag walked on the predecessor's calendar), with one of them (or the project start)
    tight for each activity."""
    s = mixed_network(seed, 40)
    *_, cal = reference(s)
    got = cpm(s).by_id()
    es = {k: _slot(a.es_date) for k, a in got.items()}
    ef = {k: _slot(a.ef_date) for k, a in got.items()}
    for k, a in s.activities.items():
        c = cal[k]
        assert c.count[ef[k]] - c.count[es[k]] == round(a.duration_h * Q), k
        if a.duration_h:
            assert c.working[es[k]], k  # a start on working time
            assert c.working[ef[k] - 1] or c.working[ef[k]], k  # a finish at or next to it
        tight = es[k] == c.next_start(K0)
        for r in a.preds:
            t = cal[r.pred].shift(
                ef[r.pred] if r.type[0] == "F" else es[r.pred], round(r.lag_h * Q)
            )
            mine = es[k] if r.type[1] == "S" else ef[k]
            assert mine >= t, (k, r)
            bound = c.next_start(t) if r.type[1] == "S" else c.finish_on(t)
            tight |= (es[k] if r.type[1] == "S" else ef[k]) == bound or (
                r.type[1] == "F" and c.count[ef[k]] == c.count[c.finish_on(t)]
            )
        assert tight, k


@pytest.mark.parametrize("seed", range(20, 26))
def test_mixed_calendars_late_dates_keep_every_relationship(seed):
    """With lags >= 0, the late dates too: durations worked, every relationship holds on the
    wall clock, nothing finishes after the project finish, and the total float is the late
    finish less the early finish in working hours of the activity's calendar. (A negative
    lag walked back in the backward pass, as P6 walks it, can land in the predecessor's
    non-working time; that case is left to the reference test above.)"""
    s = mixed_network(seed, 40)
    for a in s.activities.values():
        for r in a.preds:
            r.lag_h = abs(r.lag_h)
    *_, cal = reference(s)
    r = cpm(s)
    got = r.by_id()
    ls = {k: _slot(a.ls_date) for k, a in got.items()}
    lf = {k: _slot(a.lf_date) for k, a in got.items()}
    finish = _slot(r.project_finish_date)
    for k, a in s.activities.items():
        c = cal[k]
        assert c.count[lf[k]] - c.count[ls[k]] == round(a.duration_h * Q), k
        assert lf[k] <= finish, k
        tf = (c.count[lf[k]] - c.count[_slot(got[k].ef_date)]) / Q
        assert got[k].total_float_h == pytest.approx(tf, abs=1e-6), k
        for rel in a.preds:
            t = cal[rel.pred].shift(
                lf[rel.pred] if rel.type[0] == "F" else ls[rel.pred], round(rel.lag_h * Q)
            )
            assert (ls[k] if rel.type[1] == "S" else lf[k]) >= t, (k, rel)
