"""Training and evaluation of the attention prediction network (Pfeiffer et al. 2022).

Data: episode files (:mod:`bulletrace.dataset`) whose extras hold ``gaze/t`` (G,) s,
``gaze/px`` (G, 2) gaze pixels (u, v) at the stored frames' resolution (or at
``gaze/height`` x ``gaze/width`` when given; NaN = no gaze), optionally ``gaze/rate_hz``,
``split`` ('train' / 'test') and optionally ``lap`` (the lap's name; the file's stem
otherwise); strings may be str or bytes. Targets are the paper's gaze attention maps
(:func:`bulletrace.vision.attention_maps.attention_maps_for_frames`) at the
network's input resolution, gaze rescaled with the pixel-centre convention;
frames without a valid map are skipped.

Splits: test-split laps are never trained or validated on; validation uses
whole laps held out of the train split (``val_fraction`` of them, or named).

Checkpoints (``out_dir/last.pt``, ``out_dir/best.pt``, written to a temporary
name and renamed): kind 'attention_net', bulletrace version, model config (input
size, normalisation), train config, state dict, optimizer state, epoch, step,
best validation loss, history, the augmentation RNG state and the mean training
map (for the mean baseline). ``resume=True`` continues from ``last.pt``, also
mid-epoch (the epoch's batch order is a function of seed and epoch).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from bulletrace.dataset import read_episode
from bulletrace.vision import metrics
from bulletrace.vision.attention_maps import (
    attention_map_with_validity,
    default_sigma_px2,
    gaze_window_indices,
    scale_gaze_px,
)
from bulletrace.vision.attention_net import (
    AttentionEncoder,
    AttentionNet,
    AttentionNetConfig,
    kl_loss,
    load_checkpoint,
    make_checkpoint,
    model_from_checkpoint,
    normalise,
    resize_frames_uint8,
)

# --------------------------------------------------------------------------- config


@dataclass
class TrainConfig:
    """Attention-network training settings (defaults: the paper's).

    Attributes:
        out_dir: where checkpoints and logs go.
        data: dataset folder (or None when files are passed to :func:`train_attention`).
        lr: Adam learning rate.
        batch_size: images per step.
        epochs: passes over the training frames.
        input_size: (H, W) network input and target-map resolution in pixels.
        augment: photometric augmentation (see :class:`AugmentConfig`).
        augment_p: probability of each augmentation per image.
        subset_fraction: random fraction of the (valid, strided) frames used, train and val.
        frame_stride: keep every k-th frame of an episode.
        num_workers: DataLoader worker processes.
        seed: seeds the initialisation, the val-lap choice, subsets, batch order and augmentation.
        pretrained: torchvision ResNet-18 state dict (.pth) for the encoder, or None (from scratch).
        val_fraction: fraction of the train-split laps held out for validation (at least one
            lap when there are two or more).
        val_laps: explicit names of the held-out train-split laps (overrides val_fraction).
        cache: hold resized frames and maps in memory (None: when they fit in ``cache_limit_gb``).
        cache_limit_gb: memory budget for the automatic cache decision.
        num_threads: torch CPU threads (None: leave as is).
        device: 'cpu' or 'cuda[:i]'.
        channels_last: train in the channels-last memory format (~1.5x faster on this CPU).
        checkpoint_every_s: also write last.pt this often inside an epoch (seconds; 0: only at epoch ends).
        mean_map_max_frames: the stored mean training map averages at most this many frames.
    """

    out_dir: str = "runs/attention"
    data: str | None = None
    lr: float = 2e-4
    batch_size: int = 128
    epochs: int = 5
    input_size: tuple[int, int] = (300, 400)
    augment: bool = True
    augment_p: float = 0.5
    subset_fraction: float = 1.0
    frame_stride: int = 1
    num_workers: int = 0
    seed: int = 0
    pretrained: str | None = None
    val_fraction: float = 0.15
    val_laps: tuple[str, ...] | None = None
    cache: bool | None = None
    cache_limit_gb: float = 4.0
    num_threads: int | None = None
    device: str = "cpu"
    channels_last: bool = True
    checkpoint_every_s: float = 600.0
    mean_map_max_frames: int = 20000

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["input_size"] = list(self.input_size)
        d["val_laps"] = None if self.val_laps is None else list(self.val_laps)
        return d



# 'cpu': on the 2-core development machine (AMD EPYC, AVX-512, shared with other jobs), 2 threads,
# channels-last, augmentation on, 150x200 trains at ~40 img/s idle and ~25 img/s in the full loop
# with other jobs running (~10 img/s when both cores are busy elsewhere: then num_threads=1 is
# faster, ~16 img/s); 300x400 trains at ~5 img/s. Validation runs at ~130 img/s. 150x200 makes the
# layer2 map exactly the 19x25 controller grid. 8 epochs over the ~3.7k training frames of 18
# laps (3 more held out for validation) is ~29k images: ~20 min at 25 img/s, ~13 min idle, up to
# ~50 min on a busy machine, plus ~20 s of loading and ~30 s of validation in all.
PRESETS: dict[str, TrainConfig] = {
    "cpu": TrainConfig(input_size=(150, 200), batch_size=32, epochs=8, lr=2e-4, frame_stride=1,
                       subset_fraction=1.0, num_threads=2, checkpoint_every_s=300.0),
    "paper": TrainConfig(input_size=(300, 400), batch_size=128, epochs=5, lr=2e-4, frame_stride=1,
                         subset_fraction=1.0, num_workers=4),
}


def preset(name: str, **overrides: Any) -> TrainConfig:
    """A copy of ``PRESETS[name]`` with fields replaced by ``overrides``."""
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; choose from {sorted(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides)


# --------------------------------------------------------------------------- data


def _as_str(value: Any) -> str:
    if isinstance(value, np.ndarray):
        value = value.item() if value.shape == () else value.reshape(-1)[0]
    if isinstance(value, (bytes, np.bytes_)):
        return value.decode("utf-8")
    return str(value)


@dataclass
class EpisodeInfo:
    """What the datasets need of one episode file (no frames)."""

    path: Path
    split: str
    lap: str
    frame_t: np.ndarray  # (F,) s
    frame_shape: tuple[int, int]  # stored (H, W)
    gaze_t: np.ndarray  # (G,) s
    gaze_px: np.ndarray  # (G, 2) px at gaze_shape
    gaze_shape: tuple[int, int]  # (H, W) the gaze pixels refer to: extras gaze/height, gaze/width, else frame_shape
    gaze_rate_hz: float  # extras gaze/rate_hz, else 60


def list_episode_files(data: str | Path | Sequence[str | Path]) -> list[Path]:
    """Episode files of a dataset folder (``*.h5``, sorted) or the given paths."""
    if isinstance(data, (str, Path)):
        p = Path(data)
        if p.is_dir():
            files = sorted(q for q in p.glob("*.h5") if not q.name.startswith("."))
            if not files:
                raise FileNotFoundError(f"no episode files (*.h5) in {p}")
            return files
        return [p]
    return [Path(f) for f in data]


def scan_episode(path: str | Path) -> EpisodeInfo:
    """Read the gaze, split and lap of one episode file (frames are not read).

    Raises:
        KeyError: the file has no ``extras/gaze`` (t, px) or no ``extras/split``.
    """
    path = Path(path)
    ep, extras = read_episode(path, frames=False)
    gaze = extras.get("gaze")
    if not isinstance(gaze, dict) or "t" not in gaze or "px" not in gaze:
        raise KeyError(f"{path}: no extras/gaze/t and extras/gaze/px; not an attention episode")
    if "split" not in extras:
        raise KeyError(f"{path}: no extras/split ('train' or 'test')")
    with h5py.File(path, "r") as f:
        if "frames" not in f:
            raise KeyError(f"{path}: episode has no frames")
        shape = tuple(int(s) for s in f["frames"].shape[1:3])
    lap = _as_str(extras["lap"]) if "lap" in extras else path.stem
    gaze_shape = (int(gaze["height"]), int(gaze["width"])) if "height" in gaze and "width" in gaze else shape
    return EpisodeInfo(path=path, split=_as_str(extras["split"]), lap=lap,
                       frame_t=np.asarray(ep.frame_t, np.float64), frame_shape=shape,
                       gaze_t=np.asarray(gaze["t"], np.float64).reshape(-1),
                       gaze_px=np.asarray(gaze["px"], np.float64).reshape(-1, 2), gaze_shape=gaze_shape,
                       gaze_rate_hz=float(gaze["rate_hz"]) if "rate_hz" in gaze else 60.0)


def scan_episodes(data: str | Path | Sequence[str | Path]) -> list[EpisodeInfo]:
    """:func:`scan_episode` of every file of :func:`list_episode_files`."""
    return [scan_episode(p) for p in list_episode_files(data)]


def split_train_val_laps(
    infos: Sequence[EpisodeInfo], val_fraction: float, seed: int, val_laps: Sequence[str] | None = None
) -> tuple[list[str], list[str]]:
    """(train laps, validation laps), both from the train split; test laps never appear.

    ``val_laps`` picks the held-out laps by name; otherwise ``round(val_fraction * n)``
    laps (at least 1 when n >= 2 and val_fraction > 0) are drawn with ``seed``.
    """
    laps = sorted({i.lap for i in infos if i.split == "train"})
    if val_laps is not None:
        val = sorted(set(val_laps))
        unknown = set(val) - set(laps)
        if unknown:
            raise ValueError(f"validation laps {sorted(unknown)} are not train-split laps (have {laps})")
    else:
        n_val = int(round(val_fraction * len(laps)))
        if val_fraction > 0 and len(laps) >= 2:
            n_val = min(max(n_val, 1), len(laps) - 1)
        rng = np.random.default_rng(seed)
        val = sorted(laps[i] for i in rng.choice(len(laps), size=n_val, replace=False)) if n_val else []
    return [lap for lap in laps if lap not in val], val


def _valid_windows(windows: list[np.ndarray], shape: tuple[int, int], truncate: float) -> np.ndarray:
    """Whether each window's map has support in the image, by the rule of attention_map_with_validity."""
    h, w = shape
    r = truncate * math.sqrt(default_sigma_px2(w))
    out = np.zeros(len(windows), bool)
    for k, g in enumerate(windows):
        if len(g):
            ok = ((np.maximum(np.ceil(g[:, 0] - r), 0) <= np.minimum(np.floor(g[:, 0] + r), w - 1))
                  & (np.maximum(np.ceil(g[:, 1] - r), 0) <= np.minimum(np.floor(g[:, 1] + r), h - 1)))
            out[k] = bool(ok.any())
    return out


class AttentionDataset(torch.utils.data.Dataset):
    """Frames and gaze attention maps of the episodes of one split (and optionally some laps).

    Items are dicts: ``frame`` (H, W, 3) uint8 RGB (resized to ``size`` unless
    ``resize_frames`` is False), ``map`` (h, w) float32 summing to 1 at ``size``,
    ``index`` (int). Frames whose window has no gaze inside the image are dropped.

    Args:
        data: dataset folder, file list, or :class:`EpisodeInfo` list (from :func:`scan_episodes`).
        size: (h, w) of the maps (and frames) in pixels.
        split: keep episodes of this split ('train' / 'test'); None keeps all.
        laps: keep only these laps (None: all of the split).
        frame_stride: every k-th frame of each episode.
        subset_fraction: random fraction of the valid frames kept (drawn with ``seed``).
        seed: for the subset.
        cache: hold frames and maps in memory (computed at construction) or read/compute per item.
        resize_frames: return frames at ``size`` (training) or at their stored size (evaluation).
        gaze_rate_hz: nominal gaze rate of the window's time gate (None: the file's gaze/rate_hz, else 60).
        half_window, truncate: attention-map window (12 -> 25 samples) and Gaussian support.
    """

    def __init__(
        self,
        data: str | Path | Sequence[str | Path] | Sequence[EpisodeInfo],
        size: tuple[int, int],
        split: str | None = "train",
        laps: Sequence[str] | None = None,
        frame_stride: int = 1,
        subset_fraction: float = 1.0,
        seed: int = 0,
        cache: bool = True,
        resize_frames: bool = True,
        gaze_rate_hz: float | None = None,
        half_window: int = 12,
        truncate: float = 6.0,
    ):
        if isinstance(data, (str, Path)) or not all(isinstance(d, EpisodeInfo) for d in data):
            infos = scan_episodes(data)
        else:
            infos = list(data)
        self.size = (int(size[0]), int(size[1]))
        self.cache = bool(cache)
        self.resize_frames = bool(resize_frames)
        self.truncate = float(truncate)
        lap_set = None if laps is None else set(laps)
        self.episodes = [i for i in infos if (split is None or i.split == split)
                         and (lap_set is None or i.lap in lap_set)]
        # Per item: episode number, frame number, gaze window (px at self.size), fixation (px at self.size).
        ep_idx, fr_idx, windows, fixations, maps = [], [], [], [], []
        for e, info in enumerate(self.episodes):
            gaze = scale_gaze_px(info.gaze_px, info.gaze_shape, self.size)
            rate = info.gaze_rate_hz if gaze_rate_hz is None else gaze_rate_hz
            for j in range(0, len(info.frame_t), max(int(frame_stride), 1)):
                t = float(info.frame_t[j])
                g = gaze[gaze_window_indices(info.gaze_t, t, rate, half_window)]
                g = g[np.all(np.isfinite(g), axis=1)]
                near = gaze[gaze_window_indices(info.gaze_t, t, rate, 0)]
                ep_idx.append(e)
                fr_idx.append(j)
                windows.append(g)
                fixations.append(near[np.all(np.isfinite(near), axis=1)])
        if self.cache:
            valid = np.zeros(len(windows), bool)
            for k, g in enumerate(windows):
                m, valid[k] = attention_map_with_validity(g, self.size, truncate=self.truncate)
                maps.append(m)
        else:
            valid = _valid_windows(windows, self.size, self.truncate)
        keep = np.flatnonzero(valid)
        if subset_fraction < 1.0:
            rng = np.random.default_rng(seed)
            n = int(round(subset_fraction * len(keep)))
            keep = np.sort(rng.choice(keep, size=n, replace=False))
        self.ep_idx = np.asarray(ep_idx, np.int64)[keep]
        self.fr_idx = np.asarray(fr_idx, np.int64)[keep]
        self.windows = [windows[k] for k in keep]
        self.fixations = [fixations[k] for k in keep]
        self.n_candidates = len(windows)
        self._maps = np.stack([maps[k] for k in keep]) if self.cache and len(keep) else None
        self._frames = self._load_frames() if self.cache and len(keep) else None
        self._files: dict[int, h5py.File] = {}
        self._pid = os.getpid()

    # -- frames
    def _load_frames(self) -> np.ndarray:
        h, w = self.size
        out = None
        pos = 0
        for e, info in enumerate(self.episodes):
            sel = self.fr_idx[self.ep_idx == e]
            if not len(sel):
                continue
            sel = np.sort(sel)
            with h5py.File(info.path, "r") as f:
                dset = f["frames"]
                if out is None:
                    shape = (len(self.fr_idx), h, w, 3) if self.resize_frames else (len(self.fr_idx), *dset.shape[1:])
                    out = np.empty(shape, np.uint8)
                # Contiguous slabs, then pick: h5py's list indexing is far slower than slicing.
                for k in range(0, len(sel), 64):
                    part = sel[k:k + 64]
                    lo, hi = int(part[0]), int(part[-1]) + 1
                    if hi - lo <= 2 * len(part):
                        fr = dset[lo:hi][part - lo]
                    else:  # sparse (a large stride): one chunk per frame
                        fr = np.stack([dset[int(j)] for j in part])
                    if self.resize_frames:
                        fr = resize_frames_uint8(fr, self.size)
                    out[pos:pos + len(fr)] = fr
                    pos += len(fr)
        return out

    def _file(self, e: int) -> h5py.File:
        if self._pid != os.getpid():  # a DataLoader worker: never share h5py handles across fork
            self._files, self._pid = {}, os.getpid()
        if e not in self._files:
            self._files[e] = h5py.File(self.episodes[e].path, "r")
        return self._files[e]

    def frame(self, i: int) -> np.ndarray:
        """Frame of item ``i``: (H, W, 3) uint8 RGB."""
        if self._frames is not None:
            return self._frames[i]
        fr = self._file(int(self.ep_idx[i]))["frames"][int(self.fr_idx[i])]
        return resize_frames_uint8(fr[None], self.size)[0] if self.resize_frames else fr

    def map(self, i: int) -> np.ndarray:
        """Ground-truth attention map of item ``i``: (h, w) float32 summing to 1."""
        if self._maps is not None:
            return self._maps[i]
        return attention_map_with_validity(self.windows[i], self.size, truncate=self.truncate)[0]

    def lap(self, i: int) -> str:
        return self.episodes[int(self.ep_idx[i])].lap

    def frame_time(self, i: int) -> float:
        info = self.episodes[int(self.ep_idx[i])]
        return float(info.frame_t[int(self.fr_idx[i])])

    def laps(self) -> list[str]:
        return sorted({e.lap for e in self.episodes})

    def mean_map(self, max_frames: int | None = None, seed: int = 0) -> np.ndarray:
        """Mean of the items' maps (h, w) float64, summing to 1 (at most ``max_frames``, drawn with seed)."""
        n = len(self)
        if n == 0:
            raise ValueError("mean_map of an empty dataset")
        if self._maps is not None and (max_frames is None or max_frames >= n):
            return self._maps.mean(axis=0, dtype=np.float64)
        idx = np.arange(n)
        if max_frames is not None and max_frames < n:
            idx = np.random.default_rng(seed).choice(n, size=max_frames, replace=False)
        acc = np.zeros(self.size, np.float64)
        for i in idx:
            acc += self.map(int(i))
        return acc / len(idx)

    def __len__(self) -> int:
        return int(len(self.fr_idx))

    def __getitem__(self, i: int) -> dict[str, Any]:
        return {"frame": self.frame(i), "map": self.map(i), "index": int(i)}

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_files"] = {}
        return state

    def close(self) -> None:
        for f in self._files.values():
            f.close()
        self._files = {}


# --------------------------------------------------------------------------- augmentation


@dataclass
class AugmentConfig:
    """Photometric augmentation ranges (maps stay aligned: nothing moves).

    Each transform is applied to an image with probability ``p``:
    brightness factor in [1 - b, 1 + b]; contrast factor in [1 - c, 1 + c] about the
    image's mean grey; saturation factor in [1 - s, 1 + s] about the pixel's grey; hue
    rotation in [-hue, hue] turns (of 360 deg) in the YIQ chroma plane; Gaussian noise of
    std in [0, noise_std] (in [0, 1] intensity units); Gaussian blur of sigma in
    ``blur_sigma`` px; random erasing of a rectangle of area fraction ``erase_area`` and
    aspect ratio ``erase_ratio`` filled with uniform noise.
    """

    p: float = 0.5
    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    hue: float = 0.05
    noise_std: float = 0.04
    blur_sigma: tuple[float, float] = (0.3, 1.5)
    erase_area: tuple[float, float] = (0.02, 0.15)
    erase_ratio: tuple[float, float] = (0.3, 3.3)


_GREY = (0.299, 0.587, 0.114)
_RGB2YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])


def _grey(x: torch.Tensor) -> torch.Tensor:
    w = torch.tensor(_GREY, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x * w).sum(dim=1, keepdim=True)


def _uniform(n: int, lo: float, hi: float, g: torch.Generator) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=g)


def _hue_rotate(x: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotate the (I, Q) chroma of (B, 3, H, W) RGB by ``angle`` (B,) radians (YIQ approximation of a hue shift)."""
    m = _RGB2YIQ.to(x)
    minv = torch.linalg.inv(m)
    c, s = torch.cos(angle).to(x), torch.sin(angle).to(x)
    rot = torch.zeros(len(angle), 3, 3, dtype=x.dtype, device=x.device)
    rot[:, 0, 0] = 1
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = c, -s, s, c
    t = minv @ rot @ m  # (B, 3, 3) in RGB
    return torch.einsum("bij,bjhw->bihw", t, x)


def _gaussian_blur(x: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Separable Gaussian blur of (B, C, H, W) with a per-image ``sigma`` (B,) px, reflect padding."""
    b, c, h, w = x.shape
    radius = max(int(math.ceil(3.0 * float(sigma.max()))), 1)
    k = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    ker = torch.exp(-0.5 * (k[None, :] / sigma.to(x)[:, None]) ** 2)
    ker = ker / ker.sum(dim=1, keepdim=True)  # (B, K)
    ker = ker.repeat_interleave(c, dim=0)  # (B*C, K)
    y = x.reshape(1, b * c, h, w)
    y = F.conv2d(F.pad(y, (radius, radius, 0, 0), mode="reflect"), ker.view(b * c, 1, 1, -1), groups=b * c)
    y = F.conv2d(F.pad(y, (0, 0, radius, radius), mode="reflect"), ker.view(b * c, 1, -1, 1), groups=b * c)
    return y.reshape(b, c, h, w)


def augment_batch(x: torch.Tensor, cfg: AugmentConfig, generator: torch.Generator) -> torch.Tensor:
    """Randomly augmented copy of (B, 3, H, W) RGB images in [0, 1] (photometric only), in [0, 1].

    Every random draw comes from ``generator`` (a CPU generator); per-pixel noise for images on
    another device is drawn there, from a generator seeded by ``generator``.
    """
    b = x.shape[0]
    g = generator
    x = x.clone()
    if x.device.type == "cpu":
        pg = g
    else:
        pg = torch.Generator(device=x.device).manual_seed(int(torch.randint(0, 2**62, (1,), generator=g)))

    def pick() -> torch.Tensor:
        return torch.rand(b, generator=g) < cfg.p

    def factor(sel: torch.Tensor, r: float) -> torch.Tensor:
        # Unselected images get factor 1: whole-batch arithmetic is cheaper than indexing.
        f = _uniform(b, 1 - r, 1 + r, g)
        return torch.where(sel, f, torch.ones_like(f)).to(x).view(-1, 1, 1, 1)

    if (sel := pick()).any():
        x.mul_(factor(sel, cfg.brightness)).clamp_(0, 1)
    if (sel := pick()).any():
        m = _grey(x).mean(dim=(2, 3), keepdim=True)
        x.sub_(m).mul_(factor(sel, cfg.contrast)).add_(m).clamp_(0, 1)
    if (sel := pick()).any():
        gr = _grey(x)
        x.sub_(gr).mul_(factor(sel, cfg.saturation)).add_(gr).clamp_(0, 1)
    if (i := torch.nonzero(pick()).flatten()).numel():
        x[i] = _hue_rotate(x[i], _uniform(len(i), -cfg.hue, cfg.hue, g) * 2 * math.pi).clamp_(0, 1)
    if (i := torch.nonzero(pick()).flatten()).numel():
        std = _uniform(len(i), 0.0, cfg.noise_std, g).to(x).view(-1, 1, 1, 1)
        noise = torch.randn((len(i), *x.shape[1:]), generator=pg, device=x.device, dtype=x.dtype)
        x[i] = (x[i] + std * noise).clamp_(0, 1)
    if (i := torch.nonzero(pick()).flatten()).numel():
        x[i] = _gaussian_blur(x[i], _uniform(len(i), *cfg.blur_sigma, g)).clamp_(0, 1)
    if (i := torch.nonzero(pick()).flatten()).numel():
        h, w = x.shape[-2:]
        area = _uniform(len(i), *cfg.erase_area, g) * h * w
        log_r = _uniform(len(i), math.log(cfg.erase_ratio[0]), math.log(cfg.erase_ratio[1]), g)
        eh = (area * log_r.exp()).sqrt().round().clamp(1, h).long().tolist()
        ew = (area / log_r.exp()).sqrt().round().clamp(1, w).long().tolist()
        for n, k in enumerate(i.tolist()):
            y0 = int(torch.randint(0, h - eh[n] + 1, (1,), generator=g))
            x0 = int(torch.randint(0, w - ew[n] + 1, (1,), generator=g))
            x[k, :, y0:y0 + eh[n], x0:x0 + ew[n]] = torch.rand(3, eh[n], ew[n], generator=pg, device=x.device,
                                                                dtype=x.dtype)
    return x


# --------------------------------------------------------------------------- training


def _frames_to_input(frames_u8: torch.Tensor, device: torch.device) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float in [0, 1] on ``device`` (channels-last strides)."""
    return frames_u8.to(device).permute(0, 3, 1, 2).float().div_(255.0)


def _memory_format(channels_last: bool) -> torch.memory_format:
    return torch.channels_last if channels_last else torch.contiguous_format


def _save_atomic(obj: dict[str, Any], path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _epoch_order(n: int, seed: int, epoch: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))
    return torch.randperm(n, generator=g)


@torch.no_grad()
def validation_loss(model: AttentionNet, dataset: AttentionDataset, batch_size: int, device: torch.device,
                    num_workers: int = 0, channels_last: bool = False) -> float:
    """Mean per-frame KL(gt || pred) of ``model`` (eval mode) over ``dataset``; NaN when empty."""
    if len(dataset) == 0:
        return float("nan")
    was_training = model.training
    model.eval()
    c = model.config
    total, n = 0.0, 0
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=num_workers)
    for batch in loader:
        x = normalise(_frames_to_input(batch["frame"], device), tuple(c.mean), tuple(c.std))
        x = x.contiguous(memory_format=_memory_format(channels_last))
        b = x.shape[0]
        total += float(kl_loss(model(x), batch["map"].to(device))) * b
        n += b
    model.train(was_training)
    return total / n


def train_attention(
    config: TrainConfig,
    data: str | Path | Sequence[str | Path] | None = None,
    resume: bool = False,
    progress: bool = True,
    log: Callable[[str], None] | None = print,
) -> dict[str, Any]:
    """Train an :class:`AttentionNet` on the train-split laps of ``data`` (or ``config.data``).

    Writes ``out_dir/last.pt`` (every epoch and every ``checkpoint_every_s``), ``out_dir/best.pt``
    (lowest validation KL) and ``out_dir/history.json``.

    Returns:
        summary dict: best_val_loss, history (per epoch: epoch, train_loss, val_loss, images_per_s,
        train_s, val_s, resumed_at_step), images_per_s (training throughput of this call,
        data loading and augmentation included, validation not), n_train, n_val, train_laps,
        val_laps, best_path, last_path.
    """
    say = log or (lambda s: None)
    if config.num_threads:
        torch.set_num_threads(int(config.num_threads))
    device = torch.device(config.device)
    data = data if data is not None else config.data
    if data is None:
        raise ValueError("no training data: pass data= or set TrainConfig.data")
    out = Path(config.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    last_path, best_path = out / "last.pt", out / "best.pt"
    size = (int(config.input_size[0]), int(config.input_size[1]))

    ckpt = None
    if resume and last_path.exists():
        ckpt = load_checkpoint(last_path)
        if tuple(ckpt["input_size"]) != size:
            raise ValueError(f"{last_path} was trained at input size {tuple(ckpt['input_size'])}, "
                             f"config asks for {size}")
        if int(ckpt["step_in_epoch"]) > 0:
            # The skipped part of the interrupted epoch is only known for the same batch order.
            old_cfg = ckpt["train_config"]
            changed = [k for k in ("batch_size", "seed", "frame_stride", "subset_fraction")
                       if old_cfg.get(k) != getattr(config, k)]
            if changed:
                raise ValueError(f"{last_path} stopped mid-epoch; resuming needs the same {changed} "
                                 f"(checkpoint: {[old_cfg.get(k) for k in changed]})")
        say(f"resuming from {last_path} (epoch {ckpt['epoch']}, step {ckpt['step_in_epoch']})")
    elif resume:
        say(f"no {last_path}: starting from scratch")

    t_load = time.perf_counter()
    infos = scan_episodes(data)
    if ckpt is not None:
        train_laps, val_laps = list(ckpt["train_laps"]), list(ckpt["val_laps"])
    else:
        train_laps, val_laps = split_train_val_laps(infos, config.val_fraction, config.seed, config.val_laps)
    if not train_laps:
        raise ValueError(f"no train-split laps in {data}")
    n_est = sum(len(i.frame_t) for i in infos if i.split == "train") // max(config.frame_stride, 1)
    cache = config.cache
    if cache is None:
        cache = n_est * size[0] * size[1] * 7 * config.subset_fraction < config.cache_limit_gb * 2**30
    common = dict(size=size, split="train", frame_stride=config.frame_stride,
                  subset_fraction=config.subset_fraction, seed=config.seed, cache=cache)
    train_set = AttentionDataset(infos, laps=train_laps, **common)
    val_set = AttentionDataset(infos, laps=val_laps, **common) if val_laps else None
    n_val = len(val_set) if val_set is not None else 0
    if len(train_set) == 0:
        raise ValueError("no valid training frames (no gaze inside the image?)")
    say(f"data: {len(train_set)} train frames ({len(train_laps)} laps), {n_val} val frames "
        f"({len(val_laps)} laps) at {size[0]}x{size[1]}, cache={cache}, "
        f"loaded in {time.perf_counter() - t_load:.1f} s")

    model = AttentionNet(AttentionNetConfig(input_size=size), generator=torch.Generator().manual_seed(config.seed))
    if ckpt is None and config.pretrained:
        model.load_pretrained_encoder(config.pretrained)
        say(f"encoder initialised from {config.pretrained}")
    fmt = _memory_format(config.channels_last)
    model.to(device=device, memory_format=fmt)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    aug_gen = torch.Generator().manual_seed(config.seed + 17)
    start_epoch, start_step, best_val, history = 0, 0, float("inf"), []
    mean_map = None
    if ckpt is not None:
        model.load_state_dict(ckpt["state_dict"])
        opt.load_state_dict(ckpt["optimizer"])
        for group in opt.param_groups:
            group["lr"] = config.lr
        aug_gen.set_state(ckpt["aug_rng_state"])
        start_epoch, start_step = int(ckpt["epoch"]), int(ckpt["step_in_epoch"])
        best_val, history = float(ckpt["best_val_loss"]), list(ckpt["history"])
        mean_map = ckpt.get("mean_map")
    if mean_map is None:
        mean_map = torch.from_numpy(train_set.mean_map(config.mean_map_max_frames, config.seed).astype(np.float32))

    aug_cfg = AugmentConfig(p=config.augment_p)
    n = len(train_set)
    if ckpt is not None and int(ckpt["n_train"]) != n:
        if int(ckpt["step_in_epoch"]) > 0:
            raise ValueError(f"{last_path} was trained on {ckpt['n_train']} frames, the data now has {n}")
        say(f"note: the checkpoint saw {ckpt['n_train']} training frames, the data now has {n}")
    steps_per_epoch = math.ceil(n / config.batch_size)
    files = [str(i.path) for i in infos]

    def checkpoint(epoch: int, step: int) -> dict[str, Any]:
        return make_checkpoint(
            model, train_config=config.to_dict(), optimizer=opt.state_dict(), epoch=epoch, step_in_epoch=step,
            best_val_loss=best_val, history=history, aug_rng_state=aug_gen.get_state(), mean_map=mean_map,
            train_laps=train_laps, val_laps=val_laps, data_files=files, n_train=n, n_val=n_val)

    run_images, run_time = 0, 0.0
    for epoch in range(start_epoch, config.epochs):
        model.train()
        order = _epoch_order(n, config.seed, epoch)
        batches = [order[k * config.batch_size:(k + 1) * config.batch_size].tolist() for k in range(steps_per_epoch)]
        first = start_step if epoch == start_epoch else 0
        loader = torch.utils.data.DataLoader(train_set, batch_sampler=batches[first:],
                                             num_workers=config.num_workers,
                                             persistent_workers=False)
        bar = tqdm(total=steps_per_epoch, initial=first, desc=f"epoch {epoch + 1}/{config.epochs}",
                   disable=not progress, dynamic_ncols=True)
        loss_sum, loss_n, ep_images = 0.0, 0, 0
        t_epoch = t_ckpt = time.perf_counter()
        for k, batch in enumerate(loader, start=first):
            x = _frames_to_input(batch["frame"], device)
            if config.augment:
                x = augment_batch(x, aug_cfg, aug_gen)
            x = normalise(x, tuple(model.config.mean), tuple(model.config.std)).contiguous(memory_format=fmt)
            loss = kl_loss(model(x), batch["map"].to(device))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            b = x.shape[0]
            loss_sum += loss.item() * b
            loss_n += b
            ep_images += b
            rate = ep_images / max(time.perf_counter() - t_epoch, 1e-9)
            bar.set_postfix(loss=f"{loss_sum / loss_n:.4f}", img_s=f"{rate:.1f}")
            bar.update(1)
            if config.checkpoint_every_s and time.perf_counter() - t_ckpt > config.checkpoint_every_s:
                _save_atomic(checkpoint(epoch, k + 1), last_path)
                t_ckpt = time.perf_counter()
        bar.close()
        train_time = time.perf_counter() - t_epoch
        run_images += ep_images
        run_time += train_time
        t_val = time.perf_counter()
        val = float("nan")
        if val_set is not None:
            val = validation_loss(model, val_set, config.batch_size, device, config.num_workers,
                                  config.channels_last)
        val_time = time.perf_counter() - t_val
        train_loss = loss_sum / max(loss_n, 1)
        # Without validation laps the training loss picks best.pt (said in the log).
        score = val if math.isfinite(val) else train_loss
        history.append({"epoch": epoch + 1, "train_loss": train_loss, "val_loss": val,
                        "images_per_s": ep_images / max(train_time, 1e-9), "train_s": train_time,
                        "val_s": val_time, "resumed_at_step": first})
        improved = score < best_val
        if improved:
            best_val = score
        ck = checkpoint(epoch + 1, 0)
        _save_atomic(ck, last_path)
        if improved:
            _save_atomic(ck, best_path)
        say(f"epoch {epoch + 1}: train KL {train_loss:.4f}, val KL {val:.4f}"
            f"{'' if val_set else ' (no val laps: best by train loss)'}, "
            f"{ep_images / max(train_time, 1e-9):.1f} img/s, train {train_time:.0f} s, val {val_time:.0f} s"
            f"{' (best)' if improved else ''}")
        (out / "history.json").write_text(json.dumps(history, indent=1))
    train_set.close()
    if val_set is not None:
        val_set.close()
    return {"best_val_loss": best_val, "history": history,
            "images_per_s": run_images / run_time if run_time > 0 else float("nan"),
            "n_train": n, "n_val": n_val, "train_laps": train_laps, "val_laps": val_laps,
            "best_path": str(best_path), "last_path": str(last_path)}


# --------------------------------------------------------------------------- evaluation

Predictor = Callable[[np.ndarray], np.ndarray]


def _resolve_predictor(model_or_ckpt: Any, device: str) -> tuple[Predictor, tuple[int, int] | None, Any]:
    """(frames uint8 (B, H, W, 3) -> maps (B, h, w), the model's map size or None, checkpoint or None)."""
    ckpt = None
    if isinstance(model_or_ckpt, (str, Path, dict)):
        ckpt = load_checkpoint(model_or_ckpt)
        model_or_ckpt = model_from_checkpoint(ckpt, device)
    if isinstance(model_or_ckpt, AttentionNet):
        model_or_ckpt = AttentionEncoder(model_or_ckpt, device, fuse=False)
    if isinstance(model_or_ckpt, AttentionEncoder):
        return model_or_ckpt.predict_maps, model_or_ckpt.input_size, ckpt
    if callable(model_or_ckpt):
        return model_or_ckpt, None, None
    raise TypeError(f"cannot evaluate a {type(model_or_ckpt).__name__}: give an AttentionNet, an "
                    "AttentionEncoder, a checkpoint (path or dict) or a callable frames -> maps")


def _resize_maps(maps: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """(B, h, w) non-negative maps -> (B, H, W) at ``size``, each renormalised to sum 1."""
    maps = np.asarray(maps, np.float64)
    if maps.shape[-2:] != tuple(size):
        t = torch.from_numpy(maps)[:, None]
        shrink = maps.shape[-2] > size[0] or maps.shape[-1] > size[1]
        maps = F.interpolate(t, size=size, mode="bilinear", align_corners=False, antialias=shrink)[:, 0].numpy()
    maps = np.clip(maps, 0, None)
    s = maps.sum(axis=(1, 2), keepdims=True)
    return maps / np.where(s > 0, s, 1.0)


def _metric_row(gt: np.ndarray, pred: np.ndarray, fix: np.ndarray) -> dict[str, np.ndarray]:
    return {"kl": metrics.kl_divergence(gt, pred), "cc": metrics.cc(gt, pred),
            "nss": metrics.nss(fix, pred), "sim": metrics.sim(gt, pred), "auc_judd": metrics.auc_judd(fix, pred),
            # Frames where pred is 0 somewhere gt is not: KL without the benchmark's eps is infinite there
            # (why the paper lists the shuffled baseline's KL as infinity).
            "kl_infinite": np.any((pred <= 0) & (gt > 0), axis=(1, 2)).astype(np.float64)}


def _shuffled_partner(ds: AttentionDataset, rng: np.random.Generator) -> np.ndarray:
    """For each item, another item of the same lap (a per-lap permutation without fixed points); -1 if alone."""
    partner = np.full(len(ds), -1, np.int64)
    laps = np.array([ds.lap(i) for i in range(len(ds))])
    for lap in np.unique(laps):
        idx = np.flatnonzero(laps == lap)
        if len(idx) < 2:
            continue
        perm = rng.permutation(len(idx))
        fixed = np.flatnonzero(perm == np.arange(len(idx)))
        for f in fixed:  # swap each fixed point with its neighbour: still a permutation, now without it
            o = (f + 1) % len(idx)
            perm[f], perm[o] = perm[o], perm[f]
        partner[idx] = idx[perm]
    return partner


def evaluate_attention(
    model_or_ckpt: Any,
    test_data: str | Path | Sequence[str | Path],
    train_data: str | Path | Sequence[str | Path] | None = None,
    mean_map: np.ndarray | None = None,
    size: tuple[int, int] | None = None,
    split: str | None = "test",
    frame_stride: int = 1,
    batch_size: int = 16,
    seed: int = 0,
    device: str = "cpu",
    progress: bool = False,
) -> dict[str, Any]:
    """Attention metrics of a model and the paper's two baselines on the test laps (Table 1).

    Args:
        model_or_ckpt: AttentionNet, AttentionEncoder, checkpoint path / dict, or a callable
            taking stored-resolution uint8 frames (B, H, W, 3) and returning (B, h, w) maps.
        test_data: episode folder or files; episodes of ``split`` are evaluated.
        train_data: episodes whose train-split maps give the mean baseline; otherwise
            ``mean_map``, otherwise the checkpoint's stored mean training map.
        size: (h, w) evaluation resolution; default the model's input size (the stored
            frame size for a callable). Predictions are resized to it and renormalised.
        frame_stride: every k-th test frame.
        seed: the shuffled baseline's permutation.

    Returns:
        {'model' | 'mean_baseline' | 'shuffled_baseline': {kl, cc, nss, sim, auc_judd,
        kl_infinite_fraction, n}, 'meta': {...}}: means over frames (NaN-skipping; NSS and
        AUC-Judd use the gaze sample nearest the frame as fixation). KL in nats with the MIT
        benchmark's eps (finite even where the prediction is 0).
    """
    predict, model_size, ckpt = _resolve_predictor(model_or_ckpt, device)
    infos = scan_episodes(test_data)
    if size is None:
        size = model_size
    if size is None:
        shapes = {i.frame_shape for i in infos if split is None or i.split == split}
        if len(shapes) != 1:
            raise ValueError(f"give size=: test frames have several resolutions {sorted(shapes)}")
        size = shapes.pop()
    size = (int(size[0]), int(size[1]))
    ds = AttentionDataset(infos, size, split=split, frame_stride=frame_stride, cache=False, resize_frames=False)
    if len(ds) == 0:
        raise ValueError(f"no valid {split} frames in {test_data}")

    if mean_map is None and train_data is not None:
        tr = AttentionDataset(train_data, size, split="train", frame_stride=frame_stride, cache=False)
        mean_map = tr.mean_map()
    if mean_map is None and ckpt is not None and ckpt.get("mean_map") is not None:
        mean_map = np.asarray(ckpt["mean_map"], np.float64)
    if mean_map is None:
        raise ValueError("the mean baseline needs train_data, mean_map, or a checkpoint with a stored mean map")
    mean_map = _resize_maps(np.asarray(mean_map)[None], size)[0]

    partner = _shuffled_partner(ds, np.random.default_rng(seed))
    rows: dict[str, list[dict[str, np.ndarray]]] = {"model": [], "mean_baseline": [], "shuffled_baseline": []}
    h, w = size
    for start in tqdm(range(0, len(ds), batch_size), disable=not progress, desc="evaluate"):
        idx = np.arange(start, min(start + batch_size, len(ds)))
        frames = np.stack([ds.frame(int(i)) for i in idx])
        gt = np.stack([ds.map(int(i)) for i in idx]).astype(np.float64)
        fix = np.zeros(gt.shape, bool)
        for n, i in enumerate(idx):
            uv = np.round(ds.fixations[int(i)]).astype(np.int64)
            ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
            fix[n, uv[ok, 1], uv[ok, 0]] = True
        pred = _resize_maps(predict(frames), size)
        rows["model"].append(_metric_row(gt, pred, fix))
        rows["mean_baseline"].append(_metric_row(gt, np.broadcast_to(mean_map, gt.shape), fix))
        has = partner[idx] >= 0
        if has.any():
            shuf = np.stack([ds.map(int(j)) for j in partner[idx][has]]).astype(np.float64)
            rows["shuffled_baseline"].append(_metric_row(gt[has], shuf, fix[has]))
    ds.close()

    results: dict[str, Any] = {}
    for name, parts in rows.items():
        if not parts:
            results[name] = {k: float("nan") for k in ("kl", "cc", "nss", "sim", "auc_judd")} | {"n": 0}
            continue
        cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        with np.errstate(all="ignore"):
            r = {k: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
                 for k, v in cat.items() if k != "kl_infinite"}
        r["kl_infinite_fraction"] = float(cat["kl_infinite"].mean())
        r["n"] = int(len(cat["kl"]))
        results[name] = r
    results["meta"] = {"size": list(size), "n_frames": len(ds), "n_laps": len(ds.laps()), "laps": ds.laps(),
                       "split": split, "frame_stride": frame_stride, "seed": seed,
                       "files": [str(e.path) for e in ds.episodes],
                       "kl": "nats, MIT benchmark eps 1e-7", "fixations": "gaze sample nearest each frame"}
    return results


_ROWS = (("model", "Model"), ("mean_baseline", "Mean baseline"), ("shuffled_baseline", "Shuffled baseline"))
_COLS = (("kl", "KL ↓"), ("cc", "CC ↑"), ("nss", "NSS ↑"), ("sim", "SIM ↑"), ("auc_judd", "AUC-Judd ↑"))


def format_table(results: dict[str, Any]) -> str:
    """Markdown table in the manner of the paper's Table 1 (rows: model and baselines; best value bold)."""
    lines = ["| | " + " | ".join(c for _, c in _COLS) + " |", "|---|" + "---|" * len(_COLS)]
    best = {}
    for key, _ in _COLS:
        vals = [results.get(r, {}).get(key, float("nan")) for r, _ in _ROWS]
        vals = [v for v in vals if v is not None and math.isfinite(v)]
        if vals:
            best[key] = min(vals) if key == "kl" else max(vals)
    for r, name in _ROWS:
        row = results.get(r, {})
        cells = []
        for key, _ in _COLS:
            v = row.get(key, float("nan"))
            s = "n/a" if v is None or not math.isfinite(v) else f"{v:.3f}"
            cells.append(f"**{s}**" if key in best and s != "n/a" and v == best[key] else s)
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    meta = results.get("meta", {})
    if meta:
        lines.append("")
        lines.append(f"{meta.get('n_frames', '?')} test frames from {meta.get('n_laps', '?')} laps at "
                     f"{'x'.join(map(str, meta.get('size', [])))} px; KL in nats (MIT eps); NSS and AUC-Judd "
                     f"against the gaze point nearest each frame.")
    return "\n".join(lines) + "\n"


def _jsonable(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        return float(o) if math.isfinite(float(o)) else None
    if isinstance(o, np.integer):
        return int(o)
    return o


def save_results(results: dict[str, Any], path: str | Path) -> tuple[Path, Path]:
    """Write ``results`` as ``<path>.md`` (:func:`format_table`) and ``<path>.json`` (NaN as null)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    md, js = path.with_suffix(".md"), path.with_suffix(".json")
    md.write_text(format_table(results))
    js.write_text(json.dumps(_jsonable(results), indent=1))
    return md, js


def plot_examples(
    model_or_ckpt: Any,
    data: str | Path | Sequence[str | Path],
    out_png: str | Path,
    n: int = 8,
    cols: int = 4,
    split: str | None = "test",
    seed: int = 0,
    indices: Sequence[int] | None = None,
    device: str = "cpu",
) -> Path:
    """PNG of example frames like the paper's Fig 4: ground truth tinted blue, prediction red.

    Frames are drawn at their stored resolution; ``indices`` (into the dataset's valid frames)
    or ``n`` frames drawn with ``seed``. Each panel is titled with its lap, time, KL and CC.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from bulletrace.vision.overlay import draw_attention

    predict, model_size, _ = _resolve_predictor(model_or_ckpt, device)
    infos = scan_episodes(data)
    shapes = [i.frame_shape for i in infos if split is None or i.split == split]
    if not shapes:
        raise ValueError(f"no {split}-split episodes in {data}")
    size = model_size or shapes[0]
    ds = AttentionDataset(infos, size, split=split, cache=False, resize_frames=False)
    if len(ds) == 0:
        raise ValueError(f"no valid {split} frames in {data}")
    if indices is None:
        rng = np.random.default_rng(seed)
        indices = np.sort(rng.choice(len(ds), size=min(n, len(ds)), replace=False))
    indices = [int(i) for i in indices]
    frames = np.stack([ds.frame(i) for i in indices])
    gt = np.stack([ds.map(i) for i in indices]).astype(np.float64)
    pred = _resize_maps(predict(frames), tuple(size))
    kl, cc = metrics.kl_divergence(gt, pred), metrics.cc(gt, pred)
    rows = math.ceil(len(indices) / cols)
    aspect = frames.shape[1] / frames.shape[2]
    fig = Figure(figsize=(3.2 * cols, 3.2 * aspect * rows + 0.4 * rows))
    FigureCanvasAgg(fig)
    for k, i in enumerate(indices):
        ax = fig.add_subplot(rows, cols, k + 1)
        img = draw_attention(frames[k], gt[k], color=(40, 90, 255), alpha=0.6)
        img = draw_attention(img, pred[k], color=(255, 40, 40), alpha=0.6)
        ax.imshow(img)
        ax.set_title(f"{ds.lap(i)} t={ds.frame_time(i):.2f}s KL {kl[k]:.2f} CC {cc[k]:.2f}", fontsize=7)
        ax.axis("off")
    fig.suptitle("ground truth (blue) vs prediction (red)", fontsize=9)
    fig.tight_layout()
    out_png = Path(out_png)
    out_png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png, dpi=110)
    ds.close()
    return out_png
