"""Ad hoc record (2026-12-21): the wall time per 5 MB result of a 2-worker pool, 32 items x 3 runs."""

import time

import numpy as np

from bulletrace.pool.parallel import Backend, run_parallel


def five_mb(item: int, shared: object) -> np.ndarray:
    """A 5 MB result (float64)."""
    return np.full(5 << 17, float(item))


if __name__ == "__main__":
    b = Backend("process", 2)
    list(run_parallel(five_mb, [0, 1], b))  # server and caches warm
    t = time.perf_counter()
    for _ in range(3):
        out = list(run_parallel(five_mb, list(range(32)), b))
    print(f"{(time.perf_counter() - t) / 96 * 1e3:.2f} ms per 5 MB result (incl. pool start share)")
