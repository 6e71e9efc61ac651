"""Running independent work items (episodes, laps) in worker processes.

Each item runs in a fresh ``spawn``-ed process pool (PyBullet clients, CasADi
functions and torch do not survive a fork reliably); with ``workers <= 1`` items
run in this process, which keeps tracebacks and profiling simple. Results are
yielded as they complete, so callers can record progress (and resume later).
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any


def default_workers() -> int:
    """One worker per available core."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def run_parallel(fn: Callable[[Any], Any], items: Sequence[Any], workers: int = 1) -> Iterator[Any]:
    """Yield ``fn(item)`` for every item, in completion order (input order when ``workers <= 1``).

    ``fn`` must be a module-level function and items picklable when ``workers > 1``.
    """
    if workers <= 1 or len(items) <= 1:
        for item in items:
            yield fn(item)
        return
    with ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(fn, item) for item in items]
        for fut in as_completed(futures):
            yield fut.result()
