"""``flexdrake schedule``: CPM, updates from plans, recovery from delays, Gantt charts."""

from __future__ import annotations

import json

import click

CAL_HELP = "Calendar for every activity: continuous (default for CSV) or DAYSxHOURS, e.g. 5x8."
START_HELP = "Project start of a CSV, ISO date or date-time (default: today 08:00)."


def _start(value):
    import datetime as dt

    from flexdrake.errors import InputError

    if value is None:
        return None
    try:
        d = dt.datetime.fromisoformat(value)
    except ValueError:
        raise InputError(f"--start {value!r}: expected an ISO date such as 2027-01-04") from None
    return d if "T" in value or " " in value else d.replace(hour=8)


def _load(path, start):
    from flexdrake.schedule.io import load_schedule

    return load_schedule(path, start=_start(start))


def _emit(result, as_json, table):
    if as_json:
        click.echo(json.dumps(result.to_dict(), indent=1))
    else:
        table(result)
    if result.exit_code:  # main() drops click's return value in non-standalone mode
        raise click.exceptions.Exit(result.exit_code)


def cpm_table(r) -> None:
    dated = any(a.es_date for a in r.activities)
    head = f"{'id':<10} {'dur_h':>7} {'es_h':>8} {'ef_h':>8} {'ls_h':>8} {'lf_h':>8}"
    head += f" {'TF_h':>7} {'FF_h':>7}"
    click.echo(head + ("  es_date           ef_date" if dated else "") + "  name")
    for a in r.activities:
        mark = "*" if a.critical else " "
        line = (
            f"{a.id:<10} {a.duration_h:7.2f} {a.es_h:8.2f} {a.ef_h:8.2f} {a.ls_h:8.2f} "
            f"{a.lf_h:8.2f} {a.total_float_h:7.2f} {a.free_float_h:7.2f}{mark}"
        )
        if dated:
            line += f" {a.es_date[:16]:<17} {a.ef_date[:16]:<17}"
        click.echo(line + f" {'[robot] ' if a.robot else ''}{a.name}")
    fin = f" ({r.project_finish_date})" if r.project_finish_date else ""
    click.echo(f"project finish: {r.project_finish_h:g} h{fin}")
    click.echo(f"critical path: {' -> '.join(r.critical_path)}")


def run_cpm(*, path, calendar=None, start=None):
    from flexdrake.schedule.critical import cpm

    return cpm(_load(path, start), calendar)


@click.group()
def cli():
    """Schedules (CSV, P6 XER, MS Project MSPDI XML): critical path, updates, recovery."""


@cli.command("cpm")
@click.argument("sched", type=click.Path())
@click.option("--calendar", default=None, help=CAL_HELP)
@click.option("--start", default=None, help=START_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def cpm_cmd(sched, calendar, start, as_json):
    """Early/late dates, floats and the critical path of SCHED."""
    _emit(run_cpm(path=sched, calendar=calendar, start=start), as_json, cpm_table)


def run_update(
    *, path, sets=(), plans=(), overhead_h=0.0, out=None, calendar=None, start=None,
    compare_dir=None, scheduler="local", workers=None,
):  # fmt: skip
    """Update SCHED from results (``sets``: ID=RESULT[:mode]) and plans (``plans``:
    ID[:optimal|:manual], CSV rows with an activity YAML, planned and compared now as
    ``flexdrake compare`` does; their comparison files go to ``compare_dir``/ID when given).
    ``all`` plans every row with an activity, each as a task on the sweep engine
    (``scheduler``, ``workers``: :mod:`flexdrake.sweep.engine`; its rows to compare_dir/ID.json).

    Returns the :class:`~flexdrake.schedule.updates.UpdateReport`; when a planned activity
    is not ok, its status and reason (exit 1) and nothing is written."""
    from pathlib import Path

    from flexdrake.schedule.io import FORMATS, save_schedule
    from flexdrake.schedule.model import ScheduleError
    from flexdrake.schedule.updates import parse_set, result_hours, update

    if not (overhead_h >= 0 and overhead_h != float("inf")):
        raise ScheduleError(f"--overhead-h {overhead_h}: expected hours >= 0")
    s = _load(path, start)
    out = out or path
    if Path(out).suffix.lower() not in FORMATS:
        raise ScheduleError(f"-o {out}: expected a .csv, .xer or .xml file")
    from flexdrake.cli import check_outputs

    check_outputs(out)  # before any --plan runs
    hours, src = {}, {}
    for text in sets:
        aid, res, mode = parse_set(text)
        hours[aid] = result_hours(res, mode) + overhead_h
        src[aid] = f"{res}:{mode or 'optimal'}"
    todo, on_engine = [], False
    for text in plans:
        aid, _, mode = text.partition(":")
        if aid == "all":  # every row with an activity, on the sweep engine
            on_engine = True
            if mode and mode not in ("optimal", "manual"):
                raise ScheduleError(f"--plan {text}: expected all[:optimal|:manual]")
            rows = [a for a in s.activities.values() if a.activity]
            if not rows:
                raise ScheduleError(f"--plan all: no row of {path} has an 'activity' YAML")
            base = Path(path).parent
            todo += [(a.id, mode or "optimal", _activity_file(base, a.activity)) for a in rows]
            continue
        a = s.activities.get(aid)
        if a is None or not a.activity:
            raise ScheduleError(f"--plan {aid}: no such activity with an 'activity' YAML in {path}")
        if mode and mode not in ("optimal", "manual"):
            raise ScheduleError(f"--plan {text}: expected ID[:optimal|:manual]")
        todo.append((aid, mode or "optimal", _activity_file(Path(path).parent, a.activity)))
    if not hours and not todo:
        raise ScheduleError("nothing to update: give --set ID=RESULT or --plan ID")
    if on_engine:
        bad = _plan_on_engine(dict((t[0], t) for t in todo).values(), hours, src, overhead_h,
                              scheduler, workers, compare_dir)  # fmt: skip
        if bad is not None:
            return _not_done(s, calendar, bad[1], bad[0])
        todo = []
    for aid, mode, yaml_path in todo:
        d = compare_dir and Path(compare_dir) / aid
        h, bad = _plan_hours(yaml_path, mode, d)
        if bad is not None:
            return _not_done(s, calendar, f"--plan {aid}: {bad[1]}", bad[0])
        hours[aid] = h + overhead_h
        src[aid] = f"{d / 'compare.json' if d else f'compare {yaml_path}'}:{mode}"
    new, report = update(s, hours, calendar=calendar, source=src)
    save_schedule(out, new)
    report.output = str(out)
    return report


def _plan_on_engine(todo, hours, src, overhead_h, scheduler, workers, compare_dir):
    """Plan ``todo`` on the sweep engine into ``hours``/``src``; (status, reason) of the rows
    that are not ok, else None."""
    from pathlib import Path

    from flexdrake.config import write_atomic
    from flexdrake.results import Status
    from flexdrake.sweep.campaign import plan_rows

    got = plan_rows(list(todo), scheduler=scheduler, workers=workers)
    for aid, (_, _, _, row) in got.items() if compare_dir else ():
        write_atomic(Path(compare_dir) / f"{aid}.json", json.dumps(row, indent=1))
    bad = [(aid, g) for aid, g in got.items() if g[0] is None]
    if bad:
        return Status(bad[0][1][1]), "; ".join(f"--plan {aid}: {g[2]}" for aid, g in bad)
    for aid, mode, yaml_path in todo:
        hours[aid] = got[aid][0] + overhead_h
        src[aid] = f"plan all {yaml_path}:{mode}"
    return None


def _activity_file(base, name):
    from pathlib import Path

    p = Path(name)
    if not p.is_absolute() and (base / p).exists():
        p = base / p  # relative to the schedule first, then the current folder
    return p


def _plan_hours(yaml_path, mode, out_dir):
    """Plan and compare ``yaml_path`` (``flexdrake compare``'s own run, without figures);
    write its comparison files to ``out_dir`` when given. Returns (hours of ``mode``, None),
    or (None, (status, reason)) when that duration is not ok: the plan for ``optimal``,
    the whole comparison for ``manual``."""
    from flexdrake.cli.compare import CompareArgs
    from flexdrake.cli.compare import run as run_compare
    from flexdrake.results import Status

    args = CompareArgs(str(yaml_path), str(out_dir or ""), figures=False, html=False,
                       write=out_dir is not None)  # fmt: skip
    c, _ = run_compare(config=args)
    status = Status(c.plan_status or c.status) if mode == "optimal" else Status(c.status)
    if not status.ok:
        reason = " ".join((c.reason or status.value).split())  # one line
        return None, (status, f"{yaml_path}: {reason}")
    return (c.optimal_s if mode == "optimal" else c.manual_s) / 3600.0, None


def _not_done(schedule, calendar, reason, status):
    """The report of an update that could not be made: the schedule as it is, unchanged."""
    from flexdrake.schedule.critical import cpm
    from flexdrake.schedule.updates import UpdateReport

    r = cpm(schedule, calendar)
    return UpdateReport(status, reason, r.project_finish_h, r.project_finish_h,
                        r.critical_path, r.critical_path, [], before=r, after=r)  # fmt: skip


def update_table(r) -> None:
    click.echo(f"{'id':<10} {'old_h':>8} {'new_h':>8} {'TF_before':>10} {'TF_after':>9}  source")
    for c in r.changed:
        click.echo(
            f"{c.id:<10} {c.old_duration_h:8.3f} {c.new_duration_h:8.3f} "
            f"{c.float_before_h:10.3f} {c.float_after_h:9.3f}  {c.source}"
        )
    click.echo(f"finish: {r.finish_before_h:g} h -> {r.finish_after_h:g} h")
    click.echo(f"critical before: {' -> '.join(r.critical_before)}")
    click.echo(f"critical after:  {' -> '.join(r.critical_after)}")
    if r.output:
        click.echo(f"written: {r.output}", err=True)


@cli.command("update")
@click.argument("sched", type=click.Path())
@click.option("--set", "sets", multiple=True, help="ID=RESULT.json[:optimal|:manual]; repeatable.")
@click.option("--plan", "plans", multiple=True,
              help="ID[:optimal|:manual]: plan and compare this CSV row's activity YAML "
              "(as flexdrake compare); repeatable. `all`: every row with an activity, each a "
              "task on the sweep engine.")  # fmt: skip
@click.option(
    "--overhead-h", default=0.0, show_default=True, help="Hours added (setup, inspection)."
)
@click.option("-o", "out", default=None, type=click.Path(), help="Output (default: SCHED itself).")
@click.option("--calendar", default=None, help=CAL_HELP)
@click.option("--start", default=None, help=START_HELP)
@click.option("--compare-dir", default=None, type=click.Path(file_okay=False),
              help="Write each --plan's compare.json, compare.csv and manual files to "
              "DIR/ID (default: not written).")  # fmt: skip
@click.option("--scheduler", default="local", show_default=True,
              help="For --plan all: local (a LocalCluster, one worker per core), none (this "
              "process) or a Dask scheduler address tcp://HOST:PORT.")  # fmt: skip
@click.option("--workers", type=int, default=None, help="For --plan all: local worker processes.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
def update_cmd(sched, sets, plans, overhead_h, out, calendar, start, compare_dir, scheduler,
               workers, as_json):  # fmt: skip
    """Put result durations into SCHED's activities; finish and critical path before/after.
    A --plan that is not ok (infeasible, ...) changes nothing: exit 1, the reason on stderr."""
    r = run_update(path=sched, sets=sets, plans=plans, overhead_h=overhead_h, out=out,
                   calendar=calendar, start=start, compare_dir=compare_dir,
                   scheduler=scheduler, workers=workers)  # fmt: skip
    if not r.ok:
        click.echo(f"flexdrake: {r.status.value}: {r.reason}", err=True)
    _emit(r, as_json, update_table)


def run_recover(*, path, delays=(), options=None, calendar=None, start=None):
    from flexdrake.schedule.model import ScheduleError
    from flexdrake.schedule.recovery import load_options, parse_delay, recover

    if not delays:
        raise ScheduleError("give at least one --delay ID=+HOURS")
    s = _load(path, start)
    opts = load_options(options) if options else {}
    return recover(s, [parse_delay(d) for d in delays], opts, calendar=calendar)


def recover_table(r) -> None:
    click.echo(f"original finish: {r.original_finish_h:g} h")
    click.echo(f"delayed finish:  {r.delayed_finish_h:g} h")
    click.echo(f"recovered:       {r.finish_h:g} h at cost {r.cost:g} ({r.method})")
    for aid, label in r.choices.items():
        click.echo(f"  {aid}: {label} ({r.durations_h[aid]:g} h)")
    if not r.recoverable:
        click.echo(r.reason)


@cli.command("recover")
@click.argument("sched", type=click.Path())
@click.option("--delay", "delays", multiple=True, help="ID=+HOURS (runs late) or ID=start+HOURS.")
@click.option("--options", default=None, type=click.Path(), help="OPTIONS.yaml of alternatives.")
@click.option("--calendar", default=None, help=CAL_HELP)
@click.option("--start", default=None, help=START_HELP)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def recover_cmd(sched, delays, options, calendar, start, as_json):
    """The least-cost choice of alternatives that restores the finish after a delay."""
    r = run_recover(path=sched, delays=delays, options=options, calendar=calendar, start=start)
    _emit(r, as_json, recover_table)


@cli.command("gantt")
@click.argument("sched", type=click.Path())
@click.option("-o", "out", default="gantt.html", show_default=True, type=click.Path(),
              help="gantt.html (plotly) or gantt.png (matplotlib).")  # fmt: skip
@click.option("--set", "sets", multiple=True, help="Overlay an update: ID=RESULT[:mode].")
@click.option("--delay", "delays", multiple=True, help="Overlay a recovery: ID=+HOURS.")
@click.option("--options", default=None, type=click.Path(), help="OPTIONS.yaml for --delay.")
@click.option("--calendar", default=None, help=CAL_HELP)
@click.option("--start", default=None, help=START_HELP)
def gantt_cmd(sched, out, sets, delays, options, calendar, start):
    """Draw SCHED as a Gantt chart (critical path red, robot activities marked)."""
    from flexdrake.cli import check_outputs
    from flexdrake.schedule.charts import gantt
    from flexdrake.schedule.critical import cpm
    from flexdrake.schedule.updates import parse_set, result_hours, update

    check_outputs(out)
    s = _load(sched, start)
    before = None
    title = s.path
    if sets:
        hours = {}
        for text in sets:
            aid, res, mode = parse_set(text)
            hours[aid] = result_hours(res, mode)
        _, rep = update(s, hours, calendar=calendar)
        before, after = rep.before, rep.after
        title += " (update: before in grey)"
    elif delays:
        r = run_recover(path=sched, delays=delays, options=options, calendar=calendar, start=start)
        before, after = cpm(s, calendar), cpm(r.schedule, calendar)
        title += " (recovery: original in grey)"
    else:
        after = cpm(s, calendar)
    gantt(after, out, before=before, title=title)
    click.echo(out)
    if delays and r.exit_code:  # drawn, but the recovery is not ok: as `recover` exits
        click.echo(f"flexdrake: recovery {r.to_dict()['status']}: {r.reason}", err=True)
        raise click.exceptions.Exit(r.exit_code)
