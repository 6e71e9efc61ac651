"""The paper's numbers and our stored results side by side (Markdown tables, no flying).

:func:`success_table` reads the ``results.json`` of evaluation folders (``bulletrace fly --out``),
:func:`offline_tables` their ``offline.json`` (``--offline``): Tables 2–3 and Figs 5–6 of
Pfeiffer et al. (2022) with the paper's figures in adjacent columns.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from bulletrace.evaluation.protocol import COMMANDS

# Figs 5-6 (success over 18 laps × 10 flights) and Tables 2-3 (MSE, L1 per command).
PAPER_SUCCESS: dict[str, dict[str, tuple[float, float | None]]] = {
    "attention": {"train": (159, 180), "test": (130, 180)},
    "image": {"train": (0.61, None), "test": (0.39, None)},
    "tracks": {"train": (0.55, None), "test": (0.58, None)}}
PAPER_OFFLINE = {
    "train": {"image": {"mse": (0.51, 0.59, 0.60, 0.14), "l1": (0.58, 0.69, 0.60, 0.31)},
              "tracks": {"mse": (0.62, 0.20, 0.58, 0.04), "l1": (0.63, 0.36, 0.57, 0.15)},
              "attention": {"mse": (0.45, 0.23, 0.51, 0.04), "l1": (0.54, 0.39, 0.56, 0.14)}},
    "test": {"image": {"mse": (1.21, 5.35, 1.76, 543.10), "l1": (0.81, 0.68, 0.67, 0.76)},
             "tracks": {"mse": (1.17, 0.29, 0.90, 0.07), "l1": (0.85, 0.42, 0.71, 0.20)},
             "attention": {"mse": (1.21, 0.31, 0.96, 0.10), "l1": (0.86, 0.43, 0.75, 0.21)}},
}
NAMES = {"attention": "Attention prediction", "tracks": "Feature tracks", "image": "RGB images",
         "none": "Blind (state + reference)", "expert": "MPC expert",
         # Variants (ours, docs/study "Variants"): not the paper's controllers.
         "attention_takeover": "Attention, takeover DAgger (ours)",
         "attention_map": "Attention map + soft-argmax, takeover DAgger (ours)",
         "oracle": "Oracle: blind + position error (ours)",
         "oracle_mixed": "Oracle trained on flat + 19 random tracks (ours)",
         "attention_mixed": "Attention trained on flat + 19 random tracks",
         "vision_gatemap": "GateNet + map localiser, line teacher (ours; camera 160×120 at 25 Hz)",
         # The paper's comparison made with that recipe (ours): each branch + the gate input, line teacher.
         "gate_attention": "Attention + GateNet + map, line teacher (ours; camera 200×150 at 25 Hz)",
         "gate_tracks": "Feature tracks + GateNet + map, line teacher (ours; camera 200×150 at 25 Hz)",
         "gate_image": "RGB + GateNet + map, line teacher (ours; camera 200×150 at 25 Hz)"}


def _paper_rate(branch: str, split: str) -> str:
    v = PAPER_SUCCESS.get(branch, {}).get(split)
    if v is None:
        return "-"
    k, n = v
    return f"{100 * k / n:.0f} % ({k}/{n})" if n else f"{100 * k:.0f} %"


def success_table(folders: Mapping[str, str | Path]) -> str:
    """Markdown: per controller and split, successes/flights, rate, 95 % Wilson interval, gates, paper."""
    lines = ["| controller | split | success | 95 % CI (Wilson) | gates passed (of 10) | paper |",
             "|---|---|---|---|---|---|"]
    for branch, folder in folders.items():
        summary = json.loads((Path(folder) / "results.json").read_text())["summary"]
        for split in ("train", "test"):
            s = summary.get(split)
            if not s:
                continue
            lo, hi = s["ci95"]
            lines.append(f"| {NAMES.get(branch, branch)} | {split} | {s['successes']}/{s['flights']} = "
                         f"{100 * s['success_rate']:.0f} % | [{100 * lo:.0f}, {100 * hi:.0f}] % | "
                         f"{s['gates_mean']:.2f} | {_paper_rate(branch, split)} |")
    return "\n".join(lines)


def offline_tables(folders: dict[str, str | Path]) -> str:
    """Markdown Tables 2 (train) and 3 (test): MSE and L1 per command, ours / paper."""
    out = []
    for split, title in (("train", "Table 2 (training laps)"), ("test", "Table 3 (test laps)")):
        head = "| controller | " + " | ".join(f"{c} MSE | {c} L1" for c in COMMANDS) + " |"
        lines = [f"**{title}**: ours / paper", "", head, "|---|" + "---|---|" * len(COMMANDS)]
        for branch, folder in folders.items():
            path = Path(folder) / "offline.json"
            if not path.exists():
                continue
            e = json.loads(path.read_text()).get(split)
            if not e:
                continue
            paper = PAPER_OFFLINE[split].get(branch)
            cells = []
            for i, c in enumerate(COMMANDS):
                for metric in ("mse", "l1"):
                    ours = f"{e[metric][c]:.2f}" if e[metric] else "-"
                    cells.append(f"{ours} / {paper[metric][i]:.2f}" if paper else ours)
            lines.append(f"| {NAMES.get(branch, branch)} | " + " | ".join(cells) + " |")
        out.append("\n".join(lines))
    return "\n\n".join(out)


def _num(v: float | None) -> str:
    return "-" if v is None else f"{v:.3f}"


def training_table(runs: Mapping[str, str | Path]) -> str:
    """Markdown: per DAgger run, rounds, flights, dropped, final network share, wall time."""
    lines = ["| controller | rounds | flights (dropped) | ticks flown by the network, last round | "
             "final train / val loss | wall time |", "|---|---|---|---|---|---|"]
    for branch, folder in runs.items():
        log: dict[str, Any] = json.loads((Path(folder) / "log.json").read_text())
        r = log["rounds"]
        val = r[-1]["val_loss"]
        lines.append(f"| {NAMES.get(branch, branch)} | {len(r)} | {sum(x['rollouts'] for x in r)} "
                     f"({sum(x['dropped'] for x in r)}) | {100 * r[-1]['network_share']:.0f} % | "
                     f"{_num(r[-1]['train_loss'])} / {_num(val)} | "
                     f"{log.get('wall_s', 0) / 60:.1f} min |")
    return "\n".join(lines)
