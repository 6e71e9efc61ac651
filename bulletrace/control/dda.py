"""The Deep-Drone-Acrobatics (DDA) controller network, one backbone for every visual branch.

Inputs, per network step (25 Hz), over a history of ``history`` steps (8, oldest first):

- **state** (30,): the rotation matrix (9, row-major, body -> world), v (3, world m/s) and ω
  (3, body rad/s) of the drone's state estimate, then the same 15 of the reference at that
  time. No positions, as in the paper: where the gates are must come from vision.
- **visual**, one of the branches (``DDAConfig.branch``):
  ``tracks`` (40, 5) feature tracks through a reduced PointNet; ``attention`` (475,) attention
  features; ``image`` (h, w, 3) uint8 frames, stacked over the history (3·H channels);
  ``none``: no visual input (the blind ablation).

Each temporal branch is Conv1D (kernel 2, same padding) 128 → 64 → 64 → 64 over the
history with LeakyReLU(0.01) between, flattened, then Dense 128. The head takes the
concatenation through Dense 128 → 64 → 32 → 4 (LeakyReLU) to a linear output
(c m/s², ωx, ωy, ωz rad/s). Inputs and outputs are normalised with statistics fitted on
training data and stored in the module's buffers (so they travel with the weights).

The inputs' features and windows are :mod:`bulletrace.control.dda_inputs`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
import torch
from torch import nn

from bulletrace.config import ConfigError
from bulletrace.control.dda_inputs import FrameWindows
from bulletrace.control.privileged import PRIVILEGED, privileged_dim
from bulletrace.types import BRANCHES
from bulletrace.vision.inference import RUNTIMES

Branch = Literal["tracks", "attention", "image", "none"]

# DDAConfig fields added after runs were first recorded: at these values a run's recorded settings
# leave them out, so folders and study stages recorded before them still match and resume.
ADDED_NET_DEFAULTS: dict[str, Any] = {"attention_runtime": "auto"}


def recorded_net_settings(net: dict[str, Any]) -> dict[str, Any]:
    """``net`` (a DDAConfig mapping) without the :data:`ADDED_NET_DEFAULTS` fields at their defaults."""
    return {k: v for k, v in net.items() if not (k in ADDED_NET_DEFAULTS and ADDED_NET_DEFAULTS[k] == v)}

STATE_DIM = 30
# The arithmetic of a training forward (and so of its backward): "float32", or "bfloat16" (ours, the
# image branch only, ImageBranch.forward).
PRECISIONS = ("float32", "bfloat16")
OUT_DIM = 4
VISUAL_KEY = {"tracks": "tracks", "attention": "attention", "image": "image"}
"""The front-end output each branch reads (see :mod:`bulletrace.vision.frontend`)."""


@dataclass
class DDAConfig:
    """Network settings that travel with every controller checkpoint.

    ``branch``: the visual input; ``history``: network steps in the window; ``n_tracks``
    points per step (tracks); ``attention_dim`` features per step (attention);
    ``image_size`` (h, w) of the image baseline's frames (the paper's 300×400; the CPU
    preset uses 60×80); ``rate_hz`` the network rate; ``thrust_range`` (m/s²) and
    ``body_rate_max`` (rad/s) clip the output command. ``attention_features``: what the
    attention front end computes, ``encoder`` (the paper's 475 layer2 features) or ``map``
    (the pooled predicted map and its soft-argmax, 479; set ``attention_dim`` to match).
    ``attention_runtime``: where the attention encoder runs (:data:`bulletrace.vision.inference.RUNTIMES`;
    ``onnxruntime-int8``, ours, is 8 bits: a controller trained with it flies with it).
    ``position_input``: the state branch also gets the position error to the reference (world
    m) — not the paper's controller: an oracle that shows what the rest of the pipeline can do
    when position is known, so a visual branch's gap to it is what its perception lacks.
    ``privileged``: a rung of the perception ladder (:mod:`bulletrace.control.privileged`): the
    state branch also gets a simulated measurement of the next gate (``none``: nothing).
    """

    @property
    def state_dim(self) -> int:
        """Values per step of the state branch: 30 state features, + 3 with the position error, + the rung's."""
        return STATE_DIM + (3 if self.position_input else 0) + privileged_dim(self.privileged)

    branch: Branch = "attention"
    history: int = 8
    n_tracks: int = 40
    attention_dim: int = 475
    image_size: tuple[int, int] = (60, 80)
    rate_hz: float = 25.0
    thrust_range: tuple[float, float] = (0.0, 21.7)
    body_rate_max: float = 6.0
    visual_dropout: float = 0.0  # dropout on the visual branch's 128/256 features in training (ours)
    attention_features: str = "encoder"  # the attention front end's mode (vision.attention_net.ATTENTION_FEATURES)
    attention_runtime: str = "auto"  # where its encoder runs (vision.inference.RUNTIMES)
    position_input: bool = False  # the oracle ablation (ours): the state branch also sees p - p_ref
    privileged: str = "none"  # a ladder rung (ours): the next gate's simulated measurement, control.privileged

    def validate(self, source: str = "<DDAConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        checks = [("branch", self.branch in BRANCHES, "one of " + ", ".join(BRANCHES)),
                  ("history", 1 <= self.history <= 64, "an integer in [1, 64]"),
                  ("n_tracks", 1 <= self.n_tracks <= 1024, "an integer in [1, 1024]"),
                  ("attention_dim", self.attention_dim >= 1, "a positive integer"),
                  ("image_size", all(8 <= s <= 1080 for s in self.image_size), "(h, w) in [8, 1080] px"),
                  ("rate_hz", 0 < self.rate_hz <= 500, "a rate in (0, 500] Hz"),
                  ("thrust_range", 0 <= self.thrust_range[0] < self.thrust_range[1], "0 <= min < max m/s²"),
                  ("body_rate_max", self.body_rate_max > 0, "a positive rate in rad/s"),
                  ("visual_dropout", 0 <= self.visual_dropout < 1, "a probability in [0, 1)"),
                  ("attention_features", self.attention_features in ("encoder", "map"), "'encoder' or 'map'"),
                  ("attention_runtime", self.attention_runtime in RUNTIMES, "one of " + ", ".join(RUNTIMES)),
                  ("position_input", isinstance(self.position_input, bool), "true or false"),
                  ("privileged", self.privileged in PRIVILEGED, "one of " + ", ".join(PRIVILEGED))]
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(source, prefix + name, expected, getattr(self, name))

    def to_dict(self) -> dict[str, Any]:
        """The config as plain JSON types (stored in a controller checkpoint)."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


# --------------------------------------------------------------------------- network


LEAKY_SLOPE = 0.01


def _act() -> nn.Module:
    return nn.LeakyReLU(LEAKY_SLOPE)


class TemporalBranch(nn.Module):
    """(B, H, D) -> (B, 128): Conv1D k2 'same' 128→64→64→64 over time, flatten, Dense 128."""

    def __init__(self, in_dim: int, history: int):
        super().__init__()
        chans = [in_dim, 128, 64, 64, 64]
        layers: list[nn.Module] = []
        for i in range(4):
            # 'same' padding for kernel 2 (as Keras): one zero step after the newest
            layers += [nn.ConstantPad1d((0, 1), 0.0), nn.Conv1d(chans[i], chans[i + 1], kernel_size=2)]
            if i < 3:
                layers.append(_act())
        self.conv = nn.Sequential(*layers)
        self.dense = nn.Sequential(nn.Flatten(), nn.Linear(64 * history, 128), _act())

    def forward(self, x: torch.Tensor, index: torch.Tensor | None = None) -> torch.Tensor:
        """(B, H, C) per-step features over the history -> (B, 128) embedding; with ``index``
        (B, H) int64, ``x`` is (U, C): the distinct steps the windows index (:class:`FrameWindows`).

        Computes what ``self.conv`` computes (its modules hold the weights, so checkpoints keep
        their names), but each kernel-2 convolution as one matrix product over the steps and
        their successors, [x_t, x_{t+1}] @ [W_0; W_1]^T, with x_H = 0 ('same' padding): on a CPU
        these small convolutions cost a third more as Conv1d in training (docs/bench.md). With
        ``index`` the first one is x_t W_0^T + x_{t+1} W_1^T, both products taken once per
        distinct step and gathered into the windows: the same sum, in another order.
        """
        convs = [m for m in self.conv if isinstance(m, nn.Conv1d)]
        first = 0
        if index is not None:
            w = convs[0].weight  # (out, in, 2)
            both = nn.functional.linear(x, torch.cat([w[:, :, 0], w[:, :, 1]], dim=0))  # (U, 2·out)
            now, nxt = both.split(w.shape[0], dim=1)
            x = now[index] + nn.functional.pad(nxt[index[:, 1:]], (0, 0, 0, 1)) + convs[0].bias
            x = nn.functional.leaky_relu(x, LEAKY_SLOPE)  # four layers: an activation follows the first
            first = 1
        for i in range(first, len(convs)):
            nxt = nn.functional.pad(x[:, 1:], (0, 0, 0, 1))  # x_{t+1}; zero after the newest step
            w = convs[i].weight  # (out, in, 2)
            x = nn.functional.linear(torch.cat([x, nxt], dim=2), torch.cat([w[:, :, 0], w[:, :, 1]], dim=1),
                                     convs[i].bias)
            if i < len(convs) - 1:
                x = nn.functional.leaky_relu(x, LEAKY_SLOPE)
        return self.dense(x.transpose(1, 2))  # flattened channel-major, as Conv1d's (B, C, H) output


class PointNet(nn.Module):
    """Reduced PointNet: (B, N, 5) points -> (B, 128); 1×1 convs 32→64→128→128,
    InstanceNorm + LeakyReLU after the first three, mean over the points.
    """

    def __init__(self, in_dim: int = 5):
        super().__init__()
        chans = [in_dim, 32, 64, 128, 128]
        layers: list[nn.Module] = []
        for i in range(4):
            layers.append(nn.Conv1d(chans[i], chans[i + 1], kernel_size=1))
            if i < 3:
                layers += [nn.InstanceNorm1d(chans[i + 1]), _act()]
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, 5) tracks -> (B, 128): per-point features, averaged over the points.

        The last 1×1 convolution is affine and only the mean follows it, so it is applied to the
        mean (the same values, up to rounding): it is 60 % of the per-point arithmetic.
        """
        last = self.net[-1]
        assert isinstance(last, nn.Conv1d)
        h = self.net[:-1](x.transpose(1, 2)).mean(dim=2)  # (B, 128): the mean of the last hidden layer
        return nn.functional.linear(h, last.weight[:, :, 0], last.bias)


class ImageBranch(nn.Module):
    """(B, 3H, h, w) stacked frames -> (B, 256): conv 64 k7 s2, conv 64 k5, maxpool, conv 128 k3
    s2, maxpool, conv 128 k3 s2, maxpool, conv 256 k3 s2, global average pool.
    """

    def __init__(self, history: int):
        super().__init__()
        c = 3 * history
        self.net = nn.Sequential(
            nn.Conv2d(c, 64, 7, stride=2, padding=3), _act(),
            nn.Conv2d(64, 64, 5, padding=2), _act(), nn.MaxPool2d(2, ceil_mode=True),
            nn.Conv2d(64, 128, 3, stride=2, padding=1), _act(), nn.MaxPool2d(2, ceil_mode=True),
            nn.Conv2d(128, 128, 3, stride=2, padding=1), _act(), nn.MaxPool2d(2, ceil_mode=True),
            nn.Conv2d(128, 256, 3, stride=2, padding=1), _act(),
            nn.AdaptiveAvgPool2d(1), nn.Flatten())

    # The layers at full resolution (the first two convolutions and their activations): ~96 % of
    # the branch's arithmetic at 30x40 frames.
    FRONT = 4

    def forward(self, x: torch.Tensor, bfloat16: bool = False) -> torch.Tensor:
        """(B, 3H, h, w) normalised frames, stacked oldest first -> (B, 256) float32 features.

        ``bfloat16``: the front's layers compute in bfloat16 (autocast; weights stay float32),
        ~2x the float32 rate on a CPU with native bfloat16. The coarse layers stay float32:
        PyTorch 2.13's oneDNN weight gradient for a bfloat16 convolution on a 1x1 map (the last
        one's at 30x40 frames) reads memory it never wrote (garbage, changing from call to call).
        """
        if not bfloat16:
            return self.net(x)
        layers = list(self.net)
        with torch.autocast(x.device.type, dtype=torch.bfloat16):
            for layer in layers[:self.FRONT]:
                x = layer(x)
        x = x.float()
        for layer in layers[self.FRONT:]:
            x = layer(x)
        return x


class DDANet(nn.Module):
    """The DDA controller network; ``forward(state, visual)`` -> (B, 4) normalised command.

    ``state`` (B, H, 30) float; ``visual`` per branch: tracks (B, H, N, 5) float, attention
    (B, H, 475) float, image (B, H, h, w, 3) uint8 or float in [0, 255], none: ignored; or the
    same windows as a :class:`FrameWindows` (training's form: each distinct frame once).
    :meth:`command` applies the input and output normalisation.
    """

    # normalisation buffers (register_buffer in __init__) and the branch modules
    state_mean: torch.Tensor
    state_std: torch.Tensor
    visual_mean: torch.Tensor
    visual_std: torch.Tensor
    out_mean: torch.Tensor
    out_std: torch.Tensor
    visual_branch: nn.Module

    def __init__(self, config: DDAConfig):
        super().__init__()
        config.validate()
        self.config = config
        H = config.history
        self.state_branch = TemporalBranch(config.state_dim, H)
        b = config.branch
        visual_out = 0
        if b == "tracks":
            self.pointnet = PointNet(5)
            self.visual_branch = TemporalBranch(128, H)
            visual_out = 128
        elif b == "attention":
            self.visual_branch = TemporalBranch(config.attention_dim, H)
            visual_out = 128
        elif b == "image":
            self.visual_branch = ImageBranch(H)
            visual_out = 256
        self.visual_dropout = nn.Dropout(config.visual_dropout)
        self.head = nn.Sequential(nn.Linear(128 + visual_out, 128), _act(), nn.Linear(128, 64), _act(),
                                  nn.Linear(64, 32), _act(), nn.Linear(32, OUT_DIM))
        vdim = {"tracks": 5, "attention": config.attention_dim, "image": 3, "none": 1}[b]
        for name, dim in (("state", config.state_dim), ("visual", vdim), ("out", OUT_DIM)):
            self.register_buffer(f"{name}_mean", torch.zeros(dim))
            self.register_buffer(f"{name}_std", torch.ones(dim))
        if b == "image":  # fixed pixel scaling: [0, 255] -> about [-1, 1]
            self.visual_mean.fill_(127.5)
            self.visual_std.fill_(127.5)

    def forward(self, state: torch.Tensor, visual: torch.Tensor | FrameWindows | None = None,
                precision: str = "float32") -> torch.Tensor:
        """Normalised command (B, 4) from the state history (B, H, D) and the branch's visual history
        ((B, H, ...), or a :class:`FrameWindows`: per-step layers then run once per distinct step).
        ``precision``: one of :data:`PRECISIONS`; bfloat16 (image branch only) runs the image
        branch's front in bfloat16 (:meth:`ImageBranch.forward`), the rest in float32.
        """
        if precision not in PRECISIONS:
            raise ValueError(f"precision: expected one of {', '.join(PRECISIONS)}, got {precision!r}")
        if precision == "bfloat16" and self.config.branch != "image":
            raise ValueError(f"precision bfloat16: only for the image branch, not {self.config.branch}")
        s = (state - self.state_mean) / self.state_std
        feats = [self.state_branch(s)]
        b = self.config.branch
        if b != "none":
            if visual is None:
                raise ValueError(f"the {b} branch needs its visual input")
            index = None
            if isinstance(visual, FrameWindows):
                if b == "image":  # frames stacked as channels: no per-step layer to share
                    visual = visual.full()
                else:
                    visual, index = visual
            v = (visual.float() - self.visual_mean) / self.visual_std
            if b == "tracks":
                if index is None:
                    B, H, N, D = v.shape
                    v = self.pointnet(v.reshape(B * H, N, D)).reshape(B, H, -1)
                else:
                    v = self.pointnet(v)  # (U, 128): each distinct frame's tracks once
            elif b == "image":  # (B, H, h, w, 3) -> (B, 3H, h, w), oldest frame first
                B, H, h, w, C = v.shape
                # stored channels-last (NHWC), which oneDNN's convolutions run ~1.1x faster in training
                v = v.permute(0, 2, 3, 1, 4).reshape(B, h, w, H * C).permute(0, 3, 1, 2)
            if b == "image":
                branch = self.visual_branch(v, precision == "bfloat16")
            else:
                branch = self.visual_branch(v, index) if index is not None else self.visual_branch(v)
            feats.append(self.visual_dropout(branch))
        return self.head(torch.cat(feats, dim=1))

    def command(self, state: torch.Tensor, visual: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 4) command in physical units (c m/s², ω rad/s), clipped to the limits."""
        out = self.forward(state, visual) * self.out_std + self.out_mean
        lo = torch.tensor([self.config.thrust_range[0]] + [-self.config.body_rate_max] * 3, device=out.device)
        hi = torch.tensor([self.config.thrust_range[1]] + [self.config.body_rate_max] * 3, device=out.device)
        return torch.maximum(torch.minimum(out, hi), lo)

    @torch.no_grad()
    def fit_normalisation(self, state: np.ndarray, visual: np.ndarray | None, labels: np.ndarray) -> None:
        """Set the normalisation buffers from training arrays: ``state`` (M, 30), ``visual``
        (M, ..., D) per-step visual inputs (ignored for image and none), ``labels`` (M, 4).
        """

        def stats(x: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
            x = np.asarray(x, dtype=np.float64).reshape(-1, x.shape[-1])
            return (torch.as_tensor(x.mean(0), dtype=torch.float32),
                    torch.as_tensor(np.maximum(x.std(0), 1e-3), dtype=torch.float32))

        for name, arr in (("state", state), ("out", labels)):
            m, s = stats(arr)
            getattr(self, f"{name}_mean").copy_(m)
            getattr(self, f"{name}_std").copy_(s)
        if self.config.branch in ("tracks", "attention") and visual is not None:
            m, s = stats(visual)
            self.visual_mean.copy_(m)
            self.visual_std.copy_(s)
