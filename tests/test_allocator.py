"""The process allocator (regsym/allocator.py): on glibc, large arrays freed and made again are
served from memory the process keeps, not page-faulted in anew; elsewhere nothing changes."""

import subprocess
import sys

import pytest

CHILD = r"""
import resource, sys
import torch
if sys.argv[1] == "1":
    from regsym.allocator import keep_freed_memory
    assert keep_freed_memory() and keep_freed_memory()  # once per process, the same answer after
x = torch.randn(2000, 1000, dtype=torch.float64)
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    y = torch.cat([x] * 4) * 2.0  # two arrays of 64 MB, above glibc's largest mmap threshold
    del y
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def _faults(keep: bool) -> int:
    out = subprocess.run([sys.executable, "-c", CHILD, "1" if keep else "0"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return int(out.stdout.strip())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt")
def test_freed_arrays_are_reused_not_faulted_in_again():
    default, kept = _faults(False), _faults(True)
    assert default > 20 * 2 * 15000  # each 64 MB array: 15 625 fresh pages, every time
    assert kept < default / 2  # the heap's memory used again
