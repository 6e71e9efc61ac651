"""The C heap's settings for PyTorch's short-lived tensors (glibc on Linux: freed memory kept for
reuse, not returned and faulted in again).

glibc's ``malloc`` serves a block above its mmap threshold (128 KiB at first, raised as such
blocks are freed) with a fresh ``mmap`` and returns it to the system when freed, and it trims
the heap's top once more than its trim threshold is free. A training step allocates and frees
the same few-MiB activations and gradients hundreds of times a second, so each step faults its
memory in again, page by page: the feature-track branch's step took ~6 500 minor page faults and
49.9 ms; with the settings below, 16 faults and 37.7 ms (one core, ``bulletrace bench --only
allocator``, ``docs/bench.md``). Nothing is computed differently: only where the bytes come from.

:func:`keep_freed_memory` serves blocks up to 32 MiB (glibc's largest mmap threshold on 64 bits)
from the heap and keeps up to 512 MiB of freed heap for reuse. It is process-wide, so it is the
entry points that call it, once at start: the command-line tools (:func:`bulletrace.commands.cli.run`)
and every flight worker (:func:`bulletrace.flights.workers.worker_cache`); a program that imports
bulletrace as a library decides for itself. The cost: a process keeps up to 512 MiB it has freed
instead of returning it. ``BULLETRACE_HEAP=default`` in the environment leaves glibc's defaults.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from typing import Any

#: ``mallopt`` parameters (glibc's malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Blocks up to this many bytes come from the heap (glibc refuses more than 32 MiB on 64 bits).
MMAP_THRESHOLD_BYTES = 32 << 20
#: Freed heap kept for reuse before the top is returned to the system.
TRIM_THRESHOLD_BYTES = 512 << 20
#: The environment variable that opts out (value ``default``).
OPT_OUT_ENV = "BULLETRACE_HEAP"


def glibc_mallopt() -> Any | None:
    """The C library's ``mallopt`` (ctypes) where it is glibc, else None (macOS, musl, Windows)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # noqa: B018  (glibc only: musl's mallopt does nothing)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return None
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return mallopt


def keep_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds (module doc) for this process; True when both are in
    effect. False, changing nothing, where the C library is not glibc or ``BULLETRACE_HEAP=default``.
    Calling it again sets the same values again.
    """
    if os.environ.get(OPT_OUT_ENV, "").strip().lower() == "default":
        return False
    mallopt = glibc_mallopt()
    if mallopt is None:
        return False
    # The trim threshold first: were the second call refused, freed heap is kept but blocks
    # above 128 KiB still come from mmap, which is glibc's own behaviour for them.
    return bool(mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1
                and mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1)


__all__ = ["MMAP_THRESHOLD_BYTES", "OPT_OUT_ENV", "TRIM_THRESHOLD_BYTES", "glibc_mallopt", "keep_freed_memory"]
