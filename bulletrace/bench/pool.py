"""How long the process pool takes to start its workers, spawned or forked from the forkserver
(``bulletrace bench --only pool``).

Each measurement is a fresh driver process (the forkserver belongs to a process and starts once)
that runs two pools one after the other, as a DAgger run's rounds do: 2 workers, each item
importing what a flight worker imports (:func:`worker_ready`). Recorded: the seconds from each
pool's start to its last result. Spawned workers pay their imports in every pool; forked ones
pay them once, in the server, and later pools only fork. (This driver does not start the server
early, as ``train_dagger`` does: its first pool waits for all of the server's imports.) The two
start methods alternate, so that the host's drift falls on both alike.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from bulletrace.pool.worker_start import WORKER_START_ENV

_DRIVER = """
import json, time
from bulletrace.bench.pool import worker_ready
from bulletrace.pool.parallel import Backend, run_parallel
from bulletrace.pool.worker_start import pool_context
if __name__ == "__main__":
    seconds = []
    for _ in range(2):
        t = time.perf_counter()
        list(run_parallel(worker_ready, [0, 1], Backend("process", 2)))
        seconds.append(time.perf_counter() - t)
    print(json.dumps({"method": pool_context().get_start_method(), "seconds": seconds}))
"""


def worker_ready(item: int, shared: object) -> int:
    """A pool item that imports what the flight workers import and returns this process's id."""
    import importlib

    for name in ("bulletrace.flights.policy_flights", "bulletrace.flights.collect", "bulletrace.evaluation.protocol",
                 "bulletrace.vision.inference", "onnx", "onnxruntime"):
        try:
            importlib.import_module(name)
        except ImportError:  # ONNX is optional
            pass
    return os.getpid()


def pools_in_fresh_process(method: str) -> dict:
    """``{"method", "seconds": [first pool, second pool]}`` from a new driver process
    whose pools start their workers with ``method`` (``forkserver`` or ``spawn``).
    """
    env = {**os.environ, WORKER_START_ENV: method}
    out = subprocess.run([sys.executable, "-c", _DRIVER], capture_output=True, text=True, check=True, env=env)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def bench_pool(passes: int = 3) -> dict:
    """Median over ``passes`` alternating driver processes of each pool's start to its last result
    (s), per start method: ``<method>_first_pool_s``, ``<method>_second_pool_s``.
    """
    import multiprocessing as mp

    methods = ["spawn"] + (["forkserver"] if "forkserver" in mp.get_all_start_methods() else [])
    runs: dict[str, list[dict]] = {m: [] for m in methods}
    for _ in range(passes):
        for m in methods:
            runs[m].append(pools_in_fresh_process(m))
    out: dict[str, float | str] = {}
    for m, rs in runs.items():
        got = {r["method"] for r in rs} - {m}
        if got:
            raise RuntimeError(f"asked for {m} workers, got {', '.join(sorted(got))}")
        out[f"{m}_first_pool_s"] = float(np.median([r["seconds"][0] for r in rs]))
        out[f"{m}_second_pool_s"] = float(np.median([r["seconds"][1] for r in rs]))
    return out
