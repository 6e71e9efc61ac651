"""The shipped models in models/: each loads from its file alone, with its card, within the size budget."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from bulletrace.control.controller import load_controller
from bulletrace.sim.camera import CameraConfig, CameraModel
from bulletrace.study.model_cards import shipped
from bulletrace.vision.attention.encoder import AttentionEncoder

MODELS = Path(__file__).resolve().parent.parent / "models"
EXPECTED = {"attention_net", "attention", "tracks", "image", "none", "oracle", "oracle_mixed", "ladder_line_gate10",
            "ladder_line_gatemap10", "ladder_line_gate10_mixed", "vision_gatemap", "vision_gatemap_mixed"}


def test_the_shipped_set_is_complete_and_small():
    found = shipped(MODELS)
    assert set(found) == EXPECTED, sorted(found)
    total = sum(p.stat().st_size for p in found.values())
    assert total <= 30 * 2**20, f"{total / 2**20:.1f} MB"
    cards = (MODELS / "README.md").read_text()
    for name in EXPECTED:
        assert f"## {name}.pt" in cards


@pytest.mark.parametrize("branch", ["attention", "tracks", "image", "none"])
def test_each_controller_loads_and_commands(branch):
    K = CameraModel(CameraConfig(width=400, height=300)).K
    ctrl = load_controller(MODELS / f"{branch}.pt", camera_K=K)
    assert ctrl.config.branch == branch and ctrl.rate_hz == 25.0
    assert (ctrl.front_end is None) == (branch == "none")
    H = ctrl.config.history
    vis = {"tracks": torch.zeros(1, H, 40, 5), "attention": torch.zeros(1, H, 475),
           "image": torch.zeros(1, H, *ctrl.config.image_size, 3, dtype=torch.uint8), "none": None}[branch]
    hover = np.zeros(30, np.float32)
    hover[[0, 4, 8, 15, 19, 23]] = 1.0  # identity rotations, zero velocity and rates
    with torch.no_grad():
        cmd = ctrl.net.command(torch.from_numpy(np.tile(hover, (1, H, 1))), vis)[0].numpy()
    assert np.isfinite(cmd).all() and 0.0 <= cmd[0] <= 21.7 and np.abs(cmd[1:]).max() <= 6.0


def test_attention_network_gives_475_features():
    enc = AttentionEncoder.from_checkpoint(MODELS / "attention_net.pt")
    frames = np.random.default_rng(0).integers(0, 255, (2, 300, 400, 3), dtype=np.uint8)
    f = enc(frames)
    assert f.shape == (2, 475) and np.isfinite(f).all() and f.std() > 0


def test_the_oracle_flies_a_test_lap_through_all_gates(tmp_path):
    """The shipped oracle (blind + position error) in closed loop on a held-out lap: the DDA network,
    DAgger's training and the evaluation protocol work end to end when position is known. (The
    attention controller does not fly the lap yet: see docs/study, README "Results".)"""
    from bulletrace.evaluation.protocol import EvalConfig, evaluate

    ctrl = load_controller(MODELS / "oracle.pt")
    assert ctrl.config.branch == "none" and ctrl.config.position_input and ctrl.front_end is None
    cfg = EvalConfig(laps=["test_05"], repetitions=1, perturb_pos=0.2, perturb_vel=0.5, seed=0)
    s = evaluate(str(MODELS / "oracle.pt"), cfg, tmp_path / "eval", progress=False)
    assert s["test"]["successes"] == 1 and s["test"]["gates_mean"] == 10
    # Its lap time is the reference's within 0.3 s (11.05-14.91 s on the test laps).
    from bulletrace.sim.track import load_track
    from bulletrace.trajectory import lap_dir, load_lap

    ref = load_lap(lap_dir("flat") / "test_05.csv", load_track("flat"))
    assert abs(s["test"]["lap_time_median"] - ref.lap_time) < 0.3


def test_the_mixed_track_oracle_flies_an_unseen_random_track(tmp_path):
    """oracle_mixed.pt (trained on the flat laps and random tracks from seed 10000) on the unseen
    random track of seed 7, under the evaluation protocol. (oracle.pt, trained on the flat track
    alone, passed 2 of its 10 gates in the generalisation study.)"""
    from bulletrace.evaluation.generalisation import fly_random_tracks

    s = fly_random_tracks(tmp_path, n=1, seed=7, checkpoint=str(MODELS / "oracle_mixed.pt"), progress=False)
    assert s["generated"] == 1 and s["successes"] == 1 and s["gates_fraction"] == 1.0


def test_the_mixed_track_rung_flies_an_unseen_random_track(tmp_path):
    """ladder_line_gate10_mixed.pt (the gate10 rung trained on the flat laps and random tracks from
    seed 10000; simulated gate input, no position) on the unseen random track of seed 7. (The rung
    trained on the flat track alone passed none of 20 unseen tracks.)"""
    from bulletrace.evaluation.generalisation import fly_random_tracks

    s = fly_random_tracks(tmp_path, n=1, seed=7, checkpoint=str(MODELS / "ladder_line_gate10_mixed.pt"),
                          progress=False)
    assert s["generated"] == 1 and s["successes"] == 1 and s["gates_fraction"] == 1.0


@pytest.mark.parametrize("rung", ["gate10", "gatemap10"])
def test_the_ladder_rung_flies_a_test_lap(tmp_path, rung):
    """The shipped ladder rungs (the line teacher's lesson learnt from the next gate's noisy centre
    alone, every step or through the map localiser, no position) fly a held-out lap in closed loop:
    10/10 gates here, 9 asked for."""
    from bulletrace.evaluation.protocol import EvalConfig, evaluate

    ctrl = load_controller(MODELS / f"ladder_line_{rung}.pt")
    assert ctrl.config.branch == "none" and ctrl.config.privileged == rung and not ctrl.config.position_input
    summary = evaluate(str(MODELS / f"ladder_line_{rung}.pt"), EvalConfig(laps=["test_03"], repetitions=1, seed=11),
                       tmp_path / "eval", workers=1, progress=False)
    assert summary["test"]["gates_mean"] >= 9


@pytest.mark.integration
def test_the_vision_controller_flies_a_held_out_lap_from_its_camera(tmp_path):
    """vision_gatemap.pt (GateNet + the map localiser + the gate10 rung's network: camera, attitude,
    velocity, no position) flies a held-out lap on its camera: 10/10 gates here, 9 asked for."""
    from bulletrace.evaluation.protocol import EvalConfig, evaluate
    from bulletrace.vision.frontend import GateFrontEnd

    ctrl = load_controller(MODELS / "vision_gatemap.pt")
    assert isinstance(ctrl.front_end, GateFrontEnd) and ctrl.config.privileged == "gatemap10"
    assert not ctrl.config.position_input
    cfg = EvalConfig(laps=["test_00"], repetitions=1, seed=11, width=160, height=120, camera_hz=25.0)
    summary = evaluate(str(MODELS / "vision_gatemap.pt"), cfg, tmp_path / "eval", workers=1, progress=False)
    assert summary["test"]["gates_mean"] >= 9


@pytest.mark.integration
def test_the_mixed_vision_controller_flies_an_unseen_track_from_its_camera(tmp_path):
    """vision_gatemap_mixed.pt (GateNet trained on a mix of tracks + the map localiser + the mixed
    rung's network; camera, attitude, velocity, no position) on the unseen random track of seed 7,
    with the camera its checkpoint names (160×120 at 25 Hz)."""
    from bulletrace.control.controller import trained_camera
    from bulletrace.evaluation.generalisation import fly_random_tracks

    ckpt = str(MODELS / "vision_gatemap_mixed.pt")
    w, h, hz = trained_camera(ckpt, 400, 300, 15.0)
    assert (w, h, hz) == (160, 120, 25.0)
    s = fly_random_tracks(tmp_path, n=1, seed=7, checkpoint=ckpt, progress=False, size=(w, h), camera_hz=hz)
    assert s["generated"] == 1 and s["gates_fraction"] >= 0.9

