"""The paper's study in one command (``bulletrace reproduce``): stages, each recorded and resumable.

Stages, in order (folders under the study root)::

    attention_data   kinematic replays of the laps with the camera and modelled gaze
    attention        the attention network (best.pt) and Table 1 (table1.md/.json, examples.png)
    dagger_<branch>  DAgger for tracks, attention, image and none (latest.pt each)
    eval_<name>      closed-loop evaluation (results.json) and, for controllers, offline errors
                     (offline.json); the MPC expert is evaluated too as a reference row
    report           report.md, report.json and the figures (:mod:`bulletrace.study.report`)

Every stage writes ``stages/<name>.json`` when it finishes, with the hash of the settings it ran
with. A finished stage with the same settings is skipped; with other settings it is an error
that says what differs (use another root); an unfinished stage is resumed (each stage's own
work is resumable). ``models`` (e.g. ``models/``): take the attention network and the
controllers from there instead of training them.
"""

from __future__ import annotations

import functools
import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bulletrace.control.controller import trained_camera
from bulletrace.evaluation.generalisation import generalisation
from bulletrace.evaluation.protocol import EvalConfig, evaluate, offline_errors
from bulletrace.evaluation.protocol import settings_of as to_mapping  # without laps_dir when None
from bulletrace.flights.collect import CollectConfig, collect
from bulletrace.learning.dagger import train_dagger
from bulletrace.learning.dagger_config import preset_config
from bulletrace.study.report import write_report
from bulletrace.tables import settings_diff, write_text_atomic
from bulletrace.types import BRANCHES
from bulletrace.vision.attention.net import load_checkpoint
from bulletrace.vision.attention.train import evaluate_attention, plot_examples, save_results, train_attention
from bulletrace.vision.attention.train import preset as att_preset


@dataclass
class StudyPreset:
    """Sizes of one study run (see :data:`PRESETS`)."""

    replay_laps: list[str] = field(default_factory=list)  # empty: all 36
    replay_camera_hz: float = 20.0
    attention_preset: str = "cpu"
    attention_overrides: dict[str, Any] = field(default_factory=dict)
    dagger_preset: str = "cpu"
    dagger_overrides: dict[str, Any] = field(default_factory=dict)
    eval_laps: list[str] = field(default_factory=lambda: ["train", "test"])
    eval_reps: int = 10
    eval_size: tuple[int, int] = (400, 300)
    table1_stride: int = 2
    unseen_tracks: int = 20  # the generalisation stage's random tracks (0: no such stage)
    generalisation_laps: list[str] = field(default_factory=lambda: ["test"])


PRESETS: dict[str, StudyPreset] = {
    "smoke": StudyPreset(replay_laps=["train_00", "train_01", "test_00"], replay_camera_hz=5.0,
                         attention_overrides={"epochs": 1, "frame_stride": 2, "input_size": (60, 80),
                                              "val_fraction": 0.0, "batch_size": 8},
                         dagger_preset="tiny", eval_laps=["train_02", "test_01"], eval_reps=1,
                         eval_size=(160, 120), table1_stride=4, unseen_tracks=1,
                         generalisation_laps=["test_01"]),
    "cpu": StudyPreset(),
    "paper": StudyPreset(attention_preset="paper", dagger_preset="paper"),
}


def settings_hash(settings: dict[str, Any]) -> str:
    """16 hex digits identifying a stage's settings (sorted JSON, sha256)."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True, default=str).encode()).hexdigest()[:16]


class Stages:
    """Runs named stages under ``root`` once per settings (see the module doc)."""

    def __init__(self, root: str | Path, echo: Callable[[str], None] = print):
        self.root = Path(root)
        (self.root / "stages").mkdir(parents=True, exist_ok=True)
        self.echo = echo
        self.summary: list[dict[str, Any]] = []

    def run(self, name: str, settings: dict[str, Any], fn: Callable[[], Any],
            key_figure: Callable[[Any], str] = lambda r: "") -> Any:
        """Run stage ``name`` with ``settings`` and return its result; a stage done before with the same
        settings is skipped (its stored result returned), with other settings it is a ValueError.
        """
        record = self.root / "stages" / f"{name}.json"
        h = settings_hash(settings)
        if record.exists():
            done = json.loads(record.read_text())
            if done["hash"] != h:
                raise ValueError(f"{self.root}: stage '{name}' was run with other settings ("
                                 f"{settings_diff(done['settings'], settings)}); use another --out")
            self.echo(f"[{name}] done before with the same settings: skipped")
            self.summary.append({"stage": name, "wall_min": done["wall_s"] / 60, "key": done["key"],
                                 "skipped": True})
            return done.get("result")
        self.echo(f"[{name}] running ...")
        t = time.perf_counter()
        result = fn()
        wall = time.perf_counter() - t
        key = key_figure(result)
        write_text_atomic(record, json.dumps({"hash": h, "settings": settings, "wall_s": wall, "key": key,
                                              "result": result if _plain(result) else None}, indent=1, default=str))
        self.echo(f"[{name}] done in {wall / 60:.1f} min  {key}")
        self.summary.append({"stage": name, "wall_min": wall / 60, "key": key, "skipped": False})
        return result


def _plain(x: Any) -> bool:
    try:
        json.dumps(x)
        return True
    except TypeError:
        return False


def _dagger_wall_s(cfg: Any, out: Path, workers: Any, progress: bool) -> float:
    """Train one DAgger controller; its wall-clock time (s), the stage's record."""
    return float(train_dagger(cfg, out, workers, progress)["wall_s"])


def reproduce(root: str | Path, preset: str = "cpu", models: str | Path | None = None, workers: int = 1,
              branches: tuple[str, ...] = BRANCHES, progress: bool = True,
              laps_dir: str | None = None) -> list[dict[str, Any]]:
    """Run (or resume) the whole study under ``root``; returns the per-stage summary rows.
    ``laps_dir``: the flat track's laps folder (default the shipped laps). The stages, in order:
    the attention data, the attention network and its Table 1, a DAgger run per branch, an
    evaluation per controller (and the expert), the unseen tracks, the report.
    """
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}: expected one of {', '.join(PRESETS)}")
    p = PRESETS[preset]
    root = Path(root)
    st = Stages(root)
    models = Path(models) if models else None
    att_ckpt = _attention_stages(st, p, root, models, laps_dir, workers, progress)
    ckpts = _dagger_stages(st, p, root, models, att_ckpt, branches, laps_dir, workers, progress)
    w, h = _eval_stages(st, p, root, ckpts, laps_dir, workers, progress)
    if p.unseen_tracks:
        controllers = {"expert": "expert", **ckpts}
        settings: dict[str, Any] = {"controllers": controllers, "n_tracks": p.unseen_tracks,
                                    "laps": p.generalisation_laps, "size": [w, h]}
        cameras = {k: list(trained_camera(c, w, h, 15.0)) for k, c in controllers.items()}
        if any(cam != [w, h, 15.0] for cam in cameras.values()):  # recorded only then: older studies match
            settings["cameras"] = cameras
        st.run("generalisation", settings,
               functools.partial(generalisation, root / "generalisation", controllers, p.unseen_tracks, 0, workers,
                                 progress, p.generalisation_laps, (w, h)),
               lambda r: ", ".join(f"{k} unseen {100 * (c['unseen']['gates_fraction'] or 0):.0f} % gates"
                                   for k, c in r["controllers"].items()))
    report = write_report(root, list(ckpts))
    st.summary.append({"stage": "report", "wall_min": 0.0, "key": str(report), "skipped": False})
    return st.summary


def _attention_stages(st: Stages, p: Any, root: Path, models: Path | None, laps_dir: str | None, workers: int,
                      progress: bool) -> Path:
    """The replays with gaze, the attention network (or the shipped one in ``models``) and its Table 1;
    the attention checkpoint's path.
    """
    data = root / "attention_data"
    ccfg = CollectConfig(laps=p.replay_laps, laps_dir=laps_dir, mode="replay", camera=True, gaze=True,
                         camera_hz=p.replay_camera_hz)
    st.run("attention_data", to_mapping(ccfg), lambda: len(collect(ccfg, data, workers=workers, progress=progress)),
           lambda n: f"{n} new replays")
    att_dir = root / "attention"
    if models is not None and (models / "attention_net.pt").exists():
        att_ckpt = models / "attention_net.pt"
    else:
        acfg = att_preset(p.attention_preset, out_dir=str(att_dir), data=str(data), **p.attention_overrides)
        st.run("attention", {**acfg.to_dict(), "data": str(data)},
               lambda: train_attention(acfg, resume=True, progress=progress)["best_val_loss"],
               lambda v: f"best validation KL {v:.3f}" if isinstance(v, float) else "")
        att_ckpt = att_dir / "best.pt"
    st.run("table1", {"checkpoint": str(att_ckpt), "stride": p.table1_stride},
           functools.partial(_table1, att_ckpt, data, att_dir, p.table1_stride, progress),
           lambda r: f"model KL {r.get('model', {}).get('kl', float('nan')):.3f}" if isinstance(r, dict) else "")
    return att_ckpt


def _table1(att_ckpt: Path, data: Path, att_dir: Path, stride: int, progress: bool) -> dict[str, Any]:
    """Table 1 of ``att_ckpt`` on the replays in ``data``, written under ``att_dir`` with example maps.

    The mean baseline is the checkpoint's stored mean training map; a checkpoint without one (the
    shipped ``models/attention_net.pt`` is stored without it) takes it from ``data``'s training laps.
    """
    train_data = None if load_checkpoint(att_ckpt).get("mean_map") is not None else data
    res = evaluate_attention(str(att_ckpt), data, train_data=train_data, frame_stride=stride, progress=progress)
    save_results(res, att_dir / "table1")
    plot_examples(str(att_ckpt), data, att_dir / "examples.png", n=8)
    return {k: v for k, v in res.items() if isinstance(v, dict)}


def _dagger_stages(st: Stages, p: Any, root: Path, models: Path | None, att_ckpt: Path, branches: tuple[str, ...],
                   laps_dir: str | None, workers: int, progress: bool) -> dict[str, str]:
    """A DAgger run per branch (or the shipped controller in ``models``); branch -> checkpoint."""
    ckpts: dict[str, str] = {}
    for branch in branches:
        shipped = models / f"{branch}.pt" if models is not None else None
        if shipped is not None and shipped.exists():
            ckpts[branch] = str(shipped)
            continue
        dcfg = preset_config(p.dagger_preset, branch, attention=str(att_ckpt) if branch == "attention" else None,
                             laps_dir=laps_dir, **p.dagger_overrides)
        out = root / f"dagger_{branch}"
        st.run(f"dagger_{branch}", to_mapping(dcfg),
               functools.partial(_dagger_wall_s, dcfg, out, workers, progress),
               lambda s: f"{s / 60:.1f} min")
        ckpts[branch] = str(out / "latest.pt")
    return ckpts


def _eval_stages(st: Stages, p: Any, root: Path, ckpts: dict[str, str], laps_dir: str | None, workers: int,
                 progress: bool) -> tuple[int, int]:
    """The expert's and every controller's evaluation (with the offline errors); the preset's camera
    (w, h), which a controller flies unless it was trained on another it must see
    (:func:`bulletrace.control.controller.trained_camera`: a GateNet's, a tracks run's).
    """
    from dataclasses import replace


    w, h = p.eval_size
    ecfg = EvalConfig(laps=p.eval_laps, laps_dir=laps_dir, repetitions=p.eval_reps, width=w, height=h)
    for name, ckpt in [("expert", "expert")] + list(ckpts.items()):
        cw, ch, chz = trained_camera(ckpt, w, h, ecfg.camera_hz)
        cfg = replace(ecfg, width=cw, height=ch, camera_hz=chz)
        st.run(f"eval_{name}", {"checkpoint": ckpt, "config": to_mapping(cfg)},
               functools.partial(_evaluation, ckpt, cfg, root / f"eval_{name}", workers, progress),
               lambda r: ", ".join(f"{k} {100 * v:.0f} %" for k, v in r.items()) if isinstance(r, dict) else "")
    return w, h


def _evaluation(ckpt: str, ecfg: Any, out: Path, workers: int, progress: bool) -> dict[str, float]:
    """Evaluate ``ckpt`` (and, for a controller, its offline errors) into ``out``; success rate per split."""
    s = evaluate(ckpt, ecfg, out, workers=workers, video_flights=1, progress=progress)
    if ckpt != "expert":
        write_text_atomic(out / "offline.json", json.dumps(offline_errors(ckpt, ecfg, workers, progress), indent=1))
    return {split: s[split]["success_rate"] for split in ("train", "test") if split in s}
