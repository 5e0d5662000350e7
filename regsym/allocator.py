"""The process's memory allocator, set for torch's large short-lived arrays.

glibc's malloc serves a block above its mmap threshold (128 KiB to 32 MiB, adjusted as blocks are
freed) by a fresh ``mmap`` and returns it to the system on ``free``: the next array of that size
is new memory, and the kernel zero-fills every 4 KiB page of it on first touch. A training's
Levenberg-Marquardt iteration on the helicopter builds a Jacobian of 8742 x 1283 doubles (90 MB)
through vmap'd intermediates several times that size, every iteration: 1.1 million page faults
and 3.7 s of system time in 10 iterations (bench/allocator.py). Served from the heap and kept
there after ``free``, the same memory is reused: the 10 iterations take 4.5 s instead of 7.5 s on
2 quiet cores, and 10.8 s instead of 17.7 s on one thread beside two busy processes.

What it costs: memory freed is kept by the process for its next arrays rather than returned to the
system, so the resident size stays at the process's peak (the peak itself is unchanged).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1  # glibc's mallopt parameters (malloc.h)
_M_MMAP_THRESHOLD = -3
_LARGEST = 2**31 - 1  # mallopt takes an int: blocks up to 2 GiB from the heap

_done: list[bool] = []


def keep_freed_memory() -> bool:
    """On glibc (Linux): blocks up to 2 GiB served from the heap, and freed memory kept there for
    reuse (mallopt M_MMAP_THRESHOLD and M_TRIM_THRESHOLD). Once per process; True where it was
    applied, False on another C library or platform (nothing changes there). The CLI calls it
    before any command, :func:`regsym.solution.pinn.train.train` before a training."""
    if _done:
        return _done[0]
    ok = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            mallopt = libc.mallopt
        except (OSError, AttributeError):  # not glibc (e.g. musl has no mallopt)
            mallopt = None
        if mallopt is not None:
            mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
            ok = bool(mallopt(_M_MMAP_THRESHOLD, _LARGEST)) and bool(mallopt(_M_TRIM_THRESHOLD, _LARGEST))
    _done.append(ok)
    return ok
