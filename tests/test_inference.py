"""Where frozen networks run (bulletrace.vision.inference): ONNX Runtime gives PyTorch's outputs."""

import sys

import numpy as np
import pytest
import torch


def _encoders(tmp_path, monkeypatch):
    from bulletrace.vision.attention.encoder import AttentionEncoder
    from bulletrace.vision.attention.net import AttentionNet, AttentionNetConfig

    monkeypatch.setenv("BULLETRACE_CACHE", str(tmp_path))
    torch.manual_seed(0)
    net = AttentionNet(AttentionNetConfig(input_size=(60, 80))).eval()
    return AttentionEncoder(net, runtime="torch"), AttentionEncoder(net, runtime="onnxruntime")


def test_onnxruntime_gives_the_encoder_features_of_pytorch(tmp_path, monkeypatch):
    """The 475 attention features of frames of two batch sizes agree within 1e-4 (float rounding;
    the features are of order 1), and the exported model is cached by its weights' hash."""
    pytest.importorskip("onnxruntime", reason="the onnx extra (part of .[dev])")
    eager, ort = _encoders(tmp_path, monkeypatch)
    assert ort.runtime == "onnxruntime" and eager.runtime == "torch"
    frames = np.random.default_rng(0).integers(0, 255, (3, 120, 160, 3), dtype=np.uint8)
    for batch in (frames[:1], frames):
        a, b = eager(batch), ort(batch)
        assert a.shape == b.shape == (len(batch), 475)
        assert np.abs(a).max() > 0.05, "features of a real size"
        np.testing.assert_allclose(b, a, atol=1e-4, rtol=1e-4)
    cached = sorted((tmp_path / "onnx").glob("*.onnx"))
    assert len(cached) == 2, "one model per input shape"
    again = _encoders(tmp_path, monkeypatch)[1]
    np.testing.assert_allclose(again(frames[:1]), eager(frames[:1]), atol=1e-4, rtol=1e-4)
    assert sorted((tmp_path / "onnx").glob("*.onnx")) == cached, "the cached export is reused"


def test_a_missing_runtime_falls_back_with_one_line(tmp_path, monkeypatch, capsys):
    from bulletrace.vision import inference

    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    monkeypatch.setattr(inference, "_WARNED", set())
    assert inference.resolve_runtime("auto") == "torch" and capsys.readouterr().err == ""
    assert inference.resolve_runtime("onnxruntime") == "torch"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'bulletrace[onnx]'" in err[0]
    eager, fallback = _encoders(tmp_path, monkeypatch)
    assert fallback.runtime == "torch"
    with pytest.raises(ValueError, match="inference runtime 'tensorrt'"):
        inference.resolve_runtime("tensorrt")


def test_a_damaged_cached_export_is_said_and_made_again(tmp_path, monkeypatch, capsys):
    """A cached ONNX file whose bytes no longer match its checksum is named in one line, exported
    again, and the features are PyTorch's again."""
    pytest.importorskip("onnxruntime", reason="the onnx extra (part of .[dev])")
    eager, ort = _encoders(tmp_path, monkeypatch)
    frames = np.random.default_rng(1).integers(0, 255, (1, 120, 160, 3), dtype=np.uint8)
    ort(frames)
    (cached,) = (tmp_path / "onnx").glob("*.onnx")
    raw = bytearray(cached.read_bytes())
    raw[len(raw) // 2] ^= 0xFF  # one flipped byte inside the weights
    cached.write_bytes(bytes(raw))
    capsys.readouterr()
    again = _encoders(tmp_path, monkeypatch)[1]
    np.testing.assert_allclose(again(frames), eager(frames), atol=1e-4, rtol=1e-4)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and cached.name in err[0] and "checksum" in err[0]



def test_the_8_bit_encoder_gives_the_features_within_a_few_per_cent(tmp_path, monkeypatch):
    """The shipped attention network's encoder quantised to 8 bits (calibrated on training-lap
    frames): on test-lap frames its 475 features are within 5 % (relative L2; ~1 % measured) of
    float32's, and the quantised model is cached."""
    pytest.importorskip("onnxruntime", reason="the onnx extra (part of .[dev])")
    from bulletrace.study.model_cards import MODELS_DIR
    from bulletrace.vision.attention.encoder import AttentionEncoder, calibration_frames
    from bulletrace.vision.attention.net import model_from_checkpoint

    monkeypatch.setenv("BULLETRACE_CACHE", str(tmp_path))
    net = model_from_checkpoint(MODELS_DIR / "attention_net.pt")
    eager, int8 = AttentionEncoder(net, runtime="torch"), AttentionEncoder(net, runtime="onnxruntime-int8")
    assert int8.runtime == "onnxruntime-int8"
    frames = calibration_frames(4, laps=("test_00",))
    a, b = eager(frames[:1]), int8(frames[:1])
    rel = [np.linalg.norm(int8(f[None]) - eager(f[None])) / np.linalg.norm(eager(f[None])) for f in frames]
    assert a.shape == b.shape == (1, 475) and max(rel) < 0.05, rel
    assert len(list((tmp_path / "onnx").glob("*.int8.onnx"))) == 1


@pytest.mark.parametrize("branch", ["none", "tracks", "attention", "image"])
def test_the_controller_network_flies_the_same_commands_in_onnxruntime(branch, tmp_path, monkeypatch):
    """A DDA controller's commands over 12 ticks (its history filling up, then sliding) agree with
    PyTorch's within 1e-4 (commands of order 1-10), and a training step's in-place change of the
    weights is exported again at the next flight's start."""
    pytest.importorskip("onnxruntime", reason="the onnx extra (part of .[dev])")
    from bulletrace.control.controller import DDAController
    from bulletrace.control.dda import DDAConfig, DDANet
    from bulletrace.sim.track import load_track
    from bulletrace.trajectory import lap_dir, load_lap
    from bulletrace.types import Observation

    monkeypatch.setenv("BULLETRACE_CACHE", str(tmp_path))
    torch.manual_seed(1)
    net = DDANet(DDAConfig(branch=branch, image_size=(30, 40)))
    ref = load_lap(lap_dir("flat") / "train_00.csv", load_track("flat"))
    rng = np.random.default_rng(0)
    eager, ort = DDAController(net, runtime="torch"), DDAController(net, runtime="onnxruntime")
    assert (eager.runtime, ort.runtime) == ("torch", "onnxruntime")

    def fly(ctrl):
        ctrl.reset()
        out = []
        for k in range(12):
            t = ref.t0 + 0.04 * k
            s = ref.sample(np.array([t]))
            state = np.concatenate([s.p[0], s.q[0], s.v[0], s.omega[0]]) + rng_state[k]
            fe = None if branch == "none" else {branch: visual_in[k]}
            out.append(ctrl.act(Observation(t, state, ref, None, t, True, fe)))
        return np.array(out)

    rng_state = rng.normal(0, 0.05, (12, 13))
    shape = {"tracks": (40, 5), "attention": (475,), "image": (30, 40, 3), "none": (1,)}[branch]
    visual_in = (rng.integers(0, 255, (12, *shape), dtype=np.uint8) if branch == "image"
                 else rng.normal(0, 1, (12, *shape)).astype(np.float32))
    a, b = fly(eager), fly(ort)
    assert np.abs(a).max() > 0.1, "commands of a real size"
    np.testing.assert_allclose(b, a, atol=1e-4, rtol=1e-4)
    with torch.no_grad():  # a training step's in-place update
        net.head[-1].bias.add_(1.0)
    a2, b2 = fly(eager), fly(ort)
    assert np.abs(a2 - a).max() > 0.1, "the change moves the commands"
    np.testing.assert_allclose(b2, a2, atol=1e-4, rtol=1e-4)
