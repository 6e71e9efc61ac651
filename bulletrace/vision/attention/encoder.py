"""The attention network as the controllers' front end: frozen, fused for inference.

:class:`AttentionEncoder` turns frames into the attention branch's features, either the
paper's (the encoder's layer-2 channel mean at 19×25, 475) or ours (the predicted map pooled to
19×25 and its soft-argmax, 479); see :data:`ATTENTION_FEATURES`.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.track import load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import lap_dir, load_laps
from bulletrace.vision.attention.net import AttentionNet, AttentionNetConfig, ResNet18Trunk, model_from_checkpoint


def fuse_trunk_for_inference(trunk: ResNet18Trunk) -> nn.Module:
    """Copy of an (eval-mode) encoder with every BatchNorm folded into the conv before it.

    Same outputs up to float rounding (~1e-5), about 20% faster on a CPU.
    """
    f = copy.deepcopy(trunk).eval()
    f.conv1, f.bn1 = fuse_conv_bn_eval(f.conv1, f.bn1), nn.Identity()
    for layer in (f.layer1, f.layer2):
        for b in layer:
            b.conv1, b.bn1 = fuse_conv_bn_eval(b.conv1, b.bn1), nn.Identity()
            b.conv2, b.bn2 = fuse_conv_bn_eval(b.conv2, b.bn2), nn.Identity()
            if b.downsample is not None:
                b.downsample = fuse_conv_bn_eval(b.downsample[0], b.downsample[1])
    return f


ATTENTION_FEATURES = ("encoder", "map")
"""What the attention front end gives the controller: ``encoder`` (the paper's: the layer2
channel mean at 19×25) or ``map`` (ours: the predicted attention map pooled to 19×25, then its
spatial soft-argmax: centroid and spread, 4 more values; see :meth:`AttentionEncoder.__call__`)."""


def map_feature_dim(config: AttentionNetConfig) -> int:
    """Features per frame of the ``map`` mode: the pooled map plus 4 moments."""
    return int(np.prod(config.feature_size)) + 4


def pooled_map_features(maps: torch.Tensor, feature_size: tuple[int, int]) -> torch.Tensor:
    """(B, h·w + 4) from attention maps (B, 1, H, W) that each sum to 1.

    The map average-pooled to ``feature_size`` (h, w) and scaled to mean 1, then its
    centroid (x, y) and standard deviations (x, y) in image coordinates normalised to [-1, 1]
    (x right, y down): where the attention is, as a few numbers a small network can use.
    """
    h, w = int(feature_size[0]), int(feature_size[1])
    pooled = F.adaptive_avg_pool2d(maps, (h, w)).flatten(1)
    m = pooled / pooled.sum(dim=1, keepdim=True).clamp_min(1e-12)
    ys = torch.linspace(-1 + 1 / h, 1 - 1 / h, h, dtype=m.dtype, device=m.device)
    xs = torch.linspace(-1 + 1 / w, 1 - 1 / w, w, dtype=m.dtype, device=m.device)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    gx, gy = gx.reshape(1, -1), gy.reshape(1, -1)
    cx, cy = (m * gx).sum(1, keepdim=True), (m * gy).sum(1, keepdim=True)
    sx = ((m * (gx - cx) ** 2).sum(1, keepdim=True)).clamp_min(0).sqrt()
    sy = ((m * (gy - cy) ** 2).sum(1, keepdim=True)).clamp_min(0).sqrt()
    return torch.cat([m * (h * w), cx, cy, sx, sy], dim=1)


class _EncoderFeatures(nn.Module):
    """The trunk and the channel mean as one module (what ONNX Runtime runs)."""

    def __init__(self, trunk: nn.Module, model: AttentionNet):
        super().__init__()
        self.trunk, self.model = trunk, model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, h, w) preprocessed frames -> (B, 475) features."""
        return self.model.features_from_map(self.trunk(x))


def calibration_frames(n: int = 40, laps: tuple[str, ...] = ("train_00", "train_01")) -> np.ndarray:
    """(n, 300, 400, 3) uint8 FPV frames along the flat track's ``laps`` (evenly in time, from each
    lap's reference pose, the default camera): what the 8-bit encoder's activation ranges are
    calibrated on. Deterministic, so the quantised model's cache key is.
    """
    track = load_track("flat")
    out = []
    loaded = load_laps(lap_dir("flat"), laps, track)
    with World(track, WorldConfig(camera=CameraConfig())) as world:
        for i, name in enumerate(laps):
            lap = loaded[name]
            k = n // len(laps) + (i < n % len(laps))
            s = lap.sample(np.linspace(lap.t0, lap.t_end, k))
            out += [world.render_pose(p, q) for p, q in zip(s.p, s.q)]
    return np.stack(out)


class AttentionEncoder:
    """Controller front end: frames -> (B, D) attention features from a trained AttentionNet.

    Frames are resized to the checkpoint's input size and normalised as in training;
    the network runs in eval mode without gradients. ``features="encoder"`` (the paper's, D =
    475): only the encoder runs, with BatchNorm folded into the convolutions when ``fuse`` (the
    default), on a copy of the encoder made here: later changes to ``model``'s weights do not
    reach it. ``features="map"`` (D = 479): the decoder runs too, at half the input size (the
    map is pooled to 19×25 anyway), see :func:`pooled_map_features`.

    ``runtime`` (:mod:`bulletrace.vision.inference`): where the encoder's forward pass runs on a
    CPU, ``auto`` (ONNX Runtime when installed, else PyTorch), ``torch`` or ``onnxruntime``: the
    features agree within float rounding; ``onnxruntime-int8`` (opt-in): 8-bit, calibrated on
    :func:`calibration_frames`, features within a few per cent. The map features and other devices
    stay in PyTorch.
    """

    def __init__(self, model: AttentionNet, device: str | torch.device = "cpu", fuse: bool = True,
                 channels_last: bool = True, features: str = "encoder", runtime: str = "auto"):
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.inference import resolve_runtime

        if features not in ATTENTION_FEATURES:
            raise ValueError(f"attention features {features!r}: expected one of {', '.join(ATTENTION_FEATURES)}")
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.config = model.config
        self.features = features
        trunk = fuse_trunk_for_inference(self.model.encoder) if fuse else copy.deepcopy(self.model.encoder)
        # channels_last: oneDNN's 7x7 stem conv and max-pool are ~4x faster in it on a CPU.
        self._format = torch.channels_last if channels_last else torch.contiguous_format
        self._trunk = cast(Any, trunk).to(memory_format=self._format).eval()  # torch's stub lacks memory_format
        use_ort = features == "encoder" and self.device.type == "cpu"
        self.runtime = resolve_runtime(runtime) if use_ort else "torch"
        self._sessions: dict[tuple[int, ...], Any] = {}  # input shape -> ONNX Runtime forward (made on first use)

    @classmethod
    def from_checkpoint(cls, path: str | Path | dict[str, Any], device: str | torch.device = "cpu",
                        fuse: bool = True, channels_last: bool = True, features: str = "encoder",
                        runtime: str = "auto") -> AttentionEncoder:
        """Encoder from a trainer checkpoint (``best.pt`` / ``last.pt``); see :func:`model_from_checkpoint`.

        A file that is not a bulletrace attention checkpoint is a :class:`CheckpointError` (a
        ValueError) naming it; a bad model config a ConfigError.
        """
        return cls(model_from_checkpoint(path, device), device, fuse, channels_last, features, runtime)

    @property
    def input_size(self) -> tuple[int, int]:
        """(h, w) px the frames are resized to."""
        return int(self.config.input_size[0]), int(self.config.input_size[1])

    @property
    def feature_dim(self) -> int:
        """Values per frame: 475 (encoder) or 479 (map)."""
        return self.config.feature_dim if self.features == "encoder" else map_feature_dim(self.config)

    @torch.inference_mode()
    def __call__(self, frames: Any) -> np.ndarray:
        """(B, D) float32 features of uint8 RGB frames (B, H, W, 3) (numpy or torch) at any resolution."""
        x = self.model.preprocess(frames, self.device).contiguous(memory_format=self._format)
        if self.runtime.startswith("onnxruntime"):
            return self._ort_forward(x).numpy()
        z = self._trunk(x)
        if self.features == "encoder":
            return self.model.features_from_map(z).float().cpu().numpy()
        h, w = x.shape[-2:]
        logits = self.model.decode(z.contiguous(), (h // 2, w // 2))
        maps = torch.softmax(logits.flatten(1), dim=1).reshape(logits.shape)
        fh, fw = self.config.feature_size
        return pooled_map_features(maps, (int(fh), int(fw))).float().cpu().numpy()

    def _ort_forward(self, x: torch.Tensor) -> torch.Tensor:
        """The encoder features of preprocessed ``x`` in ONNX Runtime (one session per input shape)."""
        # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
        from bulletrace.vision.inference import OrtForward

        key = tuple(x.shape)
        if key not in self._sessions:
            calibration = None
            if self.runtime == "onnxruntime-int8":
                frames = self.model.preprocess(calibration_frames(), self.device).contiguous(memory_format=self._format)
                b = key[0]
                calibration = [frames[i:i + b].numpy() for i in range(0, len(frames) - b + 1, b)]
            self._sessions[key] = OrtForward(_EncoderFeatures(self._trunk, self.model), x.contiguous(),
                                             calibration=calibration)
        return self._sessions[key](x)

    @torch.inference_mode()
    def predict_maps(self, frames: Any) -> np.ndarray:
        """(B, H, W) float32 predicted attention maps (each summing to 1) at the network's input size."""
        x = self.model.preprocess(frames, self.device)
        return self.model(x)[:, 0].exp().float().cpu().numpy()
