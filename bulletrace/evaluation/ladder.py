"""The privileged ladder: what perception must deliver for a teacher to be imitated (ours).

Each rung is a state-only (``none`` branch) DDA network trained by DAgger exactly as
``models/oracle.pt`` (preset ``cpu``, the 0.5 m position takeover), with one privileged input
added to its state branch (:mod:`bulletrace.control.privileged`) and one teacher
(:mod:`bulletrace.control.teachers`), then flown by the evaluation protocol on the training and
the test laps. A rung that flies says the information it was given suffices; a perception-sized
rung (a noisy gate measurement) that flies says what a front end must measure, and how well.

``p_err`` is the oracle's rung (``DDAConfig.position_input``: p − p_ref itself), for reference.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bulletrace.control.privileged import PRIVILEGED
from bulletrace.control.teachers import TEACHERS
from bulletrace.evaluation.protocol import EvalConfig, evaluate
from bulletrace.files import write_text_atomic
from bulletrace.learning.dagger import train_dagger
from bulletrace.learning.dagger_config import preset_config, takeover_settings
from bulletrace.pool.parallel import Backend

ORACLE_KIND = "p_err"


@dataclass(frozen=True)
class Rung:
    """One rung: the teacher that labels and the privileged input the network gets."""

    teacher: str
    kind: str

    @property
    def name(self) -> str:
        """``teacher:kind``, the rung's name in tables and run folders."""
        return f"{self.teacher}_{self.kind}"

    @staticmethod
    def parse(text: str) -> Rung:
        """``teacher:kind`` (e.g. ``line:gate10``); ValueError naming what is expected."""
        teacher, _, kind = text.partition(":")
        if teacher not in TEACHERS or kind not in (*PRIVILEGED, ORACLE_KIND):
            raise ValueError(f"rung {text!r}: expected teacher:input with teacher one of {', '.join(TEACHERS)} "
                             f"and input one of {', '.join([*PRIVILEGED, ORACLE_KIND])}")
        return Rung(teacher, kind)


def rung_config(rung: Rung, track: str = "flat", seed: int = 0, preset: str = "cpu") -> Any:
    """The DaggerConfig of a rung: ``oracle.pt``'s recipe (``bulletrace train-controller --branch none
    --takeover 0.5``) with the rung's input and teacher.
    """
    net: dict[str, Any] = {"position_input": True} if rung.kind == ORACLE_KIND else {"privileged": rung.kind}
    return preset_config(preset, "none", attention=None, track=track, seed=seed, teacher=rung.teacher, net=net,
                         **takeover_settings(0.5))


def run_ladder(rungs: list[Rung], out: str | Path, workers: int | Backend = 1, reps: int = 1, eval_seed: int = 7,
               track: str = "flat", preset: str = "cpu", progress: bool = True) -> list[dict[str, Any]]:
    """Train (or resume) every rung under ``out/<rung>``, fly it under ``out/eval_<rung>_x<reps>_s<seed>``
    on the training and test laps (``reps`` flights each, seeds from ``eval_seed``), and write
    ``out/ladder.json`` and ``out/ladder.md`` (the rungs asked for). Returns one row per rung.
    """
    out = Path(out)
    rows = []
    for rung in rungs:
        folder = out / rung.name
        log = train_dagger(rung_config(rung, track, preset=preset), folder, workers=workers, progress=progress)
        summary = evaluate(str(folder / "latest.pt"), EvalConfig(track=track, laps=["train", "test"], repetitions=reps,
                                                                 seed=eval_seed),
                           out / f"eval_{rung.name}_x{reps}_s{eval_seed}", workers=workers, progress=progress)
        last = log["rounds"][-1]
        rows.append({"rung": rung.name, "teacher": rung.teacher, "input": rung.kind,
                     "train": _cell(summary["train"]), "test": _cell(summary["test"]),
                     "gates_train": summary["train"]["gates_mean"], "gates_test": summary["test"]["gates_mean"],
                     "network_share": last.get("network_share"), "train_loss": last.get("train_loss"),
                     "val_loss": last.get("val_loss"), "train_min": log.get("wall_s", 0.0) / 60,
                     "collisions": summary["all"]["collisions"]})
    write_text_atomic(out / "ladder.json", json.dumps({"rows": rows, "reps": reps, "eval_seed": eval_seed}, indent=1))
    write_text_atomic(out / "ladder.md", markdown(rows))
    return rows


def _cell(split: dict[str, Any]) -> dict[str, Any]:
    return {"successes": split["successes"], "flights": split["flights"], "ci95": split["ci95"]}


def markdown(rows: list[dict[str, Any]]) -> str:
    """Table "what perception must deliver": success per split with its 95 % Wilson interval."""
    def cell(c: dict[str, Any]) -> str:
        lo, hi = c["ci95"]
        return f"{c['successes']}/{c['flights']} [{100 * lo:.0f}, {100 * hi:.0f}] %"

    lines = ["| teacher | input | train | test | gates train / test | net share | train / val loss |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        loss = (f"{r['train_loss']:.3f} / {r['val_loss']:.3f}" if r.get("train_loss") is not None
                and r.get("val_loss") is not None else "-")
        share = f"{r['network_share']:.2f}" if r.get("network_share") is not None else "-"
        lines.append(f"| {r['teacher']} | {r['input']} | {cell(r['train'])} | {cell(r['test'])} | "
                     f"{r['gates_train']:.1f} / {r['gates_test']:.1f} | {share} | {loss} |")
    return "\n".join(lines) + "\n"
