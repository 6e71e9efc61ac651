"""Attention-network data: episode scanning, train/validation laps, the frame + gaze-map dataset.

Data: episode files (:mod:`bulletrace.dataset`) whose extras hold ``gaze/t`` (G,) s,
``gaze/px`` (G, 2) gaze pixels (u, v) at the stored frames' resolution (or at
``gaze/height`` x ``gaze/width`` when given; NaN = no gaze), optionally ``gaze/rate_hz``,
``split`` ('train' / 'test') and optionally ``lap`` (the lap's name; the file's stem
otherwise); strings may be str or bytes. Targets are the paper's gaze attention maps
(:func:`bulletrace.vision.attention.maps.attention_maps_for_frames`) at the
network's input resolution, gaze rescaled with the pixel-centre convention;
frames without a valid map are skipped.

Splits: test-split laps are never trained or validated on; validation uses
whole laps held out of the train split (``val_fraction`` of them, or named).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import h5py
import numpy as np
import torch

from bulletrace.dataset import read_episode
from bulletrace.vision.attention.maps import (
    attention_map_with_validity,
    default_sigma_px2,
    gaze_window_indices,
    scale_gaze_px,
)
from bulletrace.vision.attention.net import resize_frames_uint8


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
        shape = (int(f["frames"].shape[1]), int(f["frames"].shape[2]))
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
            infos = scan_episodes(cast("str | Path | Sequence[str | Path]", data))
        else:
            infos = [d for d in data if isinstance(d, EpisodeInfo)]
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
        assert out is not None  # sel is never empty here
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
        """The lap of sample ``i``."""
        return self.episodes[int(self.ep_idx[i])].lap

    def frame_time(self, i: int) -> float:
        """The time of sample ``i``'s frame on its lap, s."""
        info = self.episodes[int(self.ep_idx[i])]
        return float(info.frame_t[int(self.fr_idx[i])])

    def laps(self) -> list[str]:
        """The laps the dataset holds, in order."""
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
        """Close the dataset's file."""
        for f in self._files.values():
            f.close()
        self._files = {}
