"""The C heap's settings for PyTorch's short-lived tensors (glibc on Linux; issue 23).

glibc's ``malloc`` serves a block above its mmap threshold (128 KiB at first, raised as such
blocks are freed) with a fresh ``mmap`` and returns it to the system when freed, and it trims
the heap's top once more than its trim threshold is free. A training step allocates and frees
the same few-MiB activations and gradients hundreds of times a second, so each step faults its
memory in again, page by page: the feature-track branch's step took ~6 400 minor page faults and
55 ms; with the settings below, ~5 faults and 40 ms (one core, ``docs/bench.md``). Nothing is
computed differently: only where the bytes come from.

:func:`keep_freed_memory` serves blocks up to 32 MiB (glibc's largest mmap threshold on 64 bits)
from the heap and keeps up to 512 MiB of freed heap for reuse. The command-line tools
(:func:`bulletrace.apps.cli.run`) and every flight worker (:func:`bulletrace.flights.workers.worker_cache`)
call it once at start; a program that imports bulletrace as a library decides for itself. The
cost: a process keeps up to 512 MiB it has freed instead of returning it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: ``mallopt`` parameters (glibc's malloc.h).
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
#: Blocks up to this many bytes come from the heap (glibc refuses more than 32 MiB on 64 bits).
MMAP_THRESHOLD_BYTES = 32 << 20
#: Freed heap kept for reuse before the top is returned to the system.
TRIM_THRESHOLD_BYTES = 512 << 20

_APPLIED: bool | None = None


def keep_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds (module doc) for this process; True when they are in
    effect. Not glibc (macOS, musl, Windows): nothing changes, False. Idempotent.
    """
    global _APPLIED
    if _APPLIED is None:
        _APPLIED = _mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) and _mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    return _APPLIED


def _mallopt(param: int, value: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
        libc.gnu_get_libc_version  # noqa: B018  (glibc only: musl's mallopt does nothing)
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return bool(mallopt(param, value) == 1)


__all__ = ["MMAP_THRESHOLD_BYTES", "TRIM_THRESHOLD_BYTES", "keep_freed_memory"]
