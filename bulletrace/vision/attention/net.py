"""Visual attention prediction network (Pfeiffer et al. 2022, Fig 2) and its controller encoder.

Encoder: ResNet-18 ``conv1, bn1, relu, maxpool, layer1, layer2`` (torchvision names,
so ImageNet weights load), 128 x ceil(H/8) x ceil(W/8) features (128 x 38 x 50 at
300 x 400). Decoder: bilinear upsampling to (H/4, W/4), conv3x3 128->64, ReLU,
conv3x3 64->64, ReLU; to (H/2, W/2), conv3x3 64->32, ReLU, conv3x3 32->32, ReLU;
to (H, W), conv3x3 32->1 -> logits; 2D log-softmax over all pixels. Sizes are
relative to the input, so any input size works.

Controller features (475 at the default 19 x 25): mean over the 128 channels of the
layer2 map, bilinear resize to 19 x 25, flattened row-major (v, then u).

Images: RGB. ``preprocess`` takes uint8 (B, H, W, 3) or float (B, 3, H, W) in
[0, 1], resizes to the network's input size (bilinear, antialiased) and
normalises with the config's mean / std.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from bulletrace import version
from bulletrace.config import ConfigError, from_mapping
from bulletrace.files import (
    CheckpointError,
    content_sha256,
    load_checkpoint_object,
    verify_checkpoint,
    write_bytes_atomic,
)
from bulletrace.vision.resnet import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    init_resnet_weights,
    load_torchvision_state_dict,
    make_layer,
)

CHECKPOINT_KIND = "attention_net"
CHECKPOINT_FORMAT = 1


@dataclass
class AttentionNetConfig:
    """Network settings that travel with every checkpoint.

    Attributes:
        input_size: (H, W) in pixels the network sees (the paper: 300 x 400).
        mean, std: per-channel RGB normalisation of [0, 1] images (ImageNet's by default).
        feature_size: (h, w) of the controller feature grid (19 x 25 -> 475 features).
    """

    input_size: tuple[int, int] = (300, 400)
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    feature_size: tuple[int, int] = (19, 25)

    def to_dict(self) -> dict[str, Any]:
        """The config as plain JSON types (stored in a checkpoint)."""
        return {k: list(v) for k, v in dataclasses.asdict(self).items()}

    @property
    def feature_dim(self) -> int:
        """Channels of the layer-2 feature map (the encoder features' length)."""
        return int(self.feature_size[0] * self.feature_size[1])


def _to_tensor_frames(frames: Any) -> torch.Tensor:
    """(B, 3, H, W) float32 in [0, 1] from uint8 (B, H, W, 3) / (H, W, 3) or float (B, 3, H, W)."""
    if isinstance(frames, np.ndarray):
        a = np.ascontiguousarray(frames)
        # Read-only frames (the rollout shares its images) are copied: torch would warn on them.
        x = torch.from_numpy(a if a.flags.writeable else a.copy())
    else:
        x = torch.as_tensor(frames)
    if x.dtype == torch.uint8:
        if x.ndim == 3:
            x = x[None]
        if x.ndim != 4 or x.shape[-1] != 3:
            raise ValueError(f"uint8 frames must be (B, H, W, 3) RGB, got shape {tuple(x.shape)}")
        return x.permute(0, 3, 1, 2).float().div_(255.0)
    if not torch.is_floating_point(x):
        raise ValueError(f"frames must be uint8 (B, H, W, 3) or float (B, 3, H, W), got dtype {x.dtype}")
    if x.ndim == 3:
        x = x[None]
    if x.ndim != 4 or x.shape[1] != 3:
        raise ValueError(f"float frames must be (B, 3, H, W) in [0, 1], got shape {tuple(x.shape)}")
    return x.float()


def resize_images(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize of (B, C, H, W) float images to ``size`` (H, W); antialiased when shrinking."""
    size = (int(size[0]), int(size[1]))
    if tuple(x.shape[-2:]) == size:
        return x
    shrink = x.shape[-2] > size[0] or x.shape[-1] > size[1]
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=shrink)


def resize_frames_uint8(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(N, H, W, 3) uint8 RGB frames resized to ``size`` (H, W) with :func:`resize_images`, as uint8."""
    frames = np.asarray(frames)
    if tuple(frames.shape[1:3]) == tuple(size):
        return frames
    x = resize_images(_to_tensor_frames(frames), size)
    return x.mul_(255.0).round_().clamp_(0, 255).to(torch.uint8).permute(0, 2, 3, 1).contiguous().numpy()


def normalise(x: torch.Tensor, mean: tuple[float, ...], std: tuple[float, ...]) -> torch.Tensor:
    """(B, 3, H, W) [0, 1] images -> (x - mean) / std per channel."""
    m = torch.as_tensor(mean, dtype=x.dtype, device=x.device).view(1, -1, 1, 1)
    s = torch.as_tensor(std, dtype=x.dtype, device=x.device).view(1, -1, 1, 1)
    return (x - m) / s


def preprocess(
    frames: Any,
    size: tuple[int, int] | None = None,
    mean: tuple[float, ...] = IMAGENET_MEAN,
    std: tuple[float, ...] = IMAGENET_STD,
    device: str | torch.device = "cpu",
) -> torch.Tensor:
    """Network input from frames.

    Args:
        frames: uint8 RGB (B, H, W, 3) or (H, W, 3) (numpy or torch), or float
            (B, 3, H, W) with values in [0, 1].
        size: (H, W) to resize to (bilinear, antialiased when shrinking); None keeps the size.
        mean: per-channel mean subtracted (RGB, of [0, 1] values).
        std: per-channel standard deviation divided by.
        device: where the result lives.

    Returns:
        (B, 3, H', W') float32 normalised tensor.
    """
    x = _to_tensor_frames(frames).to(device)
    if size is not None:
        x = resize_images(x, size)
    return normalise(x, mean, std)


def log_softmax_2d(logits: torch.Tensor) -> torch.Tensor:
    """Log-softmax over all pixels of each map; (B, 1, H, W) or (B, H, W), shape kept."""
    flat = logits.reshape(logits.shape[0], -1)
    return F.log_softmax(flat, dim=1).reshape(logits.shape)


def kl_loss(log_pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """KL(target || pred) in nats, summed over pixels, mean over the batch.

    ``log_pred``: log-probabilities (B, 1, H, W) or (B, H, W) (from :func:`log_softmax_2d`);
    ``target``: maps of the same number of pixels, each summing to 1. Pixels with
    target 0 contribute 0 (the 0 log 0 = 0 convention).
    """
    b = log_pred.shape[0]
    lp = log_pred.reshape(b, -1)
    t = target.reshape(b, -1).to(lp.dtype)
    if t.shape != lp.shape:
        raise ValueError(f"target {tuple(target.shape)} and prediction {tuple(log_pred.shape)} differ in size")
    pos = t > 0
    terms = torch.where(pos, t * (torch.log(torch.where(pos, t, torch.ones_like(t))) - lp), torch.zeros_like(t))
    return terms.sum(dim=1).mean()


class ResNet18Trunk(nn.Module):
    """ResNet-18 stem + layer1 + layer2 with torchvision's names (so ImageNet weights load)."""

    def __init__(self):
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, kernel_size=7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(kernel_size=3, stride=2, padding=1)
        self.layer1 = make_layer(64, 64, 1)
        self.layer2 = make_layer(64, 128, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 3, H, W) normalised images -> (B, 128, H/8, W/8) layer-2 feature map."""
        return self.layer2(self.layer1(self.maxpool(self.relu(self.bn1(self.conv1(x))))))


class AttentionNet(nn.Module):
    """Attention prediction network; normalised (B, 3, H, W) -> log-probabilities (B, 1, H, W)."""

    def __init__(self, config: AttentionNetConfig | None = None, generator: torch.Generator | None = None):
        super().__init__()
        self.config = config or AttentionNetConfig()
        self.encoder = ResNet18Trunk()
        self.dec1 = nn.Sequential(
            nn.Conv2d(128, 64, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(64, 64, 3, padding=1),
            nn.ReLU(inplace=True),
        )
        self.dec2 = nn.Sequential(
            nn.Conv2d(64, 32, 3, padding=1), nn.ReLU(inplace=True), nn.Conv2d(32, 32, 3, padding=1),
            nn.ReLU(inplace=True),
        )
        self.head = nn.Conv2d(32, 1, 3, padding=1)
        init_resnet_weights(self.encoder, generator)
        for m in (*self.dec1, *self.dec2, self.head):
            if isinstance(m, nn.Conv2d):
                # PyTorch's default conv init, drawn from ``generator``.
                nn.init.kaiming_uniform_(m.weight, a=5**0.5, generator=generator)
                bound = 1.0 / (m.in_channels * m.kernel_size[0] * m.kernel_size[1]) ** 0.5
                if m.bias is not None:
                    nn.init.uniform_(m.bias, -bound, bound, generator=generator)

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Layer2 feature map (B, 128, ceil(H/8), ceil(W/8)) of a normalised (B, 3, H, W) input."""
        return self.encoder(x)

    def decode(self, z: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
        """Logits (B, 1, H, W) from the layer2 map for an input of ``size`` (H, W)."""
        h, w = int(size[0]), int(size[1])
        z = self.dec1(F.interpolate(z, size=(h // 4, w // 4), mode="bilinear", align_corners=False))
        z = self.dec2(F.interpolate(z, size=(h // 2, w // 2), mode="bilinear", align_corners=False))
        return self.head(F.interpolate(z, size=(h, w), mode="bilinear", align_corners=False))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Log-probabilities (B, 1, H, W) summing (after exp) to 1 per image."""
        return log_softmax_2d(self.decode(self.encode(x), (int(x.shape[-2]), int(x.shape[-1]))))

    def features_from_map(self, z: torch.Tensor) -> torch.Tensor:
        """(B, feature_dim) controller features from a layer2 map (B, 128, h, w)."""
        m = z.mean(dim=1, keepdim=True)
        m = F.interpolate(m, size=tuple(self.config.feature_size), mode="bilinear", align_corners=False)
        return m.flatten(1)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """(B, 475) controller features of a normalised (B, 3, H, W) input (channel mean of layer2, 19x25)."""
        return self.features_from_map(self.encode(x))

    def preprocess(self, frames: Any, device: str | torch.device | None = None) -> torch.Tensor:
        """:func:`preprocess` with this network's input size and normalisation."""
        if device is None:
            device = next(self.parameters()).device
        c = self.config
        return preprocess(frames, (int(c.input_size[0]), int(c.input_size[1])), tuple(c.mean), tuple(c.std), device)

    def load_pretrained_encoder(self, path_or_dict: Any) -> None:
        """Load a torchvision ResNet-18 (e.g. ImageNet) state dict into the encoder (layer3/4, fc ignored)."""
        load_torchvision_state_dict(self.encoder, path_or_dict, strict=True,
                                    ignore_prefixes=("layer3.", "layer4.", "fc."))


def make_checkpoint(model: AttentionNet, **fields: Any) -> dict[str, Any]:
    """The checkpoint dict of ``model``: kind, format, version, model config, state dict, plus
    ``fields``, and ``sha256`` (:func:`weights_sha256`), checked by :func:`load_checkpoint`.
    """
    ckpt = {
        "kind": CHECKPOINT_KIND,
        "format_version": CHECKPOINT_FORMAT,
        "bulletrace_version": version(),
        "model_config": model.config.to_dict(),
        "input_size": list(model.config.input_size),
        "mean": list(model.config.mean),
        "std": list(model.config.std),
        "state_dict": {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()},
        **fields,
    }
    ckpt["sha256"] = weights_sha256(ckpt)
    return ckpt


#: The fields an attention checkpoint's ``sha256`` covers: what rebuilds the network.
HASHED_FIELDS = ("kind", "model_config", "input_size", "mean", "std", "state_dict")


def weights_sha256(ckpt: dict[str, Any]) -> str:
    """SHA-256 of an attention checkpoint's network: its config, input normalisation and weights
    (:data:`HASHED_FIELDS`; training history and optimiser state are not covered).
    """
    return content_sha256({k: ckpt[k] for k in HASHED_FIELDS if k in ckpt})


def save_checkpoint(path: str | Path, ckpt: dict[str, Any]) -> Path:
    """Write an attention checkpoint atomically, with its ``sha256`` (re)computed."""
    import io


    ckpt = dict(ckpt)
    ckpt["sha256"] = weights_sha256(ckpt)
    buf = io.BytesIO()
    torch.save(ckpt, buf)
    return write_bytes_atomic(path, buf.getvalue())


class CheckpointFieldError(CheckpointError, KeyError):
    """A required checkpoint field is missing (also a :class:`KeyError`)."""


CHECKPOINT_EXPECTED = "a bulletrace attention checkpoint (.pt)"
_EXPECTED = f"expected {CHECKPOINT_EXPECTED}; "


def _read_checkpoint_file(path: Path) -> Any:
    return load_checkpoint_object(path, CHECKPOINT_EXPECTED)[0]


def load_checkpoint(path_or_dict: str | Path | dict[str, Any]) -> dict[str, Any]:
    """Read an attention-net checkpoint and check its kind; returns the dict.

    Files are read with ``torch.load(..., weights_only=True)``: a checkpoint holds only
    tensors and plain types (what :func:`make_checkpoint` and the trainer store).

    Raises:
        CheckpointError (a ValueError) naming the file and what was expected, for a file that
        is empty, damaged, truncated, not a torch file or not a bulletrace attention-net
        checkpoint (no dict, another ``kind``, e.g. a DDA checkpoint). Its subclasses
        :class:`CheckpointNotFoundError` (also a FileNotFoundError: no such file) and
        :class:`CheckpointFieldError` (also a KeyError: a required field is missing).
    """
    if isinstance(path_or_dict, dict):
        ckpt, where = path_or_dict, "<checkpoint>"
    elif isinstance(path_or_dict, (str, os.PathLike)):
        path = Path(path_or_dict)
        ckpt, where = _read_checkpoint_file(path), str(path)
    else:
        raise TypeError(f"load_checkpoint takes a path or a checkpoint dict, got {type(path_or_dict).__name__}")
    if not isinstance(ckpt, dict):
        raise CheckpointError(where, _EXPECTED + f"it holds a {type(ckpt).__name__}, not a checkpoint dict")
    kind = ckpt.get("kind")
    if kind is None:
        raise CheckpointFieldError(where, _EXPECTED + f"it has no 'kind' field, so it is not a bulletrace checkpoint "
                                          f"(top-level keys: {sorted(map(str, ckpt))[:12]})")
    if kind != CHECKPOINT_KIND:
        raise CheckpointError(where, _EXPECTED + f"its kind is {kind!r}, not {CHECKPOINT_KIND!r}")
    fmt = ckpt.get("format_version", CHECKPOINT_FORMAT)
    if not (isinstance(fmt, int) and not isinstance(fmt, bool) and 1 <= fmt <= CHECKPOINT_FORMAT):
        raise CheckpointError(where, _EXPECTED + f"its format_version is {fmt!r}; this bulletrace reads formats 1 to "
                                     f"{CHECKPOINT_FORMAT} (a checkpoint from a newer version?)")
    for key in ("model_config", "state_dict"):
        if key not in ckpt:
            raise CheckpointFieldError(where, _EXPECTED + f"the attention-net checkpoint lacks the {key!r} field")
    if not isinstance(ckpt["model_config"], dict):
        raise CheckpointError(where, _EXPECTED + f"its 'model_config' is a {type(ckpt['model_config']).__name__}, "
                                                 "not a dict")
    sd = ckpt["state_dict"]
    if not isinstance(sd, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in sd.items()):
        raise CheckpointError(where, _EXPECTED + "its 'state_dict' is not a dict of parameter names to tensors")
    try:
        verify_checkpoint(ckpt, where, weights_sha256, "an attention checkpoint")
    except CheckpointError as e:
        raise CheckpointError(where, _EXPECTED + e.problem) from None
    return ckpt


def model_from_checkpoint(
    path_or_dict: str | Path | dict[str, Any], device: str | torch.device = "cpu"
) -> AttentionNet:
    """AttentionNet rebuilt from a checkpoint, in eval mode.

    Raises:
        ConfigError: a model config with unknown, missing, mistyped or out-of-range fields.
        CheckpointError (a ValueError; see :func:`load_checkpoint`): an unreadable file, a
            wrong kind, missing entries (also a KeyError), a missing file (also a
            FileNotFoundError), or a state dict that does not fit the network
            (missing/unexpected keys or shapes listed).
    """
    ckpt = load_checkpoint(path_or_dict)
    source = str(path_or_dict) if not isinstance(path_or_dict, dict) else "<checkpoint>"
    cfg = from_mapping(AttentionNetConfig, ckpt["model_config"], source, "model_config.")
    for name in ("input_size", "feature_size"):
        if not all(v > 0 for v in getattr(cfg, name)):
            raise ConfigError(source, f"model_config.{name}", "two positive sizes (H, W) in pixels",
                              list(getattr(cfg, name)))
    if not all(v > 0 for v in cfg.std):
        raise ConfigError(source, "model_config.std", "three positive standard deviations", list(cfg.std))
    model = AttentionNet(cfg)
    sd = ckpt["state_dict"]
    own = model.state_dict()
    missing, unexpected = sorted(set(own) - set(sd)), sorted(set(sd) - set(own))
    if missing or unexpected:
        raise CheckpointError(source, _EXPECTED + f"its state dict does not fit AttentionNet: missing {missing[:10]}"
                                      f"{' ...' if len(missing) > 10 else ''}, unexpected {unexpected[:10]}"
                                      f"{' ...' if len(unexpected) > 10 else ''}")
    bad = [f"{k}: {tuple(sd[k].shape)} vs {tuple(own[k].shape)}" for k in own if sd[k].shape != own[k].shape]
    if bad:
        raise CheckpointError(source, _EXPECTED + "its state dict shapes do not fit AttentionNet: "
                              + "; ".join(bad[:10]))
    try:
        model.load_state_dict(sd, strict=True)
    except RuntimeError as e:  # e.g. a tensor type that cannot be copied into a parameter
        raise CheckpointError(source, _EXPECTED + f"its state dict does not load into AttentionNet ({e})") from e
    return model.to(device).eval()
