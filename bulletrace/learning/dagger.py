"""DAgger: train a DDA controller by imitation of the MPC expert on the states it visits.

Read :func:`train_dagger` top to bottom; a round is

1. **Fly.** ``rollouts`` flights of the current network (round 0: the initial one) on the
   training laps, in worker processes (:func:`bulletrace.flights.policy_flights.fly_dagger`): the expert flies the
   first ``expert_lead_s`` seconds (the flight starts that long before the lap's start, on
   the reference's straight-line continuation), then the network's command is executed
   while it is within ``threshold`` of the expert's on every axis (|Δc| m/s², |Δω| rad/s),
   else the expert's; with probability ``noise_p`` per tick the expert's command plus
   uniform noise is executed instead. The MPC labels every network tick with a solve for the
   state actually visited, iterated to convergence (up to ``label_iterations`` SQP steps: with
   the real-time single step, labels 0.5 m off the expert's plan were up to 12 m/s² from a
   converged solve), ``label_fresh`` and ``solve_ok`` per row. The expert tracks the
   time-indexed reference, as the network's reference input is time-indexed too: a network
   that lags gets labels that catch up.
2. **Aggregate.** Each flight is an episode file holding the front-end outputs (tracks,
   attention features or small frames), never full frames. Flights with a collision or a
   mean position error above ``drop_error_m`` are kept on disk but left out of the data.
3. **Train** ``epochs`` epochs over all the data so far: MSE on the normalised command,
   Adam, gradient values clipped, validation on held-out training laps.
4. **Grow** the threshold by ``threshold_step`` and the noise probability ×``noise_growth``
   (capped at ``noise_p_max``); write ``round_<r>.pt``, ``latest.pt`` and the log.

Everything is resumable: a run killed (even with kill -9) and started again with the same
configuration keeps the flights on disk, flies the missing ones and continues training
from the last finished epoch. A different configuration in the same folder is an error.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from bulletrace.config import to_mapping
from bulletrace.control.controller import (
    controller_checkpoint,
    net_from_checkpoint,
    read_controller_checkpoint,
    save_controller,
)
from bulletrace.control.dda import DDANet, recorded_net_settings
from bulletrace.dataset import EpisodeDataset
from bulletrace.flights.laps import select_laps
from bulletrace.flights.policy_flights import FlightSpec, fly_dagger
from bulletrace.flights.rollout import WALL_PARTS
from bulletrace.flights.workers import flight_assets, write_result
from bulletrace.learning.cpu import precision_notice
from bulletrace.learning.dagger_config import DaggerConfig
from bulletrace.learning.dagger_data import DaggerData
from bulletrace.learning.training import import_optimiser, train_epochs
from bulletrace.pool.parallel import Backend, run_parallel, start_worker_server
from bulletrace.sim.track import Track, load_track
from bulletrace.tables import record_settings, write_text_atomic
from bulletrace.vision.attention.net import load_checkpoint
from bulletrace.vision.gate_net import read_gate_net_checkpoint
from bulletrace.viz.plots import save_figure


def _check_config(out: Path, cfg: DaggerConfig) -> None:
    """Write the run's config, or refuse a folder made with another one (saying what differs)."""
    path = out / "config.json"
    # A field the folder's file predates counts as its default.
    defaults = {k: v for k, v in to_mapping(DaggerConfig()).items() if k not in ("branch", "net")}
    settings = to_mapping(cfg)
    settings["net"] = recorded_net_settings(settings["net"])
    if settings["net"].get("privileged") == "none":  # folders from before the ladder have no such field
        settings["net"] = {k: v for k, v in settings["net"].items() if k != "privileged"}
    record_settings(path, settings, "a DAgger run", defaults)


def _flight_specs(cfg: DaggerConfig, r: int, laps: list[dict[str, Any]]) -> list[FlightSpec]:
    """The flights of round r: laps round-robin (offset per round), seeds per flight. An entry
    with a ``track`` key is a lap of one of ``cfg.extra_tracks``.
    """
    out = []
    for i in range(cfg.rollouts[r]):
        entry = laps[(i + sum(cfg.rollouts[:r])) % len(laps)]
        out.append(FlightSpec(name=f"r{r}_{i:03d}", lap=Path(entry["file"]).stem, split=entry["split"],
                              seed=int(np.random.SeedSequence([cfg.seed, r, i]).generate_state(1)[0]),
                              track=entry.get("track")))
    return out


def _training_laps(cfg: DaggerConfig, tracks: dict[str, Track]) -> list[dict[str, Any]]:
    """The training laps of the track and of every extra track (``tracks``: :func:`_load_tracks`),
    interleaved (so that a round of fewer flights than laps still visits every track).
    """
    own = list(select_laps(tracks[""], ["train"], cfg.laps_dir))
    extra = [[{**e, "track": t} for e in select_laps(tracks[t], ["train"])] for t in cfg.extra_tracks]
    if not extra:
        return own
    groups, out = [own] + extra, []
    for k in range(max(len(g) for g in groups)):
        out += [g[k] for g in groups if k < len(g)]
    return out


def _round_assets(cfg: DaggerConfig, specs: list[FlightSpec], checkpoint: str, tracks: dict[str, Track]
                  ) -> dict[str, Any]:
    """What the round's flights need: the own track's assets, and each extra track's under ``extra``."""
    lines = cfg.teacher == "line"
    shared = flight_assets(tracks[""], cfg.laps_dir, [s.lap for s in specs if s.track is None], checkpoint, lines)
    shared["extra"] = {t: flight_assets(tracks[t], None, [s.lap for s in specs if s.track == t], None, lines)
                       for t in sorted({s.track for s in specs if s.track is not None})}
    return shared


def _load_tracks(cfg: DaggerConfig) -> dict[str, Track]:
    """The run's tracks, each loaded once: "" the own track, then every extra track by its file."""
    return {"": load_track(cfg.track), **{t: load_track(t) for t in cfg.extra_tracks}}


def train_dagger(cfg: DaggerConfig, out_dir: str | Path, workers: int | Backend = 1, progress: bool = True
                 ) -> dict[str, Any]:
    """Run (or resume) DAgger into ``out_dir``; returns the per-round log.

    Writes ``config.json``, ``flights/`` (episode files and index), ``round_<r>.pt`` and
    ``latest.pt`` (controller checkpoints), ``train_state.pt`` (resume point),
    ``log.json`` and ``log.png``. Each round: fly (the missing flights only), fit the
    normalisation (round 0), train, record, save.
    """
    cfg.validate()
    if (notice := precision_notice(cfg.train_precision)) is not None:
        print(notice, file=sys.stderr)
    start_worker_server(workers)  # the pool's workers' imports, on the other core while this prepares
    import_optimiser()
    out = Path(out_dir)
    tracks = _load_tracks(cfg)
    laps = _training_laps(cfg, tracks)
    _check_config(out, cfg)
    flights = EpisodeDataset(out / "flights")
    log_path = out / "log.json"
    log = json.loads(log_path.read_text()) if log_path.exists() else {"rounds": []}
    attention, gate_net = _embedded_networks(cfg)
    init = out / "init.pt"
    torch.manual_seed(cfg.seed)
    if not init.exists():
        save_controller(init, controller_checkpoint(DDANet(cfg.net), attention, {"round": -1}, gate_net))
    current = out / "latest.pt" if log["rounds"] else init
    net = net_from_checkpoint(read_controller_checkpoint(current))
    data = DaggerData(cfg.branch, cfg.net.history, val_laps=set(cfg.val_laps), drop_error_m=cfg.drop_error_m,
                      position=cfg.net.position_input, privileged=cfg.net.privileged,
                      tracks=tracks if cfg.net.privileged != "none" else {})
    for name in flights.names():  # what earlier rounds flew
        data.add_file(flights.path(name), flights.index[name])
    t_run, threads = time.perf_counter(), torch.get_num_threads()
    for r in range(len(log["rounds"]), len(cfg.rollouts)):
        t0 = time.perf_counter()
        _fly_round(cfg, r, laps, tracks, flights, data, str(current), workers, progress)
        torch.set_num_threads(threads)  # in-process flights set one thread per worker
        rows = [flights.index[s.name] for s in _flight_specs(cfg, r, laps)]
        if r == 0 and not (out / "train_state.pt").exists():  # normalisation from the first round's data, then fixed
            net.fit_normalisation(*data.normalisation_arrays())
        t_train = time.perf_counter()
        losses = train_epochs(net, data, cfg, r, out / "train_state.pt", progress)
        entry = _round_entry(cfg, r, rows, data, losses, t_train - t0, time.perf_counter() - t_train)
        ckpt = controller_checkpoint(net, attention, {"round": r, "config": to_mapping(cfg), "log": entry}, gate_net)
        save_controller(out / f"round_{r}.pt", ckpt)
        save_controller(out / "latest.pt", ckpt)
        current = out / "latest.pt"
        log["rounds"].append(entry)
        log["wall_s"] = log.get("wall_s", 0.0) + time.perf_counter() - t_run
        t_run = time.perf_counter()
        write_text_atomic(log_path, json.dumps(log, indent=1))
        plot_log(log, out / "log.png")
    return log


def _embedded_networks(cfg: DaggerConfig) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
    """The attention checkpoint (attention branch) and the GateNet checkpoint the run's controllers carry."""
    attention = load_checkpoint(cfg.attention) if cfg.branch == "attention" and cfg.attention else None
    gate_net = None
    if cfg.gate_net is not None:
        gate_net = read_gate_net_checkpoint(cfg.gate_net)
    return attention, gate_net


def _fly_round(cfg: DaggerConfig, r: int, laps: list[dict[str, Any]], tracks: dict[str, Track],
               flights: EpisodeDataset, data: DaggerData, checkpoint: str, workers: int | Backend,
               progress: bool) -> None:
    """Fly round ``r``'s missing flights with ``checkpoint`` (a resumed round keeps what it flew); each
    episode is written as it arrives and its rows join ``data``.
    """
    specs = [s for s in _flight_specs(cfg, r, laps) if not flights.has(s.name)]
    tasks = [{"config": cfg, "spec": s, "round": r} for s in specs]
    shared = _round_assets(cfg, specs, checkpoint, tracks) if specs else None
    bar = tqdm(total=len(tasks), desc=f"round {r} flights", unit="flight", disable=not progress)
    for result in run_parallel(fly_dagger, tasks, workers, shared):
        row = write_result(flights, result)
        data.add_file(flights.path(row["episode"]), row)
        bar.update(1)
        bar.set_postfix(gates=row["gates"], net=f"{row['network_share']:.2f}")
    bar.close()


def _round_entry(cfg: DaggerConfig, r: int, rows: list[dict[str, Any]], data: DaggerData, losses: dict[str, Any],
                 fly_s: float, train_s: float) -> dict[str, Any]:
    """Round ``r``'s line of ``log.json``: its flights' outcomes, the data's size, the losses, the times (s):
    the round's flying and training wall time and its flights' parts (:func:`_fly_parts`).
    """
    return {"round": r, "rollouts": len(rows), "dropped": int(sum(not x["used"] for x in rows)),
            "threshold": cfg.round_threshold(r), "noise_p": cfg.round_noise_p(r),
            "network_share": float(np.mean([x["network_share"] for x in rows])),
            "gates_mean": float(np.mean([x["gates"] for x in rows])),
            "success": int(sum(bool(x["success"]) for x in rows)),
            "samples_train": int(len(data.samples("train"))), "samples_val": int(len(data.samples("val"))),
            "train_loss": losses["train_loss"], "val_loss": losses["val_loss"], "epochs": losses["epochs"],
            "fly_s": fly_s, "train_s": train_s, "fly_parts_s": _fly_parts(rows)}


def _fly_parts(rows: list[dict[str, Any]]) -> dict[str, float]:
    """Seconds the round's flights spent per part (rendering, front end, policy, expert labels,
    physics), summed over flights: worker-seconds, so on W workers about W × ``fly_s`` in all.
    Flights logged before the parts were timed count as zero.
    """
    return {part: float(sum(x.get("wall_s", {}).get(part, 0.0) for x in rows)) for part in WALL_PARTS}


def plot_log(log: dict[str, Any], path: str | Path) -> Path:
    """Per-round network share, gates passed and losses as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    rounds = log["rounds"]
    r = [x["round"] for x in rounds]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    axes[0].plot(r, [x["network_share"] for x in rounds], "o-")
    axes[0].set(title="ticks flown by the network", xlabel="round", ylim=(0, 1.02))
    axes[1].plot(r, [x["gates_mean"] for x in rounds], "o-", color="tab:green")
    axes[1].set(title="gates passed per flight (mean)", xlabel="round", ylim=(0, 10.5))
    ep = [(x["round"] + (e["epoch"] / max(len(x["epochs"]), 1)), e) for x in rounds for e in x["epochs"]]
    axes[2].plot([a for a, _ in ep], [e["train_loss"] for _, e in ep], label="train")
    if any(e["val_loss"] is not None for _, e in ep):
        axes[2].plot([a for a, e in ep if e["val_loss"] is not None],
                     [e["val_loss"] for _, e in ep if e["val_loss"] is not None], label="validation")
    axes[2].set(title="MSE (normalised command)", xlabel="round", yscale="log")
    axes[2].legend()
    fig.tight_layout()
    return save_figure(fig, path)

