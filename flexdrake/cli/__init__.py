"""The ``flexdrake`` command line. Thin: each subcommand lives in its own module, imported only
when that subcommand runs; the command parses its options and calls the library, whose
defaults it shows (``--help`` prints the default of every option).

Habits every command shares (set up here, in :func:`main`):

* stdout carries only what was asked for (a table, or the JSON of ``--json``): commands write
  it with :func:`emit`, notes and warnings with :func:`note`/:func:`warn` (stderr). What
  native libraries (Open3D, OMPL, libE57) print goes to stderr: during a command, file
  descriptor 1 points at stderr, and only Python's ``sys.stdout`` at the real stdout.
* exit codes: 0 everything asked for is ok; 1 the command ran but a result is not ok
  (unreachable, colliding, infeasible, a poor merge); 2 bad input or usage. A command returns
  its code (``return 1``) or raises a :class:`~flexdrake.errors.FlexdrakeError` (code 2,
  printed as one line).
* an OSError (an unwritable folder, a full disk) is one line naming the file, code 2.
* any other exception is a bug: its traceback, one line saying so, and code 3 (so that a
  crash is never mistaken for 1, "a result is not ok").
* progress bars (:mod:`flexdrake.progress`) are quiet under ``--json``.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import sys
import warnings
from typing import TextIO

import click

from flexdrake.errors import FlexdrakeError, InputError

# name -> (module, short help). Modules are imported lazily, so `flexdrake --help` is fast.
# Each module defines `cli` (a click command or group).
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "model": ("flexdrake.cli.model", "Inspect the robot model (info, show, export)."),
    "ik": ("flexdrake.cli.ik", "Spline inverse kinematics for tcp targets."),
    "scan": ("flexdrake.cli.scan", "Read, convert, merge and simulate laser scans."),
    "mesh": ("flexdrake.cli.mesh", "Mesh a point cloud into an environment mesh."),
    "collide": ("flexdrake.cli.collide", "Collision and clearance of robot configurations."),
    "plan": ("flexdrake.cli.plan", "Plan an activity and compare optimal vs manual durations."),
    "view": ("flexdrake.cli.view", "Meshcat replay (HTML) of a plan, manual run or comparison."),
    "manual": ("flexdrake.cli.manual", "Simulate console operations (one part at a time)."),
    "compare": ("flexdrake.cli.compare", "Plan an activity and set the manual way beside it."),
    "teleop": ("flexdrake.cli.teleop", "Drive the robot part by part in Meshcat."),
    "mirror": ("flexdrake.cli.mirror", "Mirror the real robot's joint states in Meshcat."),
    "schedule": ("flexdrake.cli.schedule", "Schedules: critical path, updates, recovery, Gantt."),
    "sweep": ("flexdrake.cli.sweep", "Plan many variants of an activity on Dask."),
    "place": ("flexdrake.cli.place", "Where the crawler should stand: base poses ranked on Dask."),
}

#: Exit code of an unexpected exception (a bug), apart from 0 ok, 1 not ok, 2 bad input.
INTERNAL_ERROR = 3

#: Where :func:`emit` writes while :func:`main` runs a command (the real stdout), else None.
_STDOUT: TextIO | None = None


def emit(text: str = "", nl: bool = True) -> None:
    """Write a command's result (its table or JSON) to the real stdout. Everything else a
    command prints (progress, warnings, notes) goes to stderr (``click.echo(..., err=True)``).
    """
    click.echo(text, nl=nl, file=_STDOUT)  # None: click's stdout (e.g. under CliRunner)
    if _STDOUT is not None:
        _STDOUT.flush()


def emit_json(result, path=None) -> None:
    """A result's JSON on stdout: the content of the file written for it when ``path`` is
    given (it may carry more, e.g. the links ``flexdrake view`` reads), else its
    ``to_dict()``."""
    import json
    from pathlib import Path

    emit(Path(path).read_text() if path else json.dumps(result.to_dict(), indent=2))


def report(result, as_json: bool, json_path, text: str) -> None:
    """A command's answer on stdout: its JSON (the file ``json_path`` written for it, else its
    ``to_dict()``) under ``--json``, else ``text`` and, when there is one, the status and its
    reason; then :func:`finish` (exit 1 when the result is not ok)."""
    if as_json:
        emit_json(result, json_path)
    else:
        emit(text)
        if result.reason:
            emit(f"{result.status.value}: {result.reason}")
    finish(result, {})


def finish(result, paths: dict) -> None:
    """Say on stderr which files were written; exit 1 when the result is not ok."""
    for path in paths.values():
        note(f"wrote {path}")
    if not result.ok:
        raise click.exceptions.Exit(1)


def note(text: str) -> None:
    """A human-readable note on stderr (not part of the result)."""
    click.echo(text, err=True)


def warn(text: str) -> None:
    """``flexdrake: warning: ...`` on stderr."""
    click.echo(f"flexdrake: warning: {text}", err=True)


def check_outputs(*paths) -> None:
    """Before a command's work starts: each output path (None and "" skipped) can be written
    (:func:`flexdrake.config.check_writable`), so a read-only file stops it at once rather
    than after minutes of planning or a whole teleop session."""
    from flexdrake.config import check_writable

    for path in paths:
        if path:
            check_writable(path)


def check_port(port, what: str = "--port") -> int:
    """A TCP/UDP port number: an int 0-65535 (0: the first free one); InputError otherwise."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise InputError(f"{what} {port!r}: expected a port number 0-65535 (0: any free)")
    return port


def check_seconds(value, what: str = "--duration") -> float:
    """A duration in seconds: > 0, inf allowed (until Ctrl-C); InputError for 0, a negative
    value or NaN."""
    import math

    v = float(value)
    if math.isnan(v) or v <= 0:
        raise InputError(f"{what} {value!r}: expected seconds > 0 (inf: until Ctrl-C)")
    return v


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return [n for n, (mod, _) in SUBCOMMANDS.items() if importlib.util.find_spec(mod)]

    def get_command(self, ctx, name):
        if name not in SUBCOMMANDS or importlib.util.find_spec(SUBCOMMANDS[name][0]) is None:
            return None  # click then says "No such command"
        module = importlib.import_module(SUBCOMMANDS[name][0])
        return module.cli

    def format_commands(self, ctx, formatter):
        rows = [(n, SUBCOMMANDS[n][1]) for n in self.list_commands(ctx)]
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


#: Applied to every command below the group: show each option's default in --help.
CONTEXT_SETTINGS = {"show_default": True}


@click.group(cls=LazyGroup, context_settings=CONTEXT_SETTINGS)
@click.version_option(package_name="flexdrake")
def cli():
    """flexdrake: can the flexible-arm robot do this activity in the scanned room, and how long
    will it take?

    Exit codes: 0 all ok; 1 ran, but a result is not ok (unreachable, colliding, infeasible,
    a poor merge); 2 bad input or usage. Output files are replaced when they exist (written
    atomically), except files made read-only. Only the result goes to stdout.
    """


@contextlib.contextmanager
def _stdout_to_stderr():
    """During the block, file descriptor 1 (where native code such as Open3D prints) is
    stderr, while Python's ``sys.stdout`` (click, :func:`emit`) still writes to the real
    stdout."""
    global _STDOUT
    try:
        sys.stdout.flush()
        if sys.stdout.fileno() != 1:
            raise ValueError("sys.stdout is not fd 1")
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        # no usable fd 1 (closed), or sys.stdout replaced (a test harness capturing it):
        # leave things as they are; emit() then writes to sys.stdout
        yield
        return
    previous, previous_stdout = _STDOUT, sys.stdout
    encoding = getattr(sys.stdout, "encoding", None) or "utf-8"
    real = os.fdopen(saved, "w", encoding=encoding, errors="replace", closefd=False)
    try:
        os.dup2(2, 1)
        _STDOUT = sys.stdout = real
        yield
    finally:
        with contextlib.suppress(Exception):
            real.flush()
        _STDOUT, sys.stdout = previous, previous_stdout
        os.dup2(saved, 1)
        os.close(saved)


def _show_warning(message, category, filename, lineno, file=None, line=None):
    """Python warnings as one line on stderr: ``flexdrake: warning: ...``."""
    click.echo(f"flexdrake: warning: {message}", err=True)


def _os_error_line(exc: OSError) -> str:
    name = exc.filename
    what = exc.strerror or str(exc)
    if name is None:
        return f"flexdrake: error: {what}"
    if exc.filename2:
        return f"flexdrake: error: {name} -> {exc.filename2}: {what}"
    return f"flexdrake: error: {name}: {what}"


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _usage_error_line(exc: click.UsageError) -> str:
    """A click usage error (a bad option value, a missing option or argument, an unknown
    subcommand) as one line: what is wrong, and where ``--help`` says more."""
    path = exc.ctx.command_path if exc.ctx is not None else "flexdrake"
    return f"flexdrake: error: {_one_line(exc.format_message())} (see '{path} --help')"


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (0 ok, 1 a result not ok, 2 bad input/usage).
    Library errors and OS errors become one clear line on stderr."""
    from flexdrake import progress

    args = sys.argv[1:] if argv is None else list(argv)
    try:
        with _stdout_to_stderr(), progress.quiet("--json" in args), warnings.catch_warnings():
            warnings.showwarning = _show_warning
            rv = cli.main(args=args, prog_name="flexdrake", standalone_mode=False)
    except FlexdrakeError as exc:
        click.echo(f"flexdrake: error: {exc}", err=True)
        return 2
    except click.exceptions.Abort:
        return 130
    except KeyboardInterrupt:
        click.echo("flexdrake: interrupted", err=True)
        return 130
    except click.UsageError as exc:
        no_args = getattr(click.exceptions, "NoArgsIsHelpError", ())
        if isinstance(exc, no_args):  # a bare group: its help, as click shows it
            exc.show()
            return exc.exit_code
        click.echo(_usage_error_line(exc), err=True)
        return 2
    except click.ClickException as exc:
        click.echo(f"flexdrake: error: {_one_line(exc.format_message())}", err=True)
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except BrokenPipeError:
        # the reader of stdout went away (e.g. `| head`): nothing more to say
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
        return 1
    except OSError as exc:
        click.echo(_os_error_line(exc), err=True)
        return 2
    except Exception as exc:  # a bug: keep the traceback for the report, and say so
        import traceback

        traceback.print_exc()
        click.echo(
            f"flexdrake: internal error (a bug, please report it with the traceback above): "
            f"{type(exc).__name__}: {exc}",
            err=True,
        )
        return INTERNAL_ERROR
    if isinstance(rv, bool):
        return int(not rv)
    return rv if isinstance(rv, int) else 0


if __name__ == "__main__":
    sys.exit(main())
