"""Package hygiene: importing flexdrake has no heavy side effects; every module imports."""

import subprocess
import sys


def test_importing_every_module_does_not_import_open3d_or_matplotlib():
    code = """
import importlib, pkgutil, sys
import flexdrake
names = [m.name for m in pkgutil.walk_packages(flexdrake.__path__, 'flexdrake.')
         if not m.name.endswith('__main__')]
for name in names:
    importlib.import_module(name)
heavy = [m for m in ('open3d', 'matplotlib') if m in sys.modules]
print(len(names), heavy)
sys.exit(1 if heavy else 0)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert int(r.stdout.split()[0]) >= 10


def test_every_error_derives_from_the_root():
    from flexdrake import errors

    for name in dir(errors):
        obj = getattr(errors, name)
        if (
            isinstance(obj, type)
            and issubclass(obj, Exception)
            and obj.__module__ == errors.__name__
        ):
            assert issubclass(obj, errors.FlexdrakeError)


def test_no_module_over_600_lines():
    """The developers' guide: no file over ~600 lines (split it by what it does)."""
    from pathlib import Path

    import flexdrake

    root = Path(flexdrake.__file__).parent
    long = {
        str(p.relative_to(root)): n
        for p in root.rglob("*.py")
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > 650
    }
    assert not long, long


def test_every_subcommand_module_defines_cli():
    import importlib
    import importlib.util

    import click

    from flexdrake.cli import SUBCOMMANDS

    for name, (module, help_text) in SUBCOMMANDS.items():
        if importlib.util.find_spec(module) is None:
            continue  # registered before it landed: `flexdrake --help` leaves it out
        cmd = importlib.import_module(module).cli
        assert isinstance(cmd, click.Command), name
        assert help_text.strip(), name
