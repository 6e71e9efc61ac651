"""Shipped models (``models/``): slim checkpoints with a model card each.

:func:`ship` copies an attention network and DDA controllers out of their training folders:
``attention_net.pt`` (weights and config only, no optimiser), ``<branch>.pt`` (controller
checkpoints; the attention controller embeds its attention network), and ``README.md`` with a
card per model: data, preset, training time, metrics, code version. :func:`shipped` lists what
a folder holds.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path
from typing import Any

from bulletrace.control.controller import read_controller_checkpoint, save_controller, slim_attention_checkpoint
from bulletrace.vision.attention.net import load_checkpoint, save_checkpoint


def _git_version() -> str:
    try:
        return subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True,
                              check=True, cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _fmt(v: Any) -> str:
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def ship(out_dir: str | Path, attention: str | Path | None, controllers: dict[str, str | Path],
         evaluations: dict[str, str | Path] | None = None, attention_metrics: str | Path | None = None) -> Path:
    """Write the models and ``README.md`` (model cards) into ``out_dir``; returns the card file.

    ``controllers``: branch -> DAgger run folder (its ``latest.pt`` and ``log.json``);
    ``evaluations``: branch -> evaluation folder (``results.json``, ``offline.json``) for the cards;
    ``attention_metrics``: a Table 1 JSON (``bulletrace eval-attention``).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    version = _git_version()
    cards = ["# Shipped models", "", "Trained on this project's CPU preset on a 2-core machine; load a controller "
             "with `bulletrace.control.controller.load_controller(path, camera_K)` or fly it with "
             "`bulletrace fly --ckpt models/<branch>.pt`.", ""]
    if attention is not None:
        ck = load_checkpoint(attention)
        slim = slim_attention_checkpoint(ck)
        save_checkpoint(out / "attention_net.pt", slim)
        hist = ck.get("history") or []
        cards += ["## attention_net.pt", "",
                  "- **What**: attention prediction network (ResNet-18 conv1..layer2 encoder from scratch, the paper's "
                  "decoder), input " + "×".join(map(str, slim["input_size"])) + ".",
                  "- **Data**: kinematic replays of the 18 training laps of the flat track with modelled gaze "
                  "(`bulletrace collect --mode replay --camera --gaze --camera-hz 20`), 3 laps held out for "
                  "validation.",
                  f"- **Training**: preset cpu, {len(hist)} epochs, "
                  f"{sum(h.get('train_s', 0) for h in hist) / 60:.0f} min on 2 cores; best validation KL "
                  f"{_fmt(ck.get('best_val_loss', min((h['val_loss'] for h in hist), default=float('nan'))))}."]
        if attention_metrics and Path(attention_metrics).exists():
            m = json.loads(Path(attention_metrics).read_text()).get("model", {})
            cards.append("- **Table 1 (test laps)**: " + ", ".join(f"{k} {_fmt(v)}" for k, v in m.items()
                                                                  if isinstance(v, float)))
        cards += [f"- **Code version**: {version}", ""]
    for branch, run in controllers.items():
        run = Path(run)
        ck = read_controller_checkpoint(run / "latest.pt")
        ck = {k: v for k, v in ck.items() if not k.startswith("_")}
        save_controller(out / f"{branch}.pt", ck)
        log = json.loads((run / "log.json").read_text())
        rounds = log["rounds"]
        cfg = ck["info"].get("config", {})
        cards += [f"## {branch}.pt", "",
                  f"- **What**: DDA controller, `{branch}` branch, history {ck['config']['history']} steps at "
                  f"{ck['config']['rate_hz']:g} Hz" + (f", frames {ck['config']['image_size']}"
                                                      if branch == "image" else "") + ".",
                  f"- **Data**: DAgger against the MPC expert on the flat track's training laps: {len(rounds)} rounds, "
                  f"{sum(r['rollouts'] for r in rounds)} flights ({sum(r['dropped'] for r in rounds)} dropped), "
                  f"{rounds[-1]['samples_train']} training and {rounds[-1]['samples_val']} validation ticks "
                  f"(validation laps {', '.join(cfg.get('val_laps', []))}).",
                  f"- **Training**: preset cpu, {log.get('wall_s', 0) / 60:.0f} min on 2 cores; last round: network "
                  f"executed {100 * rounds[-1]['network_share']:.0f} % of the ticks, train / validation loss "
                  f"{_fmt(rounds[-1]['train_loss'])} / {_fmt(rounds[-1]['val_loss'])} (MSE of the normalised command)."]
        ev = (evaluations or {}).get(branch)
        if ev and (Path(ev) / "results.json").exists():
            s = json.loads((Path(ev) / "results.json").read_text())["summary"]
            parts = [f"{sp} {s[sp]['successes']}/{s[sp]['flights']} = {100 * s[sp]['success_rate']:.0f} % "
                     f"[{100 * s[sp]['ci95'][0]:.0f}, {100 * s[sp]['ci95'][1]:.0f}] %, {s[sp]['gates_mean']:.1f} gates"
                     for sp in ("train", "test") if sp in s]
            cards.append("- **Closed loop** (success, 95 % Wilson, mean gates of 10): " + "; ".join(parts) + ".")
        cards += [f"- **Code version**: {version}", ""]
    (out / "README.md").write_text("\n".join(cards))
    return out / "README.md"


MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
"""The shipped models: package data (``bulletrace/models/``; ``./models`` links to it in a checkout)."""


def shipped(folder: str | Path = MODELS_DIR) -> dict[str, Path]:
    """Name -> path of every model in ``folder`` (attention_net and the controller branches)."""
    folder = Path(folder)
    return {p.stem: p for p in sorted(folder.glob("*.pt"))}


def resolve_checkpoint(text: str) -> str:
    """``expert``, an existing file, or the name of a shipped model (``vision_gatemap``,
    ``attention``, …) as its path; FileNotFoundError naming what is expected otherwise.
    """
    if text == "expert" or Path(text).is_file():
        return text
    models = shipped()
    if text in models:
        return str(models[text])
    raise FileNotFoundError(f"--ckpt {text}: no such file, and not a shipped model (expected a controller "
                            f"checkpoint .pt, 'expert', or one of {', '.join(models)})")
