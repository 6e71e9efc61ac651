"""Where frozen networks run (bulletrace.vision.inference): ONNX Runtime gives PyTorch's outputs."""

import sys

import numpy as np
import pytest
import torch


def _encoders(tmp_path, monkeypatch):
    from bulletrace.vision.attention_encoder import AttentionEncoder
    from bulletrace.vision.attention_net import AttentionNet, AttentionNetConfig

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
    from bulletrace.vision.attention_encoder import AttentionEncoder, calibration_frames
    from bulletrace.vision.attention_net import model_from_checkpoint

    monkeypatch.setenv("BULLETRACE_CACHE", str(tmp_path))
    net = model_from_checkpoint(MODELS_DIR / "attention_net.pt")
    eager, int8 = AttentionEncoder(net, runtime="torch"), AttentionEncoder(net, runtime="onnxruntime-int8")
    assert int8.runtime == "onnxruntime-int8"
    frames = calibration_frames(4, laps=("test_00",))
    a, b = eager(frames[:1]), int8(frames[:1])
    rel = [np.linalg.norm(int8(f[None]) - eager(f[None])) / np.linalg.norm(eager(f[None])) for f in frames]
    assert a.shape == b.shape == (1, 475) and max(rel) < 0.05, rel
    assert len(list((tmp_path / "onnx").glob("*.int8.onnx"))) == 1
