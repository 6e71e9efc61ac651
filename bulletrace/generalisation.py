"""Generalisation study (beyond the paper): each controller on tracks no one trained on, and on
its own state estimate instead of ground truth.

For every controller (a checkpoint, or ``"expert"``):

- **flat, ground truth**: one flight per flat test lap under the evaluation protocol;
- **flat, estimate**: the same flights (same seeds, so the same starts) on the on-board EKF's
  estimate (``state_source: estimate``);
- **unseen tracks**: one test lap on each of ``n_tracks`` random tracks (seeds ``seed ..``;
  :func:`bulletrace.unseen.fly_random_tracks`). Controllers trained on a mix of random tracks
  (``tools/train_controller.py --random-tracks``, seeds from 10000) never saw these.

Writes ``<root>/generalisation.json`` (per controller: success, its 95 % Wilson interval and the
share of gates passed, for each condition) and ``<root>/generalisation.md`` (the table).
Every part is resumable: done flights are not flown again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bulletrace.evaluation import EvalConfig, evaluate, wilson_interval
from bulletrace.parallel import Backend
from bulletrace.report import table, write_text_atomic


def _cell(successes: int, flights: int, gates_fraction: float | None) -> dict[str, Any]:
    lo, hi = wilson_interval(successes, flights)
    return {"successes": successes, "flights": flights, "success_rate": successes / flights if flights else None,
            "ci95": [lo, hi], "gates_fraction": gates_fraction}


def _flat(checkpoint: str, out: Path, state_source: str, workers: int | Backend, laps: list[str],
          size: tuple[int, int]) -> dict[str, Any]:
    cfg = EvalConfig(laps=laps, repetitions=1, state_source=state_source, width=size[0], height=size[1])
    s = evaluate(checkpoint, cfg, out, workers=workers, progress=False)["all"]
    return _cell(s["successes"], s["flights"], s["gates_fraction"])


def generalisation(root: str | Path, controllers: dict[str, str], n_tracks: int = 20, seed: int = 0,
                   workers: int | Backend = 1, progress: bool = True, flat_laps: list[str] | None = None,
                   size: tuple[int, int] = (400, 300)) -> dict[str, Any]:
    """Fly every controller in the three conditions (see the module doc); returns the results.
    ``flat_laps``: the flat laps (names or splits; default the 18 test laps); ``size``: the
    camera's (width, height) in px, that of the controllers' training."""
    from tqdm import tqdm

    from bulletrace.unseen import fly_random_tracks

    root = Path(root)
    rows: dict[str, Any] = {}
    for name, ckpt in tqdm(controllers.items(), desc="generalisation", unit="controller", disable=not progress):
        laps = list(flat_laps or ["test"])
        gt = _flat(ckpt, root / "flat_ground_truth" / name, "ground_truth", workers, laps, size)
        est = _flat(ckpt, root / "flat_estimate" / name, "estimate", workers, laps, size)
        u = fly_random_tracks(root / "unseen" / name, n_tracks, seed, ckpt, workers=workers, progress=False,
                              size=size, tracks_dir=root / "tracks")  # the same tracks for every controller
        rows[name] = {"checkpoint": ckpt, "flat_ground_truth": gt, "flat_estimate": est,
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
    gates passed (dots) in each condition."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    ctrl = list(result["controllers"])
    x, w = np.arange(len(ctrl)), 0.26
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(ctrl)), 3.6))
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
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title(f"Generalisation: {result['n_tracks']} unseen random tracks, estimated state", fontsize=9)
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
