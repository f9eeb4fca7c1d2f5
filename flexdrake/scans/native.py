"""Keep what native libraries (libE57 through pye57, Open3D's RPly) print out of the user's
terminal: :func:`captured` points file descriptors 1 and 2 at a temporary file while a native
call runs, and hands back the text (so a reader can turn "Read PLY failed" into an error).
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator


class Captured:
    """The text native code wrote to stdout/stderr inside :func:`captured` (``.text``)."""

    def __init__(self) -> None:
        self.text = ""

    def first_line(self) -> str:
        return next((line.strip() for line in self.text.splitlines() if line.strip()), "")


def _flush_c_stdio() -> None:
    """Flush C's stdio buffers (Open3D prints through them; on a file they are only flushed
    when full, which would be after the file descriptors are restored)."""
    try:
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):
        pass


@contextlib.contextmanager
def captured() -> Iterator[Captured]:
    """Redirect fds 1 and 2 to a temporary file for the block; ``.text`` holds what was
    written. Python's own ``sys.stdout``/``sys.stderr`` are flushed first so that nothing of
    theirs is swallowed."""
    out = Captured()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    _flush_c_stdio()
    try:
        saved = (os.dup(1), os.dup(2))
    except OSError:
        yield out
        return
    with tempfile.TemporaryFile(mode="w+b") as sink:
        try:
            os.dup2(sink.fileno(), 1)
            os.dup2(sink.fileno(), 2)
            yield out
        finally:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
            _flush_c_stdio()
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            os.close(saved[0])
            os.close(saved[1])
            sink.seek(0)
            out.text = sink.read(1 << 16).decode("utf-8", "replace")


def first_line(exc: BaseException | str) -> str:
    """The first non-empty line of an exception's message (libE57 appends 10 lines of debug
    information to its messages)."""
    text = str(exc)
    line = next((s.strip() for s in text.splitlines() if s.strip()), "")
    return line.rstrip(" (") if line.endswith("(") else line
