"""What a flight worker needs and keeps: the assets that travel to it, and its cache.

The driver gathers a job's :func:`flight_assets` once: the track, the reference laps the
job flies (loaded, not paths) and the policy checkpoint's bytes (:class:`~bulletrace.pool.parallel.Blob`).
They reach every worker as ``shared`` (see :mod:`bulletrace.pool.parallel`), so a worker on
another machine reads no file of the driver's.

A worker process keeps one world per (track, world settings), experts and the current
controller between flights (:class:`WorkerCache`; building them costs more than a short
flight). Everything a flight draws comes from its own seed, and every policy is reset at
the start of a flight, so what ran before in the same worker does not change it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from bulletrace.control.mpc import MPCExpert
from bulletrace.flights.user_policy import load_policy
from bulletrace.pool.allocator import keep_freed_memory
from bulletrace.pool.parallel import Blob
from bulletrace.sim.track import Track, load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import lap_dir, load_laps, nominal_lap
from bulletrace.types import FlightResult


def flight_assets(track: str | Track, laps_dir: str | None, laps: list[str], checkpoint: str | None = None,
                  lines: bool = False) -> dict[str, Any]:
    """``{"track": Track, "laps": {name: SampledLap}, "checkpoint": Blob | None}`` for a job on
    ``track`` (a loaded Track, or its name or file); with ``lines`` also ``"lines"``: each lap's
    racing line (:func:`bulletrace.trajectory.nominal_lap` at the lap's lap time), what the ``line``
    teacher tracks.
    """
    tr = track if isinstance(track, Track) else load_track(track)
    folder = lap_dir(tr.source, laps_dir)
    assets: dict[str, Any] = {
        "track": tr, "laps": load_laps(folder, sorted(set(laps)), tr),
        "checkpoint": Blob.from_path(checkpoint) if checkpoint not in (None, "expert") else None}
    if lines:
        assets["lines"] = {name: nominal_lap(folder, tr, lap.lap_time) for name, lap in assets["laps"].items()}
    return assets


class WorkerCache:
    """One worker process's worlds, experts and controller, reused between flights."""

    def __init__(self):
        self.worlds: dict[tuple, World] = {}
        self.experts: dict[str, Any] = {}
        self.controllers: dict[str, Any] = {}
        self.looks_cache: dict[str, bool] = {}

    def world(self, track: Any, config: WorldConfig) -> World:
        """The worker's world for ``track`` (a Track) built with ``config``."""
        key = (track.content_sha256(), track.spec.name, repr(config))
        if key not in self.worlds:
            self.worlds[key] = World(track, config)
        return self.worlds[key]

    def looks(self, blob: Blob) -> bool:
        """Whether the checkpoint's controller needs the camera (a visual branch, or an embedded
        GateNet), read once per checkpoint (not once per flight).
        """
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.control.controller import read_controller_checkpoint

        if blob.sha256 not in self.looks_cache:
            ckpt = read_controller_checkpoint(blob)
            self.looks_cache[blob.sha256] = ckpt["_config"].branch != "none" or "gate_net" in ckpt
        return self.looks_cache[blob.sha256]

    @staticmethod
    def K(world: World) -> np.ndarray:
        """The intrinsics (3, 3) of ``world``'s camera (the identity when it has none)."""
        return world.camera.K if world.camera is not None else np.eye(3)

    def expert(self, config: Any) -> Any:
        """An MPC expert with ``config`` (an MPCConfig); reset by every rollout that uses it."""
        key = repr(config)
        if key not in self.experts:
            self.experts[key] = MPCExpert(config)
        return self.experts[key]

    def controller(self, blob: Blob, K: np.ndarray) -> Any:
        """The controller of checkpoint ``blob`` (loaded once per worker), its front end for intrinsics ``K``."""
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.control.controller import load_controller

        if blob.sha256 not in self.controllers:
            self.controllers.clear()  # one network at a time: DAgger replaces it every round
            self.controllers[blob.sha256] = load_controller(blob, K, threads=1)
        return self.controllers[blob.sha256]


    def user_policy(self, ref: str) -> Any:
        """A researcher's policy (``policy:pkg.module:factory``), made once per worker and reset every flight."""
        key = "user:" + ref
        if key not in self.controllers:
            self.controllers.clear()
            self.controllers[key] = load_policy(ref)
        return self.controllers[key]


_CACHE: WorkerCache | None = None


def worker_cache() -> WorkerCache:
    """This process's cache (made on first use, with torch on one thread: one worker per core, and
    the heap keeping freed memory for reuse, :func:`bulletrace.pool.allocator.keep_freed_memory`).
    """
    global _CACHE
    if _CACHE is None:
        import torch


        torch.set_num_threads(1)
        keep_freed_memory()
        _CACHE = WorkerCache()
    return _CACHE


def episode_result(name: str, episode: Any, row: Mapping[str, Any], extras: dict[str, Any] | None = None
                   ) -> FlightResult:
    """What a worker returns for one flight; the driver writes it (:func:`write_result`)."""
    return {"name": name, "episode": episode, "row": dict(row), "extras": extras}


def write_result(ds: Any, result: FlightResult) -> dict[str, Any]:
    """Write a worker's episode into the dataset ``ds`` (atomically, with its index row); the row."""
    ds.add(result["name"], result["episode"], summary=result["row"], extras=result["extras"])
    return result["row"]


__all__ = ["WorkerCache", "episode_result", "flight_assets", "worker_cache", "write_result"]
