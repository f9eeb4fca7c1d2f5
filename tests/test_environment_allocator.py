"""The mesher's memory policy (flexdrake.environment.allocator): with it, a large array freed
and allocated again comes back without page faults; without it (the opt-out), each one
faults its pages in anew. Measured by the process's minor page faults, in fresh processes."""

import os
import subprocess
import sys

SCRIPT = """
import resource, numpy as np
from flexdrake.environment.allocator import keep_freed_memory
print(int(keep_freed_memory()))
x = np.ones(5_000_000); del x  # 40 MB, over glibc's own mmap threshold
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    x = np.ones(5_000_000); del x
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""


def _faults(keep: bool) -> tuple[bool, int]:
    env = dict(os.environ, FLEXDRAKE_KEEP_FREED_MEMORY="1" if keep else "0")
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    return bool(int(out[0])), int(out[1])


def test_freed_blocks_are_reused_without_page_faults():
    on, faults_on = _faults(True)
    off, faults_off = _faults(False)
    assert on and not off
    # 20 blocks of 40 MB: unmapped and faulted in again without the policy (at least one
    # fault per 2 MB huge page: >= 400; thousands with 4 KB pages), taken back from the heap
    # with it (none).
    assert faults_off >= 300
    assert faults_on <= 20
