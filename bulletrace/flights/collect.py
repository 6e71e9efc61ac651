"""Collecting episode datasets: fly (or replay) reference laps and write them to disk.

:func:`collect` flies the selected laps with the MPC expert through the one rollout
loop (``mode="expert"``) or replays them kinematically with the camera on
(``mode="replay"``, the attention dataset), optionally adds the visual front ends
(feature tracks, gaze, attention-map inputs) to each episode, and writes one file
per episode into an :class:`bulletrace.dataset.EpisodeDataset`. Episodes already on
disk are skipped, so an interrupted collection resumes where it stopped; the folder's
``config.json`` records the settings (:func:`dataset_settings`), and a collection with
other settings into the same folder is an error naming what differs.

Laps come from :func:`bulletrace.trajectory.lap_dir` (next to the track file, or
``laps_dir``) and must have been made for the track's gates (the manifest's hash).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from bulletrace.config import ConfigError, FlightSettings, to_mapping
from bulletrace.control.mpc import MPCConfig
from bulletrace.dataset import EpisodeDataset
from bulletrace.flights.laps import episode_name, flight_seeds, lap_set_sha256, perturbed_start, select_laps
from bulletrace.flights.rollout import STATE_SOURCES, Episode, RolloutConfig, rollout
from bulletrace.flights.workers import episode_result, flight_assets, worker_cache, write_result
from bulletrace.pool.parallel import Backend, run_parallel, start_worker_server
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.track import Track, load_track
from bulletrace.sim.world import QuadState, World, WorldConfig
from bulletrace.tables import record_settings, table
from bulletrace.types import FlightResult
from bulletrace.vision.frontend import TracksFrontEnd


@dataclass
class CollectConfig(FlightSettings):
    """What to collect (the shared flight settings: :class:`bulletrace.config.FlightSettings`; the
    starts are not perturbed by default). ``laps``: lap names (``train_03``) or split names
    (``train``); empty = all.
    """

    laps: list[str] = field(default_factory=list)
    repetitions: int = 1
    mode: Literal["expert", "replay"] = "expert"
    camera: bool = False
    physics_hz: float = 500.0
    motor_tau: float = 0.03
    features: bool = False  # the tracks front end in the loop: 40×5 per frame in Episode.front_end
    gaze: bool = False  # modelled gaze at 60 Hz; with the frames it rebuilds the attention maps exactly
    keep_frames: bool = True
    mpc: MPCConfig = field(default_factory=MPCConfig)

    def validate(self, source: str = "<CollectConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first setting out of its limit."""
        self.validate_flight(source, prefix)
        if (self.features or self.gaze or self.mode == "replay") and not self.camera:
            raise ConfigError(source, prefix + "camera", "true when features, gaze or replay are asked for",
                              self.camera)
        if self.state_source not in STATE_SOURCES or (self.mode == "replay" and self.state_source != "ground_truth"):
            raise ConfigError(source, prefix + "state_source", f"one of {', '.join(STATE_SOURCES)} (a replay: "
                              "ground_truth)", self.state_source)
        self.world_config().validate(source, prefix)
        self.mpc.validate(source, prefix + "mpc.")

    def world_config(self) -> WorldConfig:
        """The world these episodes are flown in."""
        from bulletrace.sim.quadrotor import QuadrotorConfig

        cam = CameraConfig(width=self.width, height=self.height) if self.camera else None
        return WorldConfig(physics_hz=self.physics_hz, quadrotor=QuadrotorConfig(motor_tau=self.motor_tau), camera=cam)


__all__ = ["CollectConfig", "check_expert", "collect", "collected_rows", "dataset_settings", "summary_table"]


def dataset_settings(cfg: CollectConfig) -> dict[str, Any]:
    """The settings a dataset folder's episodes were made with (``config.json``): every field of
    ``cfg`` but the laps and repetitions asked for (a re-run may add or pick episodes) and the
    track and laps folder as named (replaced by the track's content hash and the lap set's).
    """
    d = {k: v for k, v in to_mapping(cfg).items() if k not in ("laps", "repetitions", "track", "laps_dir")}
    if d.get("state_source") == "ground_truth":  # folders made before the field existed flew on it
        d.pop("state_source")
    d["track_sha256"] = load_track(cfg.track).content_sha256()
    d["lap_set_sha256"] = lap_set_sha256(select_laps(cfg.track, (), cfg.laps_dir))
    return d


def requested_episodes(cfg: CollectConfig, entries: Iterable[dict[str, Any]]) -> list[str]:
    """The episode names ``cfg`` asks for: each selected lap × repetitions."""
    return [episode_name(Path(e["file"]).stem, r) for e in entries for r in range(cfg.repetitions)]


def summarise(name: str, ep: Episode, wall_s: float) -> dict[str, Any]:
    """One row of the collection table."""
    err = ep.position_error()
    return {"episode": name, "gates": ep.gates_passed, "collision": ep.events.get("collision"),
            "lap_time": ep.events.get("lap_time"), "mean_err_m": float(np.nanmean(err)),
            "max_err_m": float(np.nanmax(err)), "mpc_failures": ep.events.get("policy_failures", 0),
            "sim_s": float(ep.t[-1] - ep.t[0]), "wall_s": wall_s, "success": ep.success}


def front_end_extras(cfg: CollectConfig, world: World, track: Track, ep: Episode, reference,
                     rng: np.random.Generator) -> dict[str, Any]:
    """Modelled gaze for an episode (feature tracks come from the front end in the loop)."""
    from bulletrace.vision.attention.gaze import GazeConfig, model_gaze

    extras: dict[str, Any] = {}
    if cfg.gaze:
        from bulletrace.trajectory import SampledLap

        poses = reference
        if cfg.mode != "replay":  # gaze follows the flown poses
            poses = SampledLap.from_states(ep.t, ep.state, np.asarray(ep.events.get("gate_times", [])))
        gcfg = GazeConfig()
        g = model_gaze(poses, track, world.require_camera(), rng, gcfg)
        extras["gaze"] = {"t": g.t, "px": g.px, "target": g.target, "in_image": g.in_image,
                          "width": g.width, "height": g.height, "rate_hz": gcfg.rate_hz}
    return extras


def _collect_flight(task: dict[str, Any], shared: dict[str, Any]) -> FlightResult:
    """Worker: fly (or replay) one repetition of one lap; returns the episode for the driver to write."""
    cfg: CollectConfig = task["config"]
    entry, rep = task["entry"], task["rep"]
    lap_name = Path(entry["file"]).stem
    track, reference = shared["track"], shared["laps"][lap_name]
    c = worker_cache()
    world = c.world(track, cfg.world_config())
    expert = c.expert(cfg.mpc)
    name = episode_name(lap_name, rep)
    rng = np.random.default_rng(flight_seeds(cfg.seed, entry["seed"], rep))
    start: QuadState | None = perturbed_start(reference, rng, cfg.perturb_pos, cfg.perturb_vel)
    if cfg.mode == "replay":
        start = None
    rc = RolloutConfig(camera_hz=cfg.camera_hz if cfg.camera else None, keep_frames=cfg.keep_frames,
                       kinematic=cfg.mode == "replay", state_source=cfg.state_source)
    front = TracksFrontEnd(world.require_camera().K) if cfg.features else None
    t = time.perf_counter()
    ep = rollout(world, expert, reference=reference, expert=expert, initial_state=start, config=rc,
                 front_end=front, rng=rng)
    ep.meta.update({"lap": lap_name, "split": entry["split"], "repetition": rep, "mode": cfg.mode,
                    "seed": cfg.seed, "lap_seed": entry["seed"]})
    extras = front_end_extras(cfg, world, track, ep, reference, rng)
    extras["split"] = entry["split"]
    extras["lap"] = lap_name
    row = summarise(name, ep, time.perf_counter() - t)
    return episode_result(name, ep, row, extras)


def collect(cfg: CollectConfig, out: str | Path, workers: int | Backend = 1, progress: bool = True
            ) -> list[dict[str, Any]]:
    """Collect the episodes of ``cfg`` into ``out``; returns one summary row per new episode.

    ``out/config.json`` records :func:`dataset_settings`; a folder holding episodes made with
    other settings is a ValueError naming the fields that differ (nothing is flown or written).
    ``workers``: a number of local processes or a :class:`~bulletrace.pool.parallel.Backend`; one
    task per episode, written here (by the driver) as it arrives.
    """
    cfg.validate()
    entries = select_laps(cfg.track, cfg.laps, cfg.laps_dir)  # before any folder is made
    record_settings(Path(out) / "config.json", dataset_settings(cfg), "episodes")
    ds = EpisodeDataset(out)
    tasks: list[dict[str, Any]] = [
        {"config": cfg, "entry": entry, "rep": r} for entry in entries for r in range(cfg.repetitions)
        if not ds.has(episode_name(Path(entry["file"]).stem, r))]
    rows: list[dict[str, Any]] = []
    start_worker_server(workers, len(tasks))
    shared = flight_assets(cfg.track, cfg.laps_dir, [Path(t["entry"]["file"]).stem for t in tasks]) if tasks else None
    bar = tqdm(total=len(tasks), desc=f"collect {cfg.mode}", unit="ep", disable=not progress)
    for result in run_parallel(_collect_flight, tasks, workers, shared):
        row = write_result(ds, result)
        rows.append(row)
        bar.update(1)
        bar.set_postfix(gates=row["gates"], err=f"{row['mean_err_m']:.2f}")
    bar.close()
    return rows


def collected_rows(cfg: CollectConfig, out: str | Path) -> list[dict[str, Any]]:
    """The summary rows of exactly the episodes ``cfg`` asks for, from ``out``'s index (sorted)."""
    index = EpisodeDataset(out).index
    names = requested_episodes(cfg, select_laps(cfg.track, cfg.laps, cfg.laps_dir))
    return [{"episode": n, **index[n]} for n in sorted(names) if n in index]


def summary_table(rows: list[dict[str, Any]]) -> str:
    """The per-episode table and a totals line, for the terminal."""
    if not rows:
        return "(no episodes)"
    rows = sorted(rows, key=lambda r: r["episode"])
    cols = ["episode", "gates", "collision", "lap_time", "mean_err_m", "max_err_m", "mpc_failures", "wall_s"]
    ok = sum(r["success"] for r in rows)
    return table(rows, cols) + f"\n{ok}/{len(rows)} episodes passed all gates without collision"


def check_expert(out: str | Path, workers: int | Backend = 1, reps: int = 10, perturb_pos: float = 0.2,
                 perturb_vel: float = 0.5, laps: Iterable[str] = (), track: str = "flat",
                 mean_limit: float = 0.3, max_limit: float = 1.0, laps_dir: str | Path | None = None,
                 progress: bool = True, state_source: str = "ground_truth") -> dict[str, Any]:
    """Fly every lap with the expert, unperturbed and ``reps`` times perturbed; judge the results.
    ``state_source``: the expert flies on the true state or on the EKF's estimate.

    Criteria: every unperturbed lap passes all gates without collision with mean position
    error ≤ ``mean_limit`` and max ≤ ``max_limit`` (m); of the perturbed flights, the share
    that passes all gates. Episodes go to ``out/nominal`` and ``out/perturbed`` (resumable;
    each folder records its settings, and other settings there are an error). The verdict
    covers exactly the flights asked for (``laps`` × ``reps``), whatever else is on disk;
    ``new_flights`` counts those flown by this call.
    """
    out = Path(out)
    laps = list(laps)
    ld = None if laps_dir is None else str(laps_dir)
    nominal_cfg = CollectConfig(track=track, laps=laps, laps_dir=ld, state_source=state_source)
    perturbed_cfg = CollectConfig(track=track, laps=laps, laps_dir=ld, repetitions=reps, perturb_pos=perturb_pos,
                                  perturb_vel=perturb_vel, state_source=state_source)
    # Both folders' settings are checked (existing files first) before anything is flown or written.
    folders = sorted([(out / "nominal", nominal_cfg), (out / "perturbed", perturbed_cfg)],
                     key=lambda f: not (f[0] / "config.json").exists())
    for folder, c in folders:
        c.validate()
        record_settings(folder / "config.json", dataset_settings(c), "episodes")
    new = len(collect(nominal_cfg, out / "nominal", workers, progress))
    new += len(collect(perturbed_cfg, out / "perturbed", workers, progress))
    nominal = collected_rows(nominal_cfg, out / "nominal")
    perturbed = collected_rows(perturbed_cfg, out / "perturbed")
    ok_nominal = [r for r in nominal if r.get("success") and r.get("mean_err_m", np.inf) <= mean_limit
                  and r.get("max_err_m", np.inf) <= max_limit]
    share = sum(bool(r.get("success")) for r in perturbed) / max(len(perturbed), 1)
    return {
        "nominal_rows": nominal,
        "nominal_pass": len(ok_nominal), "nominal_total": len(nominal),
        "nominal_mean_err_m": float(np.mean([r.get("mean_err_m", np.nan) for r in nominal])) if nominal else None,
        "nominal_worst_max_err_m": float(max(r.get("max_err_m", np.inf) for r in nominal)) if nominal else None,
        "perturbed_success": share, "perturbed_total": len(perturbed),
        "perturbed_worst_max_err_m": (float(max(r.get("max_err_m", np.inf) for r in perturbed))
                                      if perturbed else None),
        "mpc_failures": int(sum(r.get("mpc_failures", 0) for r in nominal + perturbed)),
        "new_flights": new,
        "state_source": state_source,
        "criteria": {"mean_limit_m": mean_limit, "max_limit_m": max_limit, "reps": reps,
                     "perturb_pos_m": perturb_pos, "perturb_vel_m_s": perturb_vel},
    }
