"""Recovering from a delay: choose, for the activities that have alternatives, the options
that restore the original finish at the least total cost (or, when it cannot be restored,
reach the earliest finish possible at the least cost for it).

Solved exactly as a mixed-integer linear program with ``scipy.optimize.milp`` (HiGHS):
start times S_j (continuous), one binary x_jk per option of each activity (exactly one
chosen; keeping the current duration costs 0), the project finish T >= S_j + D_j, and one
linear row per relationship (D_j = sum_k x_jk d_jk + delay_j)::

    FS: S_j - S_i - D_i >= L    SS: S_j - S_i >= L    FF: S_j + D_j - S_i - D_i >= L
    SF: S_j + D_j - S_i >= L

First min T gives the earliest reachable finish T*; then min cost subject to
T <= max(original finish, T*). It runs on the working hours of the project calendar.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

from flexdrake.errors import SpecError
from flexdrake.results import Result, Status
from flexdrake.schedule.model import Schedule, ScheduleError

TOL = 1e-6


@dataclasses.dataclass
class Option:
    label: str
    duration_h: float
    cost: float = 0.0


@dataclasses.dataclass
class RecoveryResult(Result):
    status: Status
    reason: str
    recoverable: bool
    original_finish_h: float
    delayed_finish_h: float
    finish_h: float
    cost: float
    choices: dict[str, str]
    method: str = "milp (scipy.optimize.milp, HiGHS)"
    durations_h: dict[str, float] = dataclasses.field(default_factory=dict)
    schedule: Schedule | None = dataclasses.field(default=None, metadata={"json": False})
    delayed: Schedule | None = dataclasses.field(default=None, metadata={"json": False})


def parse_delay(text: str) -> tuple[str, str, float]:
    """``ID=+HOURS`` (the activity runs HOURS longer) or ``ID=start+HOURS`` (its start slips
    HOURS) -> (id, 'duration' | 'start', hours)."""
    aid, eq, rest = text.partition("=")
    rest = rest.strip().lower()
    kind = "duration"
    if rest.startswith("start"):
        kind, rest = "start", rest[5:]
    try:
        h = float(rest)
    except ValueError:
        h = float("nan")
    if not eq or not aid.strip() or not rest.startswith(("+", "-")) or not math.isfinite(h):
        raise ScheduleError(f"--delay {text!r}: expected ID=+HOURS or ID=start+HOURS")
    from flexdrake.schedule.model import MAX_HOURS

    if abs(h) > MAX_HOURS:
        raise ScheduleError(f"--delay {text!r}: expected at most {MAX_HOURS:g} h either way")
    return aid.strip(), kind, h


def load_options(path: str | os.PathLike) -> dict[str, list[Option]]:
    """OPTIONS.yaml: ``ID: [{label: optimal, duration_h: 2.5, cost: 1000}, ...]``; an item
    may give ``compare: compare.json`` instead of ``duration_h`` (then ``label`` is
    optimal or manual, the mode it takes)."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise SpecError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        raise SpecError(f"{path}: not YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise SpecError(f"{path}: expected a mapping ID: [{{label, duration_h, cost}}, ...]")
    out: dict[str, list[Option]] = {}
    for aid, items in data.items():
        if not isinstance(items, list) or not items:
            raise SpecError(f"{path}: {aid}: expected a list of {{label, duration_h, cost}}")
        opts = []
        for k, it in enumerate(items):
            where = f"{path}: {aid}[{k}]"
            if not isinstance(it, dict) or "label" not in it:
                raise SpecError(f"{where}: expected {{label, duration_h, cost}}")
            unknown = set(it) - {"label", "duration_h", "cost", "compare"}
            if unknown:
                raise SpecError(f"{where}: unknown key(s) {sorted(unknown)}")
            if "compare" in it:
                from flexdrake.schedule.updates import result_hours

                if it["label"] not in ("optimal", "manual"):
                    raise SpecError(f"{where}.label = {it['label']!r}: expected optimal or manual")
                d = result_hours(path.parent / str(it["compare"]), it["label"])
            else:
                d = it.get("duration_h")
            cost = it.get("cost", 0.0)
            for name, v in (("duration_h", d), ("cost", cost)):
                if not isinstance(v, int | float) or isinstance(v, bool) or not math.isfinite(v):
                    raise SpecError(f"{where}.{name} = {v!r}: expected a number")
                if v < 0:
                    raise SpecError(f"{where}.{name} = {v!r}: expected >= 0")
            opts.append(Option(str(it["label"]), float(d), float(cost)))
        out[str(aid)] = opts
    return out


def apply_delays(schedule: Schedule, delays, calendar=None) -> Schedule:
    """A copy with the delays applied: duration ones add hours; start ones move the
    activity's earliest start to its current early start + hours."""
    from flexdrake.schedule.critical import cpm

    s = schedule.copy()
    es = None
    for aid, kind, h in delays:
        if aid not in s.activities:
            raise ScheduleError(f"--delay {aid}: activity {aid!r} is not in the schedule")
        a = s.activities[aid]
        if kind == "duration":
            left = a.duration_h if a.remaining_h is None or a.done else a.remaining_h
            if h < 0 and (a.done or left + h < -1e-9):
                raise ScheduleError(
                    f"--delay {aid}={h:+g}: activity {aid!r} has {0 if a.done else left:g} h "
                    f"{'left' if a.remaining_h is not None else 'of duration'}; a negative delay "
                    f"(it runs shorter) may take at most that (expected {aid}=-{left:g} or more)"
                    if not a.done
                    else f"--delay {aid}={h:+g}: activity {aid!r} is complete; it cannot run "
                    "shorter"
                )
            a.duration_h = max(0.0, a.duration_h + h)
            if a.remaining_h is not None and not a.done:
                a.remaining_h = max(0.0, a.remaining_h + h)
        else:
            es = es or cpm(schedule, calendar).by_id()
            a.snet_h = max(a.snet_h or 0.0, es[aid].es_h + h)
    return s


def recover(
    schedule: Schedule,
    delays,
    options: dict[str, list[Option]] | None = None,
    *,
    calendar=None,
) -> RecoveryResult:
    """Recover ``schedule`` after ``delays`` [(id, 'duration'|'start', hours)] with the
    ``options`` {id: [Option]}: see the module docstring."""
    from flexdrake.schedule.critical import cpm

    options = options or {}
    for aid in options:
        if aid not in schedule.activities:
            raise ScheduleError(f"options: activity {aid!r} is not in the schedule")
    original = cpm(schedule, calendar)
    delayed = apply_delays(schedule, delays, calendar)
    late = cpm(delayed, calendar)
    extra = {aid: h for aid, kind, h in delays if kind == "duration"}
    T_star, _, _ = _solve(delayed, options, extra, None, calendar)
    target = max(original.project_finish_h, T_star)
    _, cost, pick = _solve(delayed, options, extra, target, calendar)
    choices, durations = {}, {}
    recovered = delayed.copy()
    for aid, k in pick.items():
        if k > 0:
            opt = options[aid][k - 1]
            choices[aid] = opt.label
            d = opt.duration_h + max(0.0, extra.get(aid, 0.0))
            durations[aid] = d
            a = recovered.activities[aid]
            a.duration_h, a.remaining_h = d, (None if a.remaining_h is None else d)
    check = cpm(recovered, calendar)
    if check.project_finish_h > target + 1e-4:
        return RecoveryResult(
            Status.FAILED,
            f"the MILP bound {target:.6g} h disagrees with the CPM {check.project_finish_h:.6g} h",
            False,
            original.project_finish_h,
            late.project_finish_h,
            check.project_finish_h,
            cost,
            choices,
        )
    ok = check.project_finish_h <= original.project_finish_h + 1e-4
    reason = (
        ""
        if ok
        else (
            f"the original finish {original.project_finish_h:g} h cannot be restored; "
            f"the earliest reachable is {check.project_finish_h:g} h"
        )
    )
    return RecoveryResult(
        Status.OK if ok else Status.INFEASIBLE,
        reason,
        ok,
        original.project_finish_h,
        late.project_finish_h,
        check.project_finish_h,
        round(cost, 6),
        choices,
        durations_h=durations,
        schedule=recovered,
        delayed=delayed,
    )


def _solve(s: Schedule, options, extra, target, calendar):
    """min T (target None) or min cost s.t. T <= target. Returns (T, cost, {id: k}), k = 0
    for the current duration."""
    import numpy as np
    from scipy.optimize import Bounds, LinearConstraint, milp
    from scipy.sparse import lil_matrix

    from flexdrake.schedule.critical import cpm

    acts = list(s.activities.values())
    n = len(acts)
    idx = {a.id: i for i, a in enumerate(acts)}
    # variables: S_0..S_{n-1}, T, then option binaries
    cols: dict[str, list[tuple[int, float, float]]] = {}
    nv = n + 1
    base = {a.id: a.work_h for a in acts}
    for aid, opts in options.items():
        add = max(0.0, extra.get(aid, 0.0))
        lst = [(nv, base[aid], 0.0)]
        nv += 1
        for o in opts:
            lst.append((nv, o.duration_h + add, o.cost))
            nv += 1
        cols[aid] = lst
    dd = cpm(s, calendar).data_date_h
    floor = [max(dd, a.snet_h) if a.snet_h is not None else dd for a in acts]
    rows, lo_b, hi_b = [], [], []

    def dur_terms(aid, sign):
        if aid in cols:
            return [(c, sign * d) for c, d, _ in cols[aid]], 0.0
        return [], sign * base[aid]

    def add_row(terms, const, lb):
        rows.append(terms)
        lo_b.append(lb - const)
        hi_b.append(np.inf)

    for j, a in enumerate(acts):
        dj, cj = dur_terms(a.id, 1.0)
        for r in a.preds:
            i = idx[r.pred]
            di, ci = dur_terms(r.pred, -1.0)
            terms = [(j, 1.0), (i, -1.0)]
            const = 0.0
            if r.type in ("FS", "FF"):
                terms += di
                const += ci
            if r.type in ("FF", "SF"):
                terms += dj
                const += cj
            add_row(terms, const, r.lag_h)
        add_row([(n, 1.0), (j, -1.0), *[(c, -d) for c, d in dj]], -cj, 0.0)
    for lst in cols.values():
        rows.append([(c, 1.0) for c, _, _ in lst])
        lo_b.append(1.0)
        hi_b.append(1.0)
    A = lil_matrix((len(rows), nv))
    for r, terms in enumerate(rows):
        for c, v in terms:
            A[r, c] += v
    lb = np.zeros(nv)
    ub = np.full(nv, np.inf)
    lb[:n] = floor
    ub[n + 1 :] = 1.0
    integrality = np.zeros(nv)
    integrality[n + 1 :] = 1
    c = np.zeros(nv)
    if target is None:
        c[n] = 1.0
    else:
        for lst in cols.values():
            for col, _, cost in lst:
                c[col] = cost
        ub[n] = target + TOL
    res = milp(
        c,
        constraints=LinearConstraint(A.tocsr(), lo_b, hi_b),
        integrality=integrality,
        bounds=Bounds(lb, ub),
        options={"mip_rel_gap": 0.0, "presolve": True},
    )
    if res.x is None:
        raise ScheduleError(f"recovery: the MILP found no solution ({res.message})")
    x = res.x
    pick = {aid: int(np.argmax([x[col] for col, _, _ in lst])) for aid, lst in cols.items()}
    cost = sum(cols[aid][k][2] for aid, k in pick.items())
    return float(x[n]), cost, pick
