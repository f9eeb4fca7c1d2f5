"""The ``flexdrake`` command line. Thin: each subcommand lives in its own module, which is
imported only when that subcommand runs, and each calls a library ``run(*, config)``-style
function; defaults come from the library.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys

import click

from flexdrake.errors import FlexdrakeError

# name -> (module, short help). Modules are imported lazily, so `flexdrake --help` is fast.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "model": ("flexdrake.cli.model", "Inspect the robot model (info, show, export)."),
    "ik": ("flexdrake.cli.ik", "Spline inverse kinematics for tcp targets."),
    "scan": ("flexdrake.cli.scan", "Read, convert, merge and simulate laser scans."),
    "mesh": ("flexdrake.cli.mesh", "Mesh a point cloud into an environment mesh."),
    "collide": ("flexdrake.cli.collide", "Collision and clearance of robot configurations."),
    "plan": ("flexdrake.cli.plan", "Plan an activity and compare optimal vs manual durations."),
    "view": ("flexdrake.cli.view", "Meshcat replay (HTML) of a plan, manual run or comparison."),
    "mirror": ("flexdrake.cli.mirror", "Live Meshcat mirror of the real robot (JSON over UDP)."),
    "teleop": ("flexdrake.cli.teleop", "Drive the robot part by part in Meshcat, live checked."),
}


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


@click.group(cls=LazyGroup)
@click.version_option(package_name="flexdrake")
def cli():
    """flexdrake: can the flexible-arm robot do this activity in the scanned room, and how long
    will it take?"""


def main(argv: list[str] | None = None) -> int:
    """Entry point. Library errors become one clear line on stderr and exit code 2."""
    try:
        cli.main(args=argv, prog_name="flexdrake", standalone_mode=False)
    except FlexdrakeError as exc:
        click.echo(f"flexdrake: error: {exc}", err=True)
        return 2
    except click.exceptions.Abort:
        return 130
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main())
