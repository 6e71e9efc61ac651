"""Where a DAgger round's wall time goes, read from training runs' ``log.json``: which part to make faster.

``bulletrace bench --rounds RUN_DIR ...`` tabulates each run's rounds: flying and training
wall seconds, rounds per hour, and the flights' parts in worker-seconds (``fly_parts_s``, summed
over the round's flights by :func:`bulletrace.learning.dagger.train_dagger`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bulletrace.files import read_json
from bulletrace.flights.rollout import WALL_PARTS


def round_split(run_dirs: list[str | Path]) -> dict[str, Any]:
    """Per run folder (keyed by its name), per round: ``fly_s``, ``train_s``, ``round_s``,
    ``rounds_per_hour`` and the parts (worker-s; None in a log from before they were timed);
    ValueError naming a folder without a timed round.
    """
    out: dict[str, Any] = {}
    for run in run_dirs:
        log = read_json(Path(run) / "log.json", "DAgger log")
        rounds = [r for r in log.get("rounds", []) if isinstance(r, dict) and "fly_s" in r and "train_s" in r]
        if not rounds:
            raise ValueError(f"{run}/log.json: no timed round (a DAgger run of this version writes fly_s, train_s)")
        rows = []
        for r in rounds:
            total = float(r["fly_s"]) + float(r["train_s"])
            # a log from before the flights timed their parts has none (None, printed as "–")
            parts = ({p: float(r["fly_parts_s"].get(p, 0.0)) for p in WALL_PARTS}
                     if isinstance(r.get("fly_parts_s"), dict) else None)
            rows.append({"round": int(r["round"]), "fly_s": float(r["fly_s"]), "train_s": float(r["train_s"]),
                         "round_s": total, "rounds_per_hour": 3600.0 / total, "parts_worker_s": parts})
        out[Path(run).name] = rows
    return out


def format_round_split(split: dict[str, Any]) -> str:
    """The :func:`round_split` table as text, one line per run and round."""
    head = ["run", "round", "fly s", "train s", "rounds/h", *WALL_PARTS]
    lines = [" | ".join(head)]
    for name, rows in split.items():
        for r in rows:
            cells = [name, str(r["round"]), f"{r['fly_s']:.1f}", f"{r['train_s']:.1f}", f"{r['rounds_per_hour']:.1f}",
                     *(f"{r['parts_worker_s'][p]:.1f}" if r["parts_worker_s"] else "–" for p in WALL_PARTS)]
            lines.append(" | ".join(cells))
    return "\n".join(lines)
