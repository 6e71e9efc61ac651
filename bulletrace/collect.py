"""Collecting episode datasets: fly (or replay) reference laps and write them to disk.

:func:`collect` flies the selected laps with the MPC expert through the one rollout
loop (``mode="expert"``) or replays them kinematically with the camera on
(``mode="replay"``, the attention dataset), optionally adds the visual front ends
(feature tracks, gaze, attention-map inputs) to each episode, and writes one file
per episode into an :class:`bulletrace.dataset.EpisodeDataset`. Episodes already on
disk are skipped, so an interrupted collection resumes where it stopped.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from tqdm import tqdm

from bulletrace.camera import CameraConfig
from bulletrace.config import ConfigError
from bulletrace.control.mpc import MPCConfig, MPCExpert
from bulletrace.dataset import EpisodeDataset, write_episode
from bulletrace.parallel import run_parallel
from bulletrace.report import table
from bulletrace.rollout import Episode, RolloutConfig, reference_state, rollout
from bulletrace.track import WORLDS_DIR, Track, load_track
from bulletrace.trajectory import load_lap, read_manifest
from bulletrace.vision.frontend import TracksFrontEnd
from bulletrace.world import QuadState, World, WorldConfig


@dataclass
class CollectConfig:
    """What to collect. ``laps``: lap names (``train_03``) or split names (``train``); empty = all."""

    track: str = "flat"
    laps: list[str] = field(default_factory=list)
    repetitions: int = 1
    perturb_pos: float = 0.0  # m, uniform ± on each axis of the initial position
    perturb_vel: float = 0.0  # m/s, uniform ± on each axis of the initial velocity
    mode: Literal["expert", "replay"] = "expert"
    camera: bool = False
    width: int = 400
    height: int = 300
    camera_hz: float = 15.0
    physics_hz: float = 500.0
    motor_tau: float = 0.03
    features: bool = False  # the tracks front end in the loop: 40×5 per frame in Episode.front_end
    gaze: bool = False  # modelled gaze at 60 Hz; with the frames it rebuilds the attention maps exactly
    keep_frames: bool = True
    seed: int = 0
    mpc: MPCConfig = field(default_factory=MPCConfig)

    def validate(self, source: str = "<CollectConfig>", prefix: str = "") -> None:
        if self.repetitions < 1:
            raise ConfigError(source, prefix + "repetitions", "an integer >= 1", self.repetitions)
        if (self.features or self.gaze or self.mode == "replay") and not self.camera:
            raise ConfigError(source, prefix + "camera", "true when features, gaze or replay are asked for",
                              self.camera)
        for name in ("perturb_pos", "perturb_vel"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= 10.0):
                raise ConfigError(source, prefix + name, "a finite value in [0, 10]", v)
        if not 0 <= self.seed < 2**32:
            raise ConfigError(source, prefix + "seed", "a seed in [0, 2**32)", self.seed)
        if not 0 < self.camera_hz <= self.physics_hz:
            raise ConfigError(source, prefix + "camera_hz", "a rate in (0, physics_hz]", self.camera_hz)
        self.world_config().validate(source, prefix)
        self.mpc.validate(source, prefix + "mpc.")

    def world_config(self) -> WorldConfig:
        """The world these episodes are flown in."""
        from bulletrace.quadrotor import QuadrotorConfig

        cam = CameraConfig(width=self.width, height=self.height) if self.camera else None
        return WorldConfig(physics_hz=self.physics_hz, quadrotor=QuadrotorConfig(motor_tau=self.motor_tau), camera=cam)


def lap_dir(track: str) -> Path:
    return WORLDS_DIR / "laps" / Path(track).stem


def select_laps(track: str, wanted: Iterable[str] = ()) -> list[dict[str, Any]]:
    """Manifest entries of the stored laps of ``track`` matching names or split names."""
    d = lap_dir(track)
    if not (d / "manifest.yaml").exists():
        raise FileNotFoundError(f"no stored reference laps for track '{track}' in {d} "
                                f"(make them with: python tools/make_laps.py --track {track})")
    entries = read_manifest(d)["laps"]
    wanted = list(wanted)
    if not wanted:
        return entries
    out = [e for e in entries if Path(e["file"]).stem in wanted or e["split"] in wanted]
    unknown = set(wanted) - {Path(e["file"]).stem for e in entries} - {e["split"] for e in entries}
    if unknown:
        raise ValueError(f"unknown laps or splits for track '{track}': {sorted(unknown)}")
    return out


def episode_name(lap: str, rep: int) -> str:
    return f"{lap}_r{rep:02d}"


def perturbed_start(reference, rng: np.random.Generator, dp: float, dv: float, t: float | None = None) -> QuadState:
    """The reference's state at ``t`` (default its start) with uniform ±``dp`` m / ±``dv`` m/s
    perturbations on each axis of position and velocity."""
    s = QuadState.from_array(reference_state(reference, float(reference.t0) if t is None else t))
    s.p = s.p + rng.uniform(-dp, dp, 3)
    s.v = s.v + rng.uniform(-dv, dv, 3)
    return s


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
    from bulletrace.vision.gaze import GazeConfig, model_gaze

    extras: dict[str, Any] = {}
    if cfg.gaze:
        from bulletrace.trajectory import SampledLap

        poses = reference
        if cfg.mode != "replay":  # gaze follows the flown poses
            poses = SampledLap.from_states(ep.t, ep.state, np.asarray(ep.events.get("gate_times", [])))
        gcfg = GazeConfig()
        g = model_gaze(poses, track, world.camera, rng, gcfg)
        extras["gaze"] = {"t": g.t, "px": g.px, "target": g.target, "in_image": g.in_image,
                          "width": g.width, "height": g.height, "rate_hz": gcfg.rate_hz}
    return extras


def _collect_lap(task: dict[str, Any]) -> list[dict[str, Any]]:
    """Worker: fly one lap's repetitions, write each episode file, return their table rows."""
    cfg: CollectConfig = task["config"]
    track = load_track(cfg.track)
    entry = task["entry"]
    lap_name = Path(entry["file"]).stem
    reference = load_lap(lap_dir(cfg.track) / entry["file"], track)
    rows = []
    with World(track, cfg.world_config()) as world:
        expert = MPCExpert(cfg.mpc)
        for rep in task["reps"]:
            name = episode_name(lap_name, rep)
            rng = np.random.default_rng([cfg.seed, int(entry["seed"]) % (2**32), rep])
            start = perturbed_start(reference, rng, cfg.perturb_pos, cfg.perturb_vel)
            if cfg.mode == "replay":
                start = None
            rc = RolloutConfig(camera_hz=cfg.camera_hz if cfg.camera else None, keep_frames=cfg.keep_frames,
                               kinematic=cfg.mode == "replay")
            front = TracksFrontEnd(world.camera.K) if cfg.features else None
            t = time.perf_counter()
            ep = rollout(world, expert, reference=reference, expert=expert, initial_state=start, config=rc,
                         front_end=front, rng=rng)
            ep.meta.update({"lap": lap_name, "split": entry["split"], "repetition": rep, "mode": cfg.mode,
                            "seed": cfg.seed, "lap_seed": entry["seed"]})
            extras = front_end_extras(cfg, world, track, ep, reference, rng)
            extras["split"] = entry["split"]
            extras["lap"] = lap_name
            wall = time.perf_counter() - t
            row = summarise(name, ep, wall)
            write_episode(Path(task["root"]) / f"{name}.h5", ep, extras, summary=row)
            rows.append(row)
    return rows


def collect(cfg: CollectConfig, out: str | Path, workers: int = 1, progress: bool = True) -> list[dict[str, Any]]:
    """Collect the episodes of ``cfg`` into ``out``; returns one summary row per new episode."""
    cfg.validate()
    entries = select_laps(cfg.track, cfg.laps)  # before any folder is made: a bad lap name writes nothing
    ds = EpisodeDataset(out)
    tasks = []
    for entry in entries:
        lap_name = Path(entry["file"]).stem
        reps = [r for r in range(cfg.repetitions) if not ds.has(episode_name(lap_name, r))]
        if reps:
            tasks.append({"config": cfg, "entry": entry, "reps": reps, "root": str(ds.root)})
    n = sum(len(t["reps"]) for t in tasks)
    rows: list[dict[str, Any]] = []
    bar = tqdm(total=n, desc=f"collect {cfg.mode}", unit="ep", disable=not progress)
    for lap_rows in run_parallel(_collect_lap, tasks, workers):
        for row in lap_rows:
            ds.record(row["episode"], row)
            rows.append(row)
            bar.update(1)
            bar.set_postfix(gates=row["gates"], err=f"{row['mean_err_m']:.2f}")
    bar.close()
    return rows


def summary_table(rows: list[dict[str, Any]]) -> str:
    """The per-episode table and a totals line, for the terminal."""
    if not rows:
        return "nothing new to collect (all episodes on disk)"
    rows = sorted(rows, key=lambda r: r["episode"])
    cols = ["episode", "gates", "collision", "lap_time", "mean_err_m", "max_err_m", "mpc_failures", "wall_s"]
    ok = sum(r["success"] for r in rows)
    return table(rows, cols) + f"\n{ok}/{len(rows)} episodes passed all gates without collision"


def check_expert(out: str | Path, workers: int = 1, reps: int = 10, perturb_pos: float = 0.2,
                 perturb_vel: float = 0.5, laps: Iterable[str] = (), track: str = "flat",
                 mean_limit: float = 0.3, max_limit: float = 1.0) -> dict[str, Any]:
    """Fly every lap with the expert, unperturbed and ``reps`` times perturbed; judge the results.

    Criteria: every unperturbed lap passes all gates without collision with mean position
    error ≤ ``mean_limit`` and max ≤ ``max_limit`` (m); of the perturbed flights, the share
    that passes all gates. Episodes go to ``out/nominal`` and ``out/perturbed`` (resumable).
    """
    out = Path(out)
    laps = list(laps)
    nominal_cfg = CollectConfig(track=track, laps=laps)
    perturbed_cfg = CollectConfig(track=track, laps=laps, repetitions=reps, perturb_pos=perturb_pos,
                                  perturb_vel=perturb_vel)
    collect(nominal_cfg, out / "nominal", workers)
    collect(perturbed_cfg, out / "perturbed", workers)
    nominal = sorted(EpisodeDataset(out / "nominal").index.values(), key=lambda r: r["episode"])
    perturbed = list(EpisodeDataset(out / "perturbed").index.values())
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
        "criteria": {"mean_limit_m": mean_limit, "max_limit_m": max_limit, "reps": reps,
                     "perturb_pos_m": perturb_pos, "perturb_vel_m_s": perturb_vel},
    }
