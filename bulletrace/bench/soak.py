"""Soak run and backend scaling: does a long run leak, and what does Ray cost per flight?

:func:`soak` flies many short episodes, each in a world of its own (a new PyBullet client
and renderer, FPV frames rendered, a DDA controller's torch forward passes every tick),
closes everything after each, and samples the resident set size (RSS) of the process that
flies them: this process, or one Ray worker. Growth is measured from just after a warm-up
(caches, allocator pools and lazily loaded code settle in the first episodes) to the end,
as the change of the median over the first and over the last quarter of the samples.

:func:`bench_backends` flies the same evaluation flights with the process backend and with
Ray at 1 and 2 workers: throughput (flights/s), the speed-up from 1 to 2 Ray workers and
Ray's overhead per flight against the process backend at the same number of workers (Ray's
start-up is timed apart: a cluster is started once, not per job).
"""

from __future__ import annotations

import os
import resource
import time
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.control.controller import load_controller
from bulletrace.evaluation.protocol import EvalConfig, evaluate
from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.pool.parallel import Backend, ray_session
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.track import load_track
from bulletrace.sim.world import QuadState, World, WorldConfig
from bulletrace.trajectory import lap_dir, load_lap, reference_state


def rss_mib() -> float:
    """This process's resident set size now (MiB), from /proc (ru_maxrss, the peak, elsewhere)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except OSError:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def soak_loop(episodes: int, checkpoint: str, warmup: int = 50, every: int = 10, seconds: float = 0.4,
              track: str = "flat", lap: str = "test_00") -> dict[str, Any]:
    """Fly ``episodes`` short episodes (``seconds`` s each, from the lap's start) in fresh worlds
    with the camera on and the controller of ``checkpoint``; RSS sampled every ``every`` episodes.
    """
    import gc

    import torch


    torch.set_num_threads(1)
    tr = load_track(track)
    reference = load_lap(lap_dir(track) / f"{lap}.csv", tr)
    x0 = reference_state(reference, reference.t0)
    start = QuadState(p=x0[:3], q=x0[3:7], v=x0[7:10], omega=x0[10:13])
    from tqdm import tqdm

    samples, t0 = [], time.perf_counter()
    for i in tqdm(range(episodes), desc=f"soak (pid {os.getpid()})", unit="ep", mininterval=5):
        with World(tr, WorldConfig(camera=CameraConfig(width=160, height=120))) as world:
            ctrl = load_controller(checkpoint, world.require_camera().K, threads=1)
            rc = RolloutConfig(record_hz=25.0, camera_hz=15.0, keep_frames=True, duration=seconds)
            ep = rollout(world, ctrl, reference, initial_state=start, t0=reference.t0, config=rc,
                         rng=np.random.default_rng(i))
            assert ep.frames is not None and len(ep.frames), "the soak episode rendered no frames"
        del ep, ctrl, world
        if (i + 1) % every == 0 or i == 0:
            gc.collect()
            samples.append((i + 1, rss_mib()))
    # RSS moves by tens of MiB between samples (allocator pools, the renderer's buffers), so the
    # growth compares medians: the first quarter of the samples after the warm-up, the last quarter.
    after = [r for n, r in samples if n >= warmup] or [r for _, r in samples]
    k = max(1, len(after) // 4)
    base, end = float(np.median(after[:k])), float(np.median(after[-k:]))
    return {"episodes": episodes, "pid": os.getpid(), "warmup": warmup, "seconds_per_episode": seconds,
            "rss_mib": samples, "rss_after_warmup_mib": base, "rss_end_mib": end,
            "growth": (end - base) / base, "rss_max_mib": max(r for _, r in samples),
            "wall_s": time.perf_counter() - t0}


def soak(episodes: int = 500, checkpoint: str | Path = "models/oracle.pt", modes: tuple[str, ...] = ("process", "ray"),
         **kw: Any) -> dict[str, Any]:
    """:func:`soak_loop` in this process (``process``) and/or in one Ray worker (``ray``, a local
    Ray started for it).
    """
    out: dict[str, Any] = {}
    for mode in modes:
        if mode == "process":
            out[mode] = soak_loop(episodes, str(checkpoint), **kw)
        elif mode == "ray":
            ray = ray_session(Backend("ray", 1))
            task = ray.remote(num_cpus=1, max_retries=0)(soak_loop)
            out[mode] = ray.get(task.remote(episodes, str(Path(checkpoint).resolve()), **kw))
        else:
            raise ValueError(f"soak mode {mode!r}: expected process or ray")
    return out


def bench_backends(checkpoint: str | Path = "models/oracle.pt", laps: int = 18, reps: int = 2,
                   out: str | Path = "runs/bench_backends") -> dict[str, Any]:
    """Throughput of the same evaluation (``laps`` test laps × ``reps``) per backend and worker count."""
    import shutil


    cfg = EvalConfig(laps=[f"test_{i:02d}" for i in range(laps)], repetitions=reps)
    n = laps * reps
    t = time.perf_counter()
    ray_session(Backend("ray", 2))
    result: dict[str, Any] = {"flights": n, "checkpoint": str(checkpoint), "cores": os.cpu_count(),
                              "ray_start_s": time.perf_counter() - t, "runs": {}}
    for kind, workers in (("process", 1), ("process", 2), ("ray", 1), ("ray", 2)):
        folder = Path(out) / f"{kind}{workers}"
        shutil.rmtree(folder, ignore_errors=True)
        t = time.perf_counter()
        evaluate(str(checkpoint), cfg, folder, workers=Backend(kind, workers), progress=False)
        wall = time.perf_counter() - t
        result["runs"][f"{kind}{workers}"] = {"wall_s": wall, "flights_per_s": n / wall}
    r = result["runs"]
    result["ray_speedup_1_to_2"] = r["ray2"]["flights_per_s"] / r["ray1"]["flights_per_s"]
    result["ray_overhead_per_flight_s"] = (r["ray2"]["wall_s"] - r["process2"]["wall_s"]) / n * 2
    result["ray_overhead_vs_process"] = r["ray2"]["wall_s"] / r["process2"]["wall_s"] - 1
    return result
