"""Flights on tracks no one trained on: random tracks (``bulletrace.track_gen``), one held-out
lap each, flown by the MPC expert (or a controller) under the evaluation protocol.

``fly_random_tracks(out, n=50)`` draws tracks from seeds ``seed .. seed + n - 1``, writes each
track file and its laps under ``out/tracks/`` (the laps where every tool looks for them),
evaluates every one (``out/eval/<track>/``, resumable: done flights are not flown again) and
writes ``out/results.json``: per track gates and success, and the success rate over the tracks
with its 95 % Wilson interval. The folder records its settings; other settings are refused.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from tqdm import tqdm

from bulletrace.evaluation import EvalConfig, evaluate, wilson_interval
from bulletrace.parallel import Backend
from bulletrace.report import record_settings, write_text_atomic


def make_random_tracks(folder: str | Path, n: int, seed: int, shape: str = "loop", gates: int = 10,
                       splits: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """Tracks ``random_<shape>_<seed + i>`` (i < n) and their laps (``splits``, default one test
    lap) under ``folder``; a track already there (its laps' manifest written) is kept. One row
    per seed: ``track``, ``seed``, ``path``, ``generated`` (False with a ``reason`` when no
    feasible track was drawn)."""
    from bulletrace.track_gen import TrackGenConfig, generate_track, write_track
    from bulletrace.trajectory import lap_dir

    cfg = TrackGenConfig(n_gates=gates, shape=shape)
    cfg.validate()
    rows = []
    for i in range(n):
        name = f"random_{shape}_{seed + i}"
        path = Path(folder) / f"{name}.yaml"
        row = {"track": name, "seed": seed + i, "path": str(path), "generated": True}
        if not (lap_dir(path) / "manifest.yaml").exists():
            try:
                gen = generate_track(cfg, seed + i, name)
            except RuntimeError as e:  # no feasible draw within cfg.max_attempts
                row.update(generated=False, reason=str(e)[:200])
            else:
                write_track(gen, cfg, path, lap_dir(path), splits or {"test": 1})
        rows.append(row)
    return rows


def fly_random_tracks(out_dir: str | Path, n: int = 50, seed: int = 0, checkpoint: str = "expert",
                      shape: str = "loop", gates: int = 10, reps: int = 1, workers: int | Backend = 1,
                      progress: bool = True, size: tuple[int, int] = (400, 300),
                      tracks_dir: str | Path | None = None) -> dict[str, Any]:
    """Fly ``checkpoint`` on one test lap of each of ``n`` random tracks; returns the summary.
    ``tracks_dir``: where the tracks are made (default ``out/tracks``; runs may share one)."""
    from bulletrace.control.controller import read_controller_checkpoint

    if n < 1 or reps < 1:
        raise ValueError(f"n = {n}, reps = {reps}: expected at least one track and one repetition")
    if checkpoint != "expert":
        read_controller_checkpoint(checkpoint)
    out = Path(out_dir)
    record_settings(out / "config.json", {"n": n, "seed": seed, "shape": shape, "gates": gates, "reps": reps,
                                          "checkpoint": checkpoint}, "a random-track run")
    rows = []
    for i in tqdm(range(n), desc="random tracks", unit="track", disable=not progress):
        made = make_random_tracks(Path(tracks_dir) if tracks_dir else out / "tracks", 1, seed + i, shape, gates)[0]
        name, path = made["track"], Path(made["path"])
        if not made["generated"]:
            rows.append({k: made[k] for k in ("track", "seed", "generated", "reason")})
            continue
        s = evaluate(checkpoint, EvalConfig(track=str(path), laps=["test"], repetitions=reps, seed=seed + i,
                                width=size[0], height=size[1]),
                     out / "eval" / name, workers=workers, progress=False)
        res = json.loads((out / "eval" / name / "results.json").read_text())["flights"]
        rows.append({"track": name, "seed": seed + i, "generated": True, "flights": len(res),
                     "successes": s["all"]["successes"], "gates_mean": s["all"]["gates_mean"], "n_gates": gates,
                     "collisions": s["all"]["collisions"], "lap_time_median": s["all"]["lap_time_median"]})
    flown = [r for r in rows if r["generated"]]
    k, m = sum(r["successes"] for r in flown), sum(r["flights"] for r in flown)
    lo, hi = wilson_interval(k, m)
    summary = {"checkpoint": checkpoint, "tracks": n, "generated": len(flown), "flights": m, "successes": k,
               "success_rate": k / m if m else None, "ci95": [lo, hi],
               "gates_fraction": (sum(r["gates_mean"] * r["flights"] for r in flown) / (m * gates)) if m else None}
    write_text_atomic(out / "results.json", json.dumps({"summary": summary, "tracks": rows}, indent=1,
                                                       default=float))
    return summary
