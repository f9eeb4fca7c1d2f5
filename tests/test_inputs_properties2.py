"""Issue 24: property tests (hypothesis) of the parsers the second round of bad input found
wanting: the schedule CSV (huge and tiny values, ids that end in a relation type), the XER
(cut anywhere), operation files (huge and tiny durations, truncation, a BOM), --delay and
--set. Each gives a result that is right, or one FlexdrakeError of one line; never another
exception, and never a truncated file read as a whole one."""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from flexdrake.errors import FlexdrakeError
from flexdrake.schedule.model import MAX_HOURS, RELATION_TYPES, ScheduleError, parse_relation

REPO = Path(__file__).resolve().parents[1]
SETTINGS = settings(
    max_examples=int(os.environ.get("FUZZ_N", 60)),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    derandomize=not os.environ.get("FUZZ_N"),
)

HUGE_TINY = st.sampled_from(
    [0.0, 5e-324, 1e-308, 1e-9, 1.0, MAX_HOURS, MAX_HOURS * (1 + 1e-12), 1e6, 1e9, 1e300,
     1.7976931348623157e308]
)  # fmt: skip
HOURS = st.one_of(HUGE_TINY, st.floats(0.0, 1e12, allow_nan=False))


def one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    assert text and "\n" not in text, repr(exc)
    return text


def _tmp(name: str, data: bytes):
    d = tempfile.TemporaryDirectory()
    path = Path(d.name) / name
    path.write_bytes(data)
    return d, path


# --- schedule CSV: huge and tiny durations and lags ----------------------------------------


@SETTINGS
@given(duration=HOURS, lag=HOURS, sign=st.sampled_from("+-"), typ=st.sampled_from(RELATION_TYPES))
def test_schedule_huge_and_tiny_values(duration, lag, sign, typ):
    """A duration or lag beyond MAX_HOURS is an error naming it; anything within gives the
    CPM's finish (computed here by hand for the two-activity network) and a date."""
    import datetime as dt

    from flexdrake.schedule.critical import cpm
    from flexdrake.schedule.io import load_schedule

    text = f"id,name,duration_h,predecessors\nA,a,{duration!r},\nB,b,1,A{typ}{sign}{lag!r}\n"
    d, path = _tmp("s.csv", text.encode())
    with d:
        try:
            s = load_schedule(path, start=dt.datetime(2025, 1, 1))
        except ScheduleError as exc:
            msg = one_line(exc)
            assert duration > MAX_HOURS or lag > MAX_HOURS, msg
            return
        assert duration <= MAX_HOURS and lag <= MAX_HOURS
        r = cpm(s)
        lag_h = lag if sign == "+" else -lag
        # B (1 h) after A (duration) by the relation type and lag; A starts at 0
        es_b = {"FS": duration + lag_h, "SS": lag_h, "FF": duration + lag_h - 1.0,
                "SF": lag_h - 1.0}[typ]  # fmt: skip
        finish = max(duration, max(es_b, 0.0) + 1.0)  # nothing starts before the project
        assert r.project_finish_h == pytest.approx(finish, rel=1e-9, abs=1e-6)
        r.activities[0].es_date  # noqa: B018 (a date exists for every time within the bound)


# --- relation parsing: ids that end in FS/SS/FF/SF ------------------------------------------

IDS = st.text(alphabet="AFSX-1", min_size=1, max_size=5).filter(lambda s: s.strip() == s)


@SETTINGS
@example(ids=["A", "AFS"], pick="AFS", typ="", lag="")
@example(ids=["A", "AFS"], pick="A", typ="FS", lag="+2")
@example(ids=["EC", "EC-1"], pick="EC-1", typ="", lag="")
@given(
    ids=st.lists(IDS, min_size=1, max_size=6, unique=True),
    pick=st.data(),
    typ=st.sampled_from(["", *RELATION_TYPES]),
    lag=st.sampled_from(["", "+2", "-1.5", "+0", "+1e3"]),
)
def test_relation_text_reads_back_or_is_ambiguous(ids, pick, typ, lag):
    """Write a relation to an existing id with a type and a lag; reading it back with the
    schedule's ids gives that relation, or another reading that names an existing id exactly
    (the whole text is an id), or an ambiguity error; never a relation to an unknown id."""
    ids = set(ids)
    rid = pick if isinstance(pick, str) else pick.draw(st.sampled_from(sorted(ids)))
    if rid not in ids:
        ids.add(rid)
    text = f"{rid}{typ}{lag}"
    try:
        r = parse_relation(text, where="t", ids=ids)
    except ScheduleError as exc:
        msg = one_line(exc)
        assert "ambiguous" in msg or "unknown predecessor" in msg, msg
        assert "ambiguous" in msg, f"{text!r} with ids {sorted(ids)}: {msg}"
        return
    assert r.pred in ids
    want = (rid, typ or "FS", float(lag) if lag else 0.0)
    if (r.pred, r.type, r.lag_h) != want:
        # only when another id is spelled by the text itself: the whole text, or the text
        # without its lag, is an existing id (ids take precedence over the type suffix)
        assert r.pred == text or (lag and r.pred == f"{rid}{typ}"), (text, sorted(ids), r)


@SETTINGS
@given(text=st.text(max_size=40), ids=st.lists(IDS, max_size=4))
def test_relation_random_text(text, ids):
    try:
        r = parse_relation(text, where="t", ids=set(ids))
    except ScheduleError as exc:
        one_line(exc)
        return
    assert r.pred in set(ids)
    assert math.isfinite(r.lag_h)


# --- XER cut anywhere -------------------------------------------------------------------------

XER = (REPO / "tests" / "data" / "p6" / "H1-07.xer").read_bytes()


@pytest.fixture(scope="module")
def whole_xer():
    from flexdrake.schedule.xer import read_xer

    d, path = _tmp("w.xer", XER)
    with d:
        s = read_xer(path)
        return {k: (a.duration_h, [(p.pred, p.type, p.lag_h) for p in a.preds])
                for k, a in s.activities.items()}  # fmt: skip


@settings(SETTINGS, max_examples=int(os.environ.get("FUZZ_N", 25)))
@example(cut=0.5)
@given(cut=st.floats(0.0, 1.0))
def test_xer_cut_anywhere_is_an_error_or_the_whole(cut, whole_xer):
    from flexdrake.schedule.xer import read_xer

    n = int(cut * len(XER))
    d, path = _tmp("c.xer", XER[:n])
    with d:
        try:
            s = read_xer(path)
        except FlexdrakeError as exc:
            one_line(exc)
            return
        got = {k: (a.duration_h, [(p.pred, p.type, p.lag_h) for p in a.preds])
               for k, a in s.activities.items()}  # fmt: skip
        assert got == whole_xer, f"cut at {n} of {len(XER)} bytes read as a whole schedule"
        assert XER[:n].rstrip().endswith(b"%E")


@SETTINGS
@given(row=st.integers(0, 200), keep=st.integers(0, 30))
def test_xer_rows_cut_short_are_named(row, keep):
    from flexdrake.schedule.xer import read_xer

    lines = XER.decode("latin-1").split("\r\n")
    rows = [i for i, ln in enumerate(lines) if ln.startswith("%R\t")]
    k = rows[row % len(rows)]
    cells = lines[k].split("\t")
    if keep >= len(cells):
        return
    lines[k] = "\t".join(cells[:keep])
    d, path = _tmp("r.xer", "\r\n".join(lines).encode("latin-1"))
    with d, pytest.raises(FlexdrakeError) as info:
        read_xer(path)
    assert f"r.xer:{k + 1}:" in one_line(info.value)


# --- operation files --------------------------------------------------------------------------

SECONDS = st.one_of(
    st.sampled_from([0.0, 5e-324, 1e-9, 0.005, 1.0, 1e4, 1e4 * (1 + 1e-12), 1e9, 1e308]),
    st.floats(0.0, 1e6, allow_nan=False),
)


@pytest.fixture(scope="module")
def parts():
    from flexdrake.robot.operations import parts_table

    return parts_table(4)


@SETTINGS
@given(seconds=SECONDS, bom=st.booleans(), part=st.sampled_from(["wait", "swing2", "turn1"]))
def test_ops_huge_and_tiny_durations(seconds, bom, part, parts):
    from flexdrake.manual import load_operations
    from flexdrake.manual.ops import MAX_DURATION_S

    text = f"part,amount,unit,duration_s,note\n{part},,,{seconds!r},\n"
    d, path = _tmp("o.csv", (b"\xef\xbb\xbf" if bom else b"") + text.encode())
    with d:
        try:
            ops = load_operations(path, parts)
        except FlexdrakeError as exc:
            assert seconds > MAX_DURATION_S and "line 2" in one_line(exc)
            return
        assert seconds <= MAX_DURATION_S and ops[0].duration_s == seconds


OPS_TEXT = (
    b"part,amount,unit,duration_s,note\n"
    b"swing2,10,deg,,step a\nturn1,-30,deg,,\nwait,,,2.5,hold\nsuspension,0.05,m,,\n"
    b"crawler_forward,,,3,+\n"
)


@SETTINGS
@given(cut=st.integers(0, len(OPS_TEXT)), bom=st.booleans())
def test_ops_cut_anywhere(cut, bom, parts):
    """A file cut anywhere reads as the operations of its whole lines (a cut inside a number
    may read as a smaller number: CSV has no end marker), or one error naming the line."""
    from flexdrake.manual import load_operations

    d, path = _tmp("o.csv", (b"\xef\xbb\xbf" if bom else b"") + OPS_TEXT[:cut])
    with d:
        try:
            ops = load_operations(path, parts)
        except FlexdrakeError as exc:
            one_line(exc)
            return
        whole = OPS_TEXT[:cut].count(b"\n") - 1
        assert whole <= len(ops) <= whole + 1 and len(ops) <= 5


# --- --delay and --set ----------------------------------------------------------------------


@SETTINGS
@given(text=st.text(max_size=30))
@example(text="A=-5")
@example(text="A=+1e400")
@example(text="A=start+1e9")
def test_parse_delay_random_text(text):
    from flexdrake.schedule.recovery import parse_delay

    try:
        aid, kind, h = parse_delay(text)
    except ScheduleError as exc:
        one_line(exc)
        return
    assert aid and kind in ("duration", "start") and abs(h) <= MAX_HOURS


@SETTINGS
@given(
    mode=st.sampled_from([None, "optimal", "manual"]),
    kind=st.sampled_from(["plan", "manual", "compare"]),
    seconds=st.one_of(SECONDS, st.just(-1.0)),
)
def test_result_hours_never_gives_the_other_figure(mode, kind, seconds):
    """A duration is read only from the key that holds it: a plan.json has no manual
    duration, a manual.json no optimal one."""
    import json

    from flexdrake.schedule.updates import result_hours

    data = {"status": "ok", "reason": ""}
    if kind == "plan":
        data |= {"duration_s": seconds, "steps": []}
    elif kind == "manual":
        data |= {"duration_s": seconds, "n_operations": 1}
    else:
        data |= {"optimal_s": seconds, "manual_s": 2 * seconds, "plan_status": "ok"}
    d, path = _tmp("r.json", json.dumps(data).encode())
    with d:
        try:
            h = result_hours(path, mode)
        except ScheduleError as exc:
            msg = one_line(exc)
            mismatch = (kind == "plan" and mode == "manual") or (
                kind == "manual" and mode == "optimal"
            )
            assert mismatch or seconds < 0 or not math.isfinite(2 * seconds), msg
            return
        assert (kind, mode) not in (("plan", "manual"), ("manual", "optimal"))
        want = 2 * seconds if kind == "compare" and mode == "manual" else seconds
        assert h == want / 3600.0
