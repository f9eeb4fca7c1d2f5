"""The mesher's memory policy: keep freed blocks for reuse (glibc ``mallopt``).

The mesher's stages allocate and free arrays of tens of megabytes thousands of times. glibc
serves a block over its mmap threshold (128 KiB at first, adjusted up to 32 MiB) with a fresh
mapping and unmaps it on free, so the next one faults in new zeroed pages: on the virtual test
field at 1e6 points that was 1.1 s of system time in a 7.3 s mesh (0.1-0.3 s after this
change, and 6.5 s wall). :func:`keep_freed_memory` raises the mmap threshold and the trim
threshold to :data:`THRESHOLD_BYTES`, so such blocks come from the heap and freed ones stay
there; the process keeps up to that much free memory after meshing. Once per process, on
glibc only (elsewhere nothing happens); ``FLEXDRAKE_KEEP_FREED_MEMORY=0`` turns it off.
"""

from __future__ import annotations

import functools
import os

#: The mmap and trim thresholds set (bytes): 1 GiB.
THRESHOLD_BYTES = 1 << 30
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


@functools.cache
def keep_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds (module docstring); True when they were set."""
    if os.environ.get("FLEXDRAKE_KEEP_FREED_MEMORY", "1") == "0":
        return False
    import ctypes
    import ctypes.util
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        ok = libc.mallopt(_M_MMAP_THRESHOLD, THRESHOLD_BYTES) == 1
        return bool(libc.mallopt(_M_TRIM_THRESHOLD, THRESHOLD_BYTES) == 1 and ok)
    except (OSError, AttributeError):
        return False
