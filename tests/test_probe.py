"""The position probe: its fit reads a known relation and not noise; the frames it renders."""

import numpy as np
import pytest

from bulletrace.evaluation.probe import ProbeConfig, fit_r2, probe_frames


def test_fit_reads_a_known_relation_and_not_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(1500, 6)).astype(np.float32)
    y = np.column_stack([x[:, 0] - 0.5 * x[:, 1], np.tanh(x[:, 2]), rng.normal(size=1500)]).astype(np.float32)
    test, train = fit_r2(x[:1000], y[:1000], x[1000:], y[1000:], epochs=60)
    assert test[0] > 0.95 and test[1] > 0.9  # the linear and the smooth nonlinear target
    assert test[2] < 0.05  # pure noise: nothing to read, whatever the fit did on its own samples
    assert train[0] > 0.95


def test_probe_frames_offsets_in_the_body_frame(tmp_path):
    cfg = ProbeConfig(frames_per_lap=3, laps_per_split=1, width=80, height=60, offset_m=0.5)
    data = probe_frames("models/attention_net.pt", cfg, progress=False)
    for split in ("train", "test"):
        d = data[split]
        assert d["encoder"].shape == (3, 475) and d["map"].shape == (3, 479) and d["context"].shape == (3, 12)
        # A body-frame offset of a world offset within ±0.5 m per axis: norm at most 0.5·√3.
        assert np.all(np.linalg.norm(d["offset"], axis=1) <= 0.5 * np.sqrt(3) + 1e-6)
        r = d["context"][:, :9].reshape(-1, 3, 3)
        np.testing.assert_allclose(r @ r.transpose(0, 2, 1), np.broadcast_to(np.eye(3), r.shape), atol=1e-5)
        np.testing.assert_allclose(d["map"][:, :475].mean(axis=1), 1.0, rtol=1e-4)
    assert not np.allclose(data["train"]["offset"], data["test"]["offset"])


@pytest.mark.parametrize("bad", ["--frames-per-lap 0", "--offset -1"])
def test_probe_tool_bad_arguments(bad):
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    res = subprocess.run([sys.executable, "-m", "bulletrace", "probe-features", *bad.split()],
                         capture_output=True, text=True, cwd=root)
    assert res.returncode == 2 and "expected" in res.stderr and "Traceback" not in res.stderr


@pytest.mark.integration
def test_frames_of_named_laps_join_the_training_frames():
    """probe_frames(laps=...) renders the laps named; add_frames appends them key by key, and
    refuses frames made with other features."""
    from bulletrace.evaluation.probe import ProbeConfig, add_frames, probe_frames

    cfg = ProbeConfig(frames_per_lap=3, width=32, height=24, gate_hw=(12, 16))
    data = probe_frames(None, cfg, "flat", progress=False, laps={"train": ["train_00"], "test": ["test_00"]})
    assert len(data["train"]["gate"]) == 3 and data["train"]["pixels"].shape == (3, 12, 16, 3)
    more = probe_frames(None, cfg, "flat", progress=False, laps={"train": ["train_01", "train_02"]})
    assert set(more) == {"train"}
    add_frames(data, more["train"])
    assert len(data["train"]["gate"]) == 9 and len(data["train"]["visible"]) == 9 and len(data["test"]["gate"]) == 3
    with pytest.raises(ValueError, match="differ"):
        add_frames(data, {k: v for k, v in more["train"].items() if k != "context"})


@pytest.mark.integration
def test_flight_frames_render_the_states_a_flight_visited(tmp_path):
    """flight_frames: one frame per kept state of the training-lap flights, its gate target the
    next gate (by the flight's own gate times) in that state's body frame; no flights: one line."""
    from bulletrace.control.privileged import gate_centre_body
    from bulletrace.dataset import EpisodeDataset, read_episode
    from bulletrace.evaluation.probe import flight_frames
    from bulletrace.evaluation.protocol import EvalConfig, evaluate
    from bulletrace.sim.track import load_track

    evaluate("expert", EvalConfig(laps=["train_02"], repetitions=1, seed=3), tmp_path / "ev", progress=False)
    cfg = ProbeConfig(width=32, height=24, gate_hw=(12, 16))
    got = flight_frames([str(tmp_path / "ev")], cfg, every=40, progress=False)
    ds = EpisodeDataset(tmp_path / "ev" / "flights")
    ep, _ = read_episode(ds.path(next(iter(ds.index))), frames=False)
    n = len(range(0, len(ep.t), 40))
    assert got["pixels"].shape == (n, 12, 16, 3) and got["gate"].shape == (n, 3) and got["visible"].dtype == bool
    first = gate_centre_body(load_track("flat"), np.array([0]), ep.state[:1, :3], ep.state[:1, 3:7])[0]
    np.testing.assert_allclose(got["gate"][0], first, atol=1e-4)  # before gate 0: the next gate is gate 0
    with pytest.raises(ValueError, match="no test flights"):
        flight_frames([str(tmp_path / "ev")], cfg, split="test", progress=False)
    # A folder says which track it flew (config.json): its states are measured against that track's gates.
    import json
    import shutil

    shutil.copytree(tmp_path / "ev", tmp_path / "ev_tight")
    config = json.loads((tmp_path / "ev_tight" / "config.json").read_text())
    config["config"]["track"] = "tight"
    (tmp_path / "ev_tight" / "config.json").write_text(json.dumps(config))
    import warnings

    with warnings.catch_warnings():  # flat's states lie outside the tight track's room: a warning, not the test
        warnings.simplefilter("ignore", RuntimeWarning)
        both = flight_frames([str(tmp_path / "ev"), str(tmp_path / "ev_tight")], cfg, every=40, progress=False)
    tight = gate_centre_body(load_track("tight"), np.array([0]), ep.state[:1, :3], ep.state[:1, 3:7])[0]
    assert len(both["gate"]) == 2 * n and np.linalg.norm(tight - first) > 0.5
    np.testing.assert_allclose(both["gate"][0], first, atol=1e-4)
    np.testing.assert_allclose(both["gate"][n], tight, atol=1e-4)


def test_scoring_a_gate_net_reports_its_errors_on_fresh_frames(tmp_path):
    """score_gate_net renders the test laps at the asked size, resizes the frames to the GateNet's
    own input and scores its measurements against the next gate's true centre: the same figures as
    measuring those frames by hand (a randomly initialised GateNet, so the pixels matter)."""
    import torch

    from bulletrace.evaluation.probe import score_gate_net
    from bulletrace.sim.camera_model import CameraModel
    from bulletrace.vision.gate_net import GateNet, gate_errors, save_gate_net

    torch.manual_seed(0)
    net = GateNet((30, 40)).eval()
    path = save_gate_net(tmp_path / "g.pt", net)
    cfg = ProbeConfig(frames_per_lap=6, laps_per_split=2, width=96, height=72, seed=1)
    res = score_gate_net(path, cfg, progress=False)
    assert res["config"]["gate_hw"] == (30, 40) and res["all"]["n"] == 12
    data = probe_frames(None, ProbeConfig(**{**cfg.__dict__, "gate_hw": (30, 40)}), progress=False,
                        laps={"test": ["test_00", "test_01"]})["test"]
    assert data["pixels"].shape == (12, 30, 40, 3)
    cam = CameraModel()
    body = net.measure(data["pixels"]) @ cam.R_body_cam.T + cam.mount
    expected = gate_errors(body, data["gate"])
    for k in ("range_rms", "bearing_median_deg"):
        assert res["all"][k] == pytest.approx(expected[k], rel=1e-5)
    assert expected["bearing_median_deg"] > 1.0, "an untrained GateNet is wrong: the figures are not trivially 0"
