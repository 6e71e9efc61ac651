"""Closed-loop evaluation of a controller (or the MPC expert) and its offline command errors.

**Protocol** (the paper's, with our start rule). Each flight starts ``lead_s`` (0.5 s) before
its reference lap's start, on the reference's straight-line continuation, optionally
perturbed; the MPC expert flies until the lap's start while the network already sees every
tick; from the lap's start (≈ 3 m and ≈ 0.3 s before gate 0) the network alone flies until
the lap is complete or a collision (gate, floor, arena bounds). Gates are counted from the
network's take-over, out of all the track's gates (every gate is the network's own;
``gates_before_network`` is recorded and is 0). Success = all gates and no collision.
Success rates carry a 95 % Wilson score interval.

**Offline errors** (Tables 2–3): the MPC flies each lap while the network computes its
command at every tick; MSE and L1 per command (c, ωx, ωy, ωz) against the MPC's.

Results are stored per flight (``<out>/flights/<name>.h5`` with the row in the index, and
``results.json``), so a table is rebuilt without flying again (:func:`load_results`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

import numpy as np
from tqdm import tqdm

from bulletrace.config import ConfigError, FlightSettings, to_mapping
from bulletrace.dataset import EpisodeDataset
from bulletrace.flights.policy_flights import FlightSpec, fly_eval, fly_offline
from bulletrace.flights.user_policy import PREFIX, is_policy, load_policy, source_sha256
from bulletrace.flights.workers import flight_assets, write_result
from bulletrace.pool.parallel import Backend, run_parallel, start_worker_server
from bulletrace.sim.track import Track
from bulletrace.tables import record_settings, table, write_text_atomic

COMMANDS = ("throttle", "roll_rate", "pitch_rate", "yaw_rate")


@dataclass
class EvalConfig(FlightSettings):
    """Which flights (the shared flight settings: :class:`bulletrace.config.FlightSettings`, with the
    paper's start perturbations): ``laps`` (names or splits), ``repetitions`` each, ``lead_s`` (s
    flown by the expert before the lap's start) and ``extra_time`` (s flown past the reference's end).
    With ``state_source: estimate`` the controller (and the lead's expert) fly on the EKF.
    """

    laps: list[str] = field(default_factory=lambda: ["test"])
    repetitions: int = 3
    perturb_pos: float = 0.2
    perturb_vel: float = 0.5
    lead_s: float = 0.5
    extra_time: float = 1.0

    def validate(self, source: str = "<EvalConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first setting out of its limit."""
        self.validate_flight(source, prefix)
        checks = [("lead_s", 0 <= self.lead_s <= 3, "a lead in [0, 3] s"),
                  ("extra_time", 0 <= self.extra_time <= 10, "a time in [0, 10] s")]
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(source, prefix + name, expected, getattr(self, name))


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """95 % Wilson score interval (lo, hi) of a success rate; (nan, nan) without trials."""
    if trials <= 0:
        return (math.nan, math.nan)
    p = successes / trials
    den = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / den
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / den
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    # Exact ends (the formula gives 1 - 1e-16 at k = n, which would put p outside its own interval).
    return (0.0 if successes == 0 else lo, 1.0 if successes == trials else hi)


def flight_specs(cfg: EvalConfig, track: Track | None = None) -> list[FlightSpec]:
    """Every flight of ``cfg``: laps × repetitions, a seed per flight (``track``: ``cfg.track``, loaded)."""
    from bulletrace.flights.laps import flight_seeds, select_laps

    specs = []
    for e in select_laps(track if track is not None else cfg.track, cfg.laps, cfg.laps_dir):
        lap = Path(e["file"]).stem
        for rep in range(cfg.repetitions):
            seed = int(flight_seeds(cfg.seed, e["seed"], rep).generate_state(1)[0])
            specs.append(FlightSpec(name=f"{lap}_r{rep:02d}", lap=lap, split=e["split"], seed=seed, repetition=rep))
    return specs


def settings_of(cfg: Any) -> dict[str, Any]:
    """``to_mapping(cfg)`` without ``laps_dir`` when it is None (folders made before it existed
    hold no such field, and None means the default laps) and without ``state_source`` when it is
    ``ground_truth``, and without a DAgger config's fields and network fields added later at their
    defaults (:data:`bulletrace.learning.dagger_config.ADDED_DAGGER_DEFAULTS`,
    :func:`bulletrace.control.dda.recorded_net_settings`).
    """
    d = to_mapping(cfg)
    if d.get("laps_dir") is None:
        d.pop("laps_dir", None)
    if d.get("state_source") == "ground_truth":  # likewise: the default, and what older folders flew on
        d.pop("state_source")
    if isinstance(d.get("net"), dict):  # a DAgger config: its later fields and its network's likewise
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.control.dda import recorded_net_settings
        from bulletrace.learning.dagger_config import ADDED_DAGGER_DEFAULTS

        d["net"] = recorded_net_settings(d["net"])
        d = {k: v for k, v in d.items() if not (k in ADDED_DAGGER_DEFAULTS and ADDED_DAGGER_DEFAULTS[k] == v)}
    return d


def evaluate(checkpoint: str, cfg: EvalConfig, out_dir: str | Path, workers: int | Backend = 1, video_flights: int = 0,
             progress: bool = True) -> dict[str, Any]:
    """Fly ``checkpoint`` (a controller .pt, ``"expert"``, or a user policy ``policy:pkg.module:factory``,
    :mod:`bulletrace.flights.user_policy`) on every flight of ``cfg``.

    Flights already in ``out_dir`` (same checkpoint, same settings) are not flown again. The
    first ``video_flights`` keep their frames (for a video). Returns :func:`summarise`'s dict.
    """
    cfg.validate()
    blob, policy_id = None, None
    if is_policy(checkpoint):  # a researcher's own controller (bulletrace.flights.user_policy)
        load_policy(checkpoint)  # a bad one fails here, once, with its name
        policy_id = f"{checkpoint}@{source_sha256(checkpoint)[:16]}"
    elif checkpoint != "expert":
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.control.controller import read_controller_checkpoint
        from bulletrace.pool.parallel import Blob

        # The bytes read once: the id recorded is that of the network flown, even if the file changes meanwhile.
        blob = Blob.from_path(checkpoint)
        read_controller_checkpoint(blob)  # a bad file fails here, once, with its name
    from bulletrace.sim.track import load_track

    track = load_track(cfg.track)  # once: the specs, the workers' assets and the summary share it
    specs = flight_specs(cfg, track)
    out = Path(out_dir)
    flown = blob.sha256[:16] if blob is not None else policy_id or "expert"
    record_settings(out / "config.json", {"checkpoint_sha": flown, "config": settings_of(cfg)}, "an evaluation")
    ds = EpisodeDataset(out / "flights")
    todo = [s for s in specs if not ds.has(s.name)]
    start_worker_server(workers, len(todo))
    tasks = [{"config": cfg, "spec": s, "checkpoint": checkpoint, "keep_frames": specs.index(s) < video_flights}
             for s in todo]
    shared = flight_assets(track, cfg.laps_dir, [s.lap for s in todo]) if todo else None
    if shared is not None:
        shared["checkpoint"] = blob
        shared["policy"] = checkpoint if policy_id else None
    label = checkpoint.removeprefix(PREFIX) if policy_id else Path(checkpoint).stem
    bar = tqdm(total=len(tasks), desc=f"evaluate {label}", unit="flight", disable=not progress)
    for result in run_parallel(fly_eval, tasks, workers, shared):
        row = write_result(ds, result)
        bar.update(1)
        bar.set_postfix(gates=row["gates"], ok=row["success"])
    bar.close()
    rows = [ds.index[s.name] for s in specs]
    if tasks or not (out / "paths.npz").exists():  # a re-run that flew nothing leaves it as it is
        write_paths(out / "paths.npz", ds, [r["episode"] for r in rows])
    result = summarise(rows, n_gates=track.n_gates)
    result.update({"checkpoint": checkpoint, "config": to_mapping(cfg)})
    write_text_atomic(out / "results.json", json.dumps({"summary": result, "flights": rows}, indent=1,
                                                       default=float))
    return result


def summarise(rows: list[dict[str, Any]], n_gates: int) -> dict[str, Any]:
    """Success rate with its interval, gates passed, per split and overall."""
    out: dict[str, Any] = {"n_gates": n_gates}
    for split in sorted({r["split"] for r in rows}) + ["all"]:
        sel = [r for r in rows if split == "all" or r["split"] == split]
        k = sum(bool(r["success"]) for r in sel)
        lo, hi = wilson_interval(k, len(sel))
        lap_times = [r["lap_time"] for r in sel if r["success"] and r["lap_time"] is not None]
        out[split] = {"flights": len(sel), "successes": k, "success_rate": k / len(sel) if sel else math.nan,
                      "ci95": [lo, hi], "gates_mean": float(np.mean([r["gates"] for r in sel])) if sel else math.nan,
                      "gates_fraction": float(np.mean([r["gates"] for r in sel]) / n_gates) if sel else math.nan,
                      "lap_time_median": float(np.median(lap_times)) if lap_times else None,
                      "collisions": {c: sum(r["collision"] == c for r in sel)
                                     for c in sorted({str(r["collision"]) for r in sel if r["collision"]})}}
    return out


PATHS_HZ = 10.0


def write_paths(path: str | Path, ds: EpisodeDataset, names: list[str]) -> Path:
    """The flown positions (world m, float32, ~10 Hz) of episodes ``names`` in one small file,
    so reports draw flights without the episode files (which stay out of the repository).
    """
    from bulletrace.dataset import read_episode

    paths = {}
    for name in names:
        ep, _ = read_episode(ds.path(name), frames=False)
        step = max(1, int(round(float(ep.meta.get("record_hz") or 25.0) / PATHS_HZ)))
        keep = np.r_[np.arange(0, len(ep.t), step), len(ep.t) - 1]  # and the last point (where it ended)
        paths[name] = np.column_stack([ep.t[keep], ep.state[keep, :3]]).astype(np.float32)
    from bulletrace.files import atomic_output

    path = Path(path)
    with atomic_output(path, ".npz") as tmp:
        # cast: numpy's stub types **kwds as allow_pickle (a cast stays valid if the stub changes)
        cast(Any, np.savez_compressed)(tmp, **paths)
    return path


def load_paths(path: str | Path) -> dict[str, np.ndarray]:
    """Episode name -> (N, 4) rows of (t s, x, y, z m) written by :func:`write_paths`."""
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def load_results(out_dir: str | Path) -> dict[str, Any]:
    """The stored summary and per-flight rows of an evaluation folder (no flying)."""
    path = Path(out_dir) / "results.json"
    if not path.exists():
        raise FileNotFoundError(f"{path}: no evaluation results here (run bulletrace fly --out {out_dir})")
    return json.loads(path.read_text())


def flights_table(rows: list[dict[str, Any]], n_gates: int) -> str:
    """Per-flight table for the terminal."""
    view = [{**r, "gates": f"{r['gates']}/{n_gates}", "collision": r["collision"] or "-"} for r in rows]
    return table(view, ["episode", "split", "gates", "success", "collision", "lap_time", "mean_err_m"])


def summary_lines(summary: dict[str, Any]) -> list[str]:
    """'split: k/n = p % [lo, hi], gates …' lines."""
    lines = []
    for split in [k for k, v in summary.items() if isinstance(v, dict) and "ci95" in v]:
        s = summary[split]
        lo, hi = s["ci95"]
        lines.append(f"{split:5s}: success {s['successes']}/{s['flights']} = {100 * s['success_rate']:.0f} % "
                     f"(95 % Wilson [{100 * lo:.0f}, {100 * hi:.0f}] %), gates {s['gates_mean']:.2f}/"
                     f"{summary['n_gates']}" + (f", median lap {s['lap_time_median']:.2f} s"
                                                if s["lap_time_median"] else ""))
    return lines


def offline_errors(checkpoint: str, cfg: EvalConfig, workers: int | Backend = 1, progress: bool = True
                   ) -> dict[str, Any]:
    """MSE and L1 per command of the network against the flying MPC, per split (one flight per lap)."""
    from bulletrace.flights.laps import select_laps

    specs = [FlightSpec(name=Path(e["file"]).stem, lap=Path(e["file"]).stem, split=e["split"], seed=cfg.seed)
             for e in select_laps(cfg.track, cfg.laps, cfg.laps_dir)]
    tasks = [{"config": cfg, "spec": s, "checkpoint": checkpoint} for s in specs]
    shared = flight_assets(cfg.track, cfg.laps_dir, [s.lap for s in specs], checkpoint)
    rows = list(tqdm(run_parallel(fly_offline, tasks, workers, shared), total=len(tasks), desc="offline errors",
                     disable=not progress))
    out: dict[str, Any] = {}
    for split in sorted({r["split"] for r in rows}):
        sel = [r for r in rows if r["split"] == split]
        n = sum(r["n"] for r in sel)
        if n == 0:  # every flight ended before the network's take-over: nothing to compare
            out[split] = {"ticks": 0, "mse": None, "l1": None, "mse_total": None, "l1_total": None}
            continue
        sq, ab = np.sum([r["sq"] for r in sel], axis=0) / n, np.sum([r["abs"] for r in sel], axis=0) / n
        out[split] = {"ticks": n, "mse": dict(zip(COMMANDS, map(float, sq))), "l1": dict(zip(COMMANDS, map(float, ab))),
                      "mse_total": float(sq.mean()), "l1_total": float(ab.mean())}
    return out
