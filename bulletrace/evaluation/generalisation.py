"""Generalisation study (beyond the paper): each controller on tracks no one trained on, and on
its own state estimate instead of ground truth.

For every controller (a checkpoint, or ``"expert"``):

- **flat, ground truth**: one flight per flat test lap under the evaluation protocol;
- **flat, estimate**: the same flights (same seeds, so the same starts) on the on-board EKF's
  estimate (``state_source: estimate``);
- **unseen tracks**: one test lap on each of ``n_tracks`` random tracks (seeds ``seed ..``;
  :func:`fly_random_tracks`). Controllers trained on a mix of random tracks
  (``bulletrace train-controller --random-tracks``, seeds from 10000) never saw these.

Random tracks (``bulletrace random-tracks``): flights on tracks no one trained on, drawn by
:mod:`bulletrace.trajectory.track_gen`, one held-out lap each, flown by the MPC expert (or a
controller) under the evaluation protocol. ``fly_random_tracks(out, n=50)`` draws tracks
from seeds ``seed .. seed + n - 1``, writes each track file and its laps under
``out/tracks/`` (the laps where every tool looks for them), evaluates every one
(``out/eval/<track>/``, resumable: done flights are not flown again) and writes
``out/results.json``: per track gates and success, and the success rate over the tracks with
its 95 % Wilson interval. The folder records its settings; other settings are refused.

The study writes ``<root>/generalisation.json`` (per controller: success, its 95 % Wilson interval and the
share of gates passed, for each condition) and ``<root>/generalisation.md`` (the table).
Every part is resumable: done flights are not flown again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, cast

from tqdm import tqdm

from bulletrace.control.controller import read_controller_checkpoint, trained_camera
from bulletrace.evaluation.protocol import EvalConfig, evaluate, wilson_interval
from bulletrace.pool.parallel import Backend
from bulletrace.tables import record_settings, table, write_text_atomic
from bulletrace.trajectory import lap_dir
from bulletrace.trajectory.track_gen import TrackGenConfig, generate_track, write_track


def _cell(successes: int, flights: int, gates_fraction: float | None) -> dict[str, Any]:
    lo, hi = wilson_interval(successes, flights)
    return {"successes": successes, "flights": flights, "success_rate": successes / flights if flights else None,
            "ci95": [lo, hi], "gates_fraction": gates_fraction}


def _flat(checkpoint: str, out: Path, state_source: str, workers: int | Backend, laps: list[str],
          size: tuple[int, int], camera_hz: float = 15.0) -> dict[str, Any]:
    cfg = EvalConfig(laps=laps, repetitions=1, state_source=state_source, width=size[0], height=size[1],
                     camera_hz=camera_hz)
    s = evaluate(checkpoint, cfg, out, workers=workers, progress=False)["all"]
    return _cell(s["successes"], s["flights"], s["gates_fraction"])


def generalisation(root: str | Path, controllers: dict[str, str], n_tracks: int = 20, seed: int = 0,
                   workers: int | Backend = 1, progress: bool = True, flat_laps: list[str] | None = None,
                   size: tuple[int, int] = (400, 300)) -> dict[str, Any]:
    """Fly every controller in the three conditions (see the module doc); returns the results.
    ``flat_laps``: the flat laps (names or splits; default the 18 test laps); ``size``: the
    camera's (width, height) in px, that of the controllers' training (a controller that embeds a
    GateNet, and a tracks controller, fly with the camera they were trained on,
    :func:`bulletrace.control.controller.trained_camera`).
    """
    from tqdm import tqdm


    root = Path(root)
    rows: dict[str, Any] = {}
    for name, ckpt in tqdm(controllers.items(), desc="generalisation", unit="controller", disable=not progress):
        laps = list(flat_laps or ["test"])
        w, h, hz = trained_camera(ckpt, size[0], size[1], 15.0)
        gt = _flat(ckpt, root / "flat_ground_truth" / name, "ground_truth", workers, laps, (w, h), hz)
        est = _flat(ckpt, root / "flat_estimate" / name, "estimate", workers, laps, (w, h), hz)
        u = fly_random_tracks(root / "unseen" / name, n_tracks, seed, ckpt, workers=workers, progress=False,
                              size=(w, h), tracks_dir=root / "tracks", camera_hz=hz)  # the same tracks for all
        rows[name] = {"checkpoint": ckpt, "camera": [w, h, hz], "flat_ground_truth": gt, "flat_estimate": est,
                      "unseen": _cell(u["successes"], u["flights"], u["gates_fraction"]),
                      "unseen_tracks": u["generated"]}
    result = {"n_tracks": n_tracks, "seed": seed, "controllers": rows}
    write_text_atomic(root / "generalisation.json", json.dumps(result, indent=1, default=float))
    write_text_atomic(root / "generalisation.md", generalisation_table(result) + "\n")
    plot_generalisation(result, root / "generalisation.png")
    return result


CONDITIONS = (("flat_ground_truth", "flat, ground truth"), ("flat_estimate", "flat, estimated state"),
              ("unseen", "unseen random tracks"))


def plot_generalisation(result: dict[str, Any], path: str | Path, names: dict[str, str] | None = None) -> Path:
    """Grouped bars per controller: success rate (with its 95 % Wilson interval) and share of
    gates passed (dots) in each condition.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ctrl = list(result["controllers"])
    x, w = np.arange(len(ctrl)), 0.26
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(ctrl)), 4.2))
    for j, (key, label) in enumerate(CONDITIONS):
        cells = [result["controllers"][c][key] for c in ctrl]
        rate = np.array([c["success_rate"] or 0.0 for c in cells])
        lo = rate - np.array([c["ci95"][0] for c in cells])
        hi = np.array([c["ci95"][1] for c in cells]) - rate
        pos = x + (j - 1) * w
        ax.bar(pos, rate, w, yerr=[lo, hi], capsize=2, label=f"{label}: success", color=f"C{j}", alpha=0.8)
        ax.plot(pos, [c["gates_fraction"] or 0.0 for c in cells], "o", color="k", ms=3,
                label="share of gates passed" if j == 0 else None)
    ax.set_xticks(x, [(names or {}).get(c, c) for c in ctrl], rotation=20, ha="right", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate / gates")
    # Below the axes: inside, it covers the bars of controllers near 100 %.
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.32), ncol=2, frameon=False)
    ax.set_title(f"Flat test laps (true and estimated state) and {result['n_tracks']} unseen random tracks",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def _fmt(c: dict[str, Any]) -> str:
    if not c["flights"]:
        return "-"
    lo, hi = c["ci95"]
    return (f"{c['successes']}/{c['flights']} = {100 * c['success_rate']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}], "
            f"gates {100 * (c['gates_fraction'] or 0):.0f} %")


def generalisation_table(result: dict[str, Any], names: dict[str, str] | None = None) -> str:
    """Markdown: per controller, success [95 % Wilson] and gates passed in each condition."""
    rows = [{"controller": (names or {}).get(k, k), "flat, ground truth": _fmt(r["flat_ground_truth"]),
             "flat, estimated state": _fmt(r["flat_estimate"]),
             f"{r['unseen_tracks']} unseen random track{'s' * (r['unseen_tracks'] != 1)}": _fmt(r["unseen"])}
            for k, r in result["controllers"].items()]
    return table(rows, markdown=True)


# --- random tracks: one held-out lap each, under the evaluation protocol ------------------------


def make_random_tracks(folder: str | Path, n: int, seed: int, shape: str = "loop", gates: int = 10,
                       splits: dict[str, int] | None = None) -> list[dict[str, Any]]:
    """Tracks ``random_<shape>_<seed + i>`` (i < n) and their laps (``splits``, default one test
    lap) under ``folder``; a track already there (its laps' manifest written) is kept. One row
    per seed: ``track``, ``seed``, ``path``, ``generated`` (False with a ``reason`` when no
    feasible track was drawn).
    """
    cfg = TrackGenConfig(n_gates=gates, shape=cast(Any, shape))  # validated by TrackGenConfig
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
                      tracks_dir: str | Path | None = None, camera_hz: float = 15.0) -> dict[str, Any]:
    """Fly ``checkpoint`` on one test lap of each of ``n`` random tracks; returns the summary.
    ``tracks_dir``: where the tracks are made (default ``out/tracks``; runs may share one);
    ``size`` (width, height) px and ``camera_hz``: the camera.
    """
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
                                            width=size[0], height=size[1], camera_hz=camera_hz),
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
