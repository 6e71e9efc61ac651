"""The study's stage bookkeeping and its report from stored results (no flying)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bulletrace.dataset import write_episode
from bulletrace.study.pipeline import Stages
from bulletrace.study.report import write_report
from bulletrace.study.results import offline_tables, success_table
from bulletrace.types import Episode


def test_stage_runs_once_per_settings_and_refuses_others(tmp_path):
    calls = []
    st = Stages(tmp_path, echo=lambda s: None)
    assert st.run("a", {"x": 1}, lambda: calls.append(1) or 7, lambda r: f"value {r}") == 7
    again = Stages(tmp_path, echo=lambda s: None)
    assert again.run("a", {"x": 1}, lambda: calls.append(2) or 8) == 7  # skipped: the stored result
    assert calls == [1] and again.summary[0]["skipped"] and again.summary[0]["key"] == "value 7"
    with pytest.raises(ValueError, match=r"stage 'a' was run with other settings \(x: 1 -> 2\)"):
        again.run("a", {"x": 2}, lambda: 9)
    # A stage that failed midway left no record: it runs again.
    with pytest.raises(RuntimeError):
        again.run("b", {}, lambda: (_ for _ in ()).throw(RuntimeError("killed")))
    assert again.run("b", {}, lambda: 3) == 3


def _fake_eval(root, name, outcomes, offline=None):
    """An evaluation folder as bulletrace fly leaves it: results.json and episode files."""
    from bulletrace.evaluation.protocol import summarise

    d = root / f"eval_{name}"
    (d / "flights").mkdir(parents=True)
    rows = []
    for i, (split, gates) in enumerate(outcomes):
        name_i = f"{split}_{i:02d}_r00"
        lap = f"{split}_{i:02d}"
        rows.append({"episode": name_i, "lap": lap, "split": split, "gates": gates, "success": gates == 10,
                     "collision": None if gates == 10 else "gate", "lap_time": 11.5 if gates == 10 else None})
        n = 20
        t = np.arange(n) * 0.04
        state = np.zeros((n, 13))
        state[:, 0] = np.linspace(-5, 5, n)
        state[:, 2] = 2.0
        state[:, 3] = 1.0
        write_episode(d / "flights" / f"{name_i}.h5", Episode(
            t=t, state=state, reference=state.copy(), command=np.zeros((n, 4)), expert_command=np.zeros((n, 4)),
            policy_command=np.zeros((n, 4)), expert_acting=np.zeros(n, bool), frame_t=np.zeros(0), frames=None,
            events={"gate_times": [0.1] * gates, "collision": None}))
    (d / "results.json").write_text(json.dumps({"summary": summarise(rows, 10), "flights": rows}))
    if offline:
        (d / "offline.json").write_text(json.dumps(offline))
    return d


def test_report_from_stored_results(tmp_path):
    # Attention: 3 of 4 training flights and 1 of 2 test flights succeed.
    _fake_eval(tmp_path, "attention", [("train", 10), ("train", 10), ("train", 10), ("train", 4), ("test", 10),
                                       ("test", 7)],
               {s: {"ticks": 100, "mse": dict.fromkeys(("throttle", "roll_rate", "pitch_rate", "yaw_rate"), 0.5),
                    "l1": dict.fromkeys(("throttle", "roll_rate", "pitch_rate", "yaw_rate"), 0.25)}
                for s in ("train", "test")})
    _fake_eval(tmp_path, "expert", [("train", 10), ("test", 10)])
    report = write_report(tmp_path, ["attention"])
    md = report.read_text()
    # 3/4 = 75 %, Wilson 95 % [30, 95] %; the paper's 88 % (159/180) beside it.
    assert "| Attention prediction | train | 3/4 = 75 % | [30, 95] % | 8.50 | 88 % (159/180) |" in md
    assert "| Attention prediction | test | 1/2 = 50 % | [9, 91] % | 8.50 | 72 % (130/180) |" in md
    assert "| MPC expert | train | 1/1 = 100 %" in md
    assert "0.50 / 0.45" in md and "0.25 / 0.54" in md  # Table 2 throttle MSE and L1, ours / paper
    assert "Deviations from the paper" in md
    js = json.loads((tmp_path / "report.json").read_text())
    assert js["success"]["attention"]["train"]["successes"] == 3
    for f in ("success.png", "success_heatmap.png", "gates_passed.png", "top_down_attention_success.png",
              "top_down_attention_failure.png"):
        assert (tmp_path / "report" / f).stat().st_size > 5000, f
    # The tables alone, from the same files.
    assert "3/4" in success_table({"attention": tmp_path / "eval_attention"})
    assert "Table 3" in offline_tables({"attention": tmp_path / "eval_attention"})


def test_report_from_paths_alone_without_episode_files(tmp_path):
    """A committed study keeps paths.npz, not the episode files: the flight plots still come out."""
    import shutil

    from bulletrace.dataset import EpisodeDataset
    from bulletrace.evaluation.protocol import load_paths, write_paths

    _fake_eval(tmp_path, "attention", [("train", 10), ("test", 4)])
    _fake_eval(tmp_path, "expert", [("train", 10)])
    for n in ("attention", "expert"):
        d = tmp_path / f"eval_{n}"
        names = [r["episode"] for r in json.loads((d / "results.json").read_text())["flights"]]
        write_paths(d / "paths.npz", EpisodeDataset(d / "flights"), names)
        shutil.rmtree(d / "flights")
    paths = load_paths(tmp_path / "eval_attention" / "paths.npz")
    p = paths["train_00_r00"]
    # 20 rows at 25 Hz kept every 2nd (~10 Hz) plus the last: t 0, 0.08, ... 0.72 and 0.76; x from -5 to 5.
    np.testing.assert_allclose(p[:, 0], np.r_[np.arange(10) * 0.08, 0.76], atol=1e-6)
    assert p[0, 1] == pytest.approx(-5.0) and p[-1, 1] == pytest.approx(5.0) and np.all(p[:, 3] == 2.0)
    write_report(tmp_path, ["attention"])
    for f in ("top_down_attention_success.png", "top_down_attention_failure.png", "top_down_expert_success.png"):
        assert (tmp_path / "report" / f).stat().st_size > 5000, f


def test_readme_results_are_the_committed_study():
    """The README's closed-loop table is docs/study's, row for row, and the study's report.json holds
    the same counts (bulletrace report rebuilds both from docs/study's stored results)."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    study = root / "docs" / "study"
    names = ["expert", "attention", "tracks", "image", "none", "attention_takeover", "attention_map", "oracle"]
    table = success_table({n: study / f"eval_{n}" for n in names})
    readme = (root / "README.md").read_text()
    for row in table.splitlines():
        assert row in readme, row
    js = json.loads((study / "report.json").read_text())
    for n in names:
        for split in ("train", "test"):
            rows = [r for r in json.loads((study / f"eval_{n}" / "results.json").read_text())["flights"]
                    if r["split"] == split]
            assert js["success"][n][split]["successes"] == sum(r["success"] for r in rows)
            assert js["success"][n][split]["flights"] == len(rows) == 54


def test_table1_of_a_checkpoint_without_a_mean_map_takes_it_from_the_training_laps(tmp_path):
    """``reproduce --from models/``: the shipped attention network is stored without its mean training map."""
    from pathlib import Path

    import torch
    from test_attention_net import make_attention_episode

    from bulletrace.study.pipeline import _table1
    from bulletrace.vision.attention.net import load_checkpoint

    shipped = Path(__file__).resolve().parent.parent / "models" / "attention_net.pt"
    assert load_checkpoint(shipped).get("mean_map") is None
    data = tmp_path / "data"
    for k, (split, lap) in enumerate([("train", "a"), ("train", "b"), ("test", "t")]):
        make_attention_episode(data / f"{lap}.h5", split, lap, n_frames=6, seed=k)
    res = _table1(shipped, data, tmp_path / "att", 1, False)
    assert res["model"]["n"] == 6 and np.isfinite(res["mean_baseline"]["kl"])
    assert np.isfinite(res["mean_baseline"]["cc"])  # the training laps' mean map, not a uniform one
    assert (tmp_path / "att" / "table1.md").exists() and (tmp_path / "att" / "examples.png").exists()
    # A stored mean map is the baseline: a uniform one has no correlation with anything (NaN CC).
    ckpt = load_checkpoint(shipped)
    h, w = ckpt["model_config"]["input_size"]
    torch.save({**ckpt, "mean_map": torch.full((h, w), 1.0 / (h * w))}, tmp_path / "with_mean.pt")
    res = _table1(tmp_path / "with_mean.pt", data, tmp_path / "att2", 1, False)
    assert np.isnan(res["mean_baseline"]["cc"])


def test_the_study_evaluates_a_tracks_controller_on_the_camera_of_its_run(tmp_path, monkeypatch):
    """The evaluation stage flies each controller on trained_camera's camera and records it in the
    stage's settings: a tracks controller trained at 200×150 and 20 Hz on that, an image one (and
    the expert) on the preset's 400×300 at 15 Hz."""
    import torch

    import bulletrace.study.pipeline as pipeline
    from bulletrace.control.controller import controller_checkpoint, save_controller
    from bulletrace.control.dda import DDAConfig, DDANet

    run = {"config": {"width": 200, "height": 150, "camera_hz": 20.0}}
    ckpts = {}
    for branch in ("tracks", "image"):
        torch.manual_seed(0)
        ckpts[branch] = str(save_controller(tmp_path / f"{branch}.pt",
                                            controller_checkpoint(DDANet(DDAConfig(branch=branch)), info=run)))
    flown = {}

    def fake(ckpt, cfg, out, workers, progress):
        flown[ckpt] = (cfg.width, cfg.height, cfg.camera_hz)
        return {"train": 0.0}

    monkeypatch.setattr(pipeline, "_evaluation", fake)
    st = Stages(tmp_path / "study", echo=lambda s: None)
    assert pipeline._eval_stages(st, pipeline.PRESETS["cpu"], tmp_path, ckpts, None, 1, False) == (400, 300)
    assert flown == {"expert": (400, 300, 15.0), ckpts["tracks"]: (200, 150, 20.0), ckpts["image"]: (400, 300, 15.0)}
    rec = json.loads((tmp_path / "study" / "stages" / "eval_tracks.json").read_text())
    assert (rec["settings"]["config"]["width"], rec["settings"]["config"]["camera_hz"]) == (200, 20.0)
