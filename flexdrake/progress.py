"""Progress bars for long work (> ~2 s): tqdm on stderr, quiet under ``--json`` (the CLI sets
:func:`quiet`) or when stderr is not a terminal.

>>> from flexdrake.progress import bar
>>> for station in bar(range(3), desc="virtual scan", unit="station"):
...     pass
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterable, Iterator

#: Set by :func:`quiet` (the CLI under ``--json``).
_QUIET = False

#: A bar appears only once the work has run this long, seconds.
DELAY_S = 2.0


def enabled() -> bool:
    """True when a bar would show: not quiet, and stderr is a terminal."""
    if _QUIET:
        return False
    try:
        return bool(sys.stderr.isatty())
    except (AttributeError, ValueError):
        return False


@contextlib.contextmanager
def quiet(on: bool = True) -> Iterator[None]:
    """No progress bars inside the block (when ``on``)."""
    global _QUIET
    previous = _QUIET
    _QUIET = previous or bool(on)
    try:
        yield
    finally:
        _QUIET = previous


def bar(
    iterable: Iterable | None = None,
    *,
    total: float | None = None,
    desc: str | None = None,
    unit: str = "it",
    delay_s: float = DELAY_S,
    **kwargs,
):
    """A ``tqdm`` bar on stderr that shows only after ``delay_s`` seconds and only when
    :func:`enabled`; use it as an iterable wrapper or, with ``total``, with ``update(n)``."""
    from tqdm import tqdm

    return tqdm(
        iterable,
        total=total,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=not enabled(),
        delay=delay_s,
        leave=False,
        dynamic_ncols=True,
        **kwargs,
    )
