"""Evaluation of the attention network against the paper's baselines (Table 1), result files, example figures."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from bulletrace.vision import metrics
from bulletrace.vision.attention.data import AttentionDataset, scan_episodes
from bulletrace.vision.attention.encoder import AttentionEncoder
from bulletrace.vision.attention.net import AttentionNet, load_checkpoint, model_from_checkpoint
from bulletrace.vision.overlay import draw_attention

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
        mean_map: (h, w) the mean baseline's map when ``train_data`` is None.
        size: (h, w) evaluation resolution; default the model's input size (the stored
            frame size for a callable). Predictions are resized to it and renormalised.
        split: the episodes' split evaluated (None: every episode).
        frame_stride: every k-th test frame.
        batch_size: frames per forward pass.
        seed: the shuffled baseline's permutation.
        device: where the model runs.
        progress: show a progress bar.

    Returns:
        {'model' | 'mean_baseline' | 'shuffled_baseline': {kl, cc, nss, sim, auc_judd,
        kl_infinite_fraction, n}, 'meta': {...}}: means over frames (NaN-skipping; NSS and
        AUC-Judd use the gaze sample nearest the frame as fixation). KL in nats with the MIT
        benchmark's eps (finite even where the prediction is 0).
    """
    predict, model_size, ckpt = _resolve_predictor(model_or_ckpt, device)
    infos = scan_episodes(test_data)
    size = _evaluation_size(size, model_size, infos, split)
    ds = AttentionDataset(infos, size, split=split, frame_stride=frame_stride, cache=False, resize_frames=False)
    if len(ds) == 0:
        raise ValueError(f"no valid {split} frames in {test_data}")
    mean_map = _mean_map(mean_map, train_data, ckpt, size, frame_stride)
    partner = _shuffled_partner(ds, np.random.default_rng(seed))
    rows: dict[str, list[dict[str, np.ndarray]]] = {"model": [], "mean_baseline": [], "shuffled_baseline": []}
    for start in tqdm(range(0, len(ds), batch_size), disable=not progress, desc="evaluate"):
        idx = np.arange(start, min(start + batch_size, len(ds)))
        frames, gt, fix = _batch(ds, idx, size)
        rows["model"].append(_metric_row(gt, _resize_maps(predict(frames), size), fix))
        rows["mean_baseline"].append(_metric_row(gt, np.broadcast_to(mean_map, gt.shape), fix))
        has = partner[idx] >= 0
        if has.any():
            shuf = np.stack([ds.map(int(j)) for j in partner[idx][has]]).astype(np.float64)
            rows["shuffled_baseline"].append(_metric_row(gt[has], shuf, fix[has]))
    ds.close()
    results: dict[str, Any] = {name: _mean_metrics(parts) for name, parts in rows.items()}
    results["meta"] = {"size": list(size), "n_frames": len(ds), "n_laps": len(ds.laps()), "laps": ds.laps(),
                       "split": split, "frame_stride": frame_stride, "seed": seed,
                       "files": [str(e.path) for e in ds.episodes],
                       "kl": "nats, MIT benchmark eps 1e-7", "fixations": "gaze sample nearest each frame"}
    return results


def _evaluation_size(size: tuple[int, int] | None, model_size: tuple[int, int] | None, infos: list[Any],
                     split: str | None) -> tuple[int, int]:
    """(h, w): the one asked for, else the model's input, else the test frames' single resolution."""
    if size is None:
        size = model_size
    if size is None:
        shapes = {i.frame_shape for i in infos if split is None or i.split == split}
        if len(shapes) != 1:
            raise ValueError(f"give size=: test frames have several resolutions {sorted(shapes)}")
        size = shapes.pop()
    return int(size[0]), int(size[1])


def _mean_map(mean_map: np.ndarray | None, train_data: Any, ckpt: dict[str, Any] | None, size: tuple[int, int],
              frame_stride: int) -> np.ndarray:
    """The mean baseline's map at ``size``: given, else from ``train_data``'s training maps, else the checkpoint's."""
    if mean_map is None and train_data is not None:
        tr = AttentionDataset(train_data, size, split="train", frame_stride=frame_stride, cache=False)
        mean_map = tr.mean_map()
    if mean_map is None and ckpt is not None and ckpt.get("mean_map") is not None:
        mean_map = np.asarray(ckpt["mean_map"], np.float64)
    if mean_map is None:
        raise ValueError("the mean baseline needs train_data, mean_map, or a checkpoint with a stored mean map")
    return _resize_maps(np.asarray(mean_map)[None], size)[0]


def _batch(ds: AttentionDataset, idx: np.ndarray, size: tuple[int, int]
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames (B, H, W, 3), ground-truth maps (B, h, w) and fixation masks (B, h, w) of items ``idx``."""
    h, w = size
    frames = np.stack([ds.frame(int(i)) for i in idx])
    gt = np.stack([ds.map(int(i)) for i in idx]).astype(np.float64)
    fix = np.zeros(gt.shape, bool)
    for n, i in enumerate(idx):
        uv = np.round(ds.fixations[int(i)]).astype(np.int64)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        fix[n, uv[ok, 1], uv[ok, 0]] = True
    return frames, gt, fix


def _mean_metrics(parts: list[dict[str, np.ndarray]]) -> dict[str, Any]:
    """Means over frames of one predictor's per-batch metric rows (NaN-skipping), its KL-infinite share, n."""
    if not parts:
        return {k: float("nan") for k in ("kl", "cc", "nss", "sim", "auc_judd")} | {"n": 0}
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    with np.errstate(all="ignore"):
        r: dict[str, Any] = {k: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan")
                             for k, v in cat.items() if k != "kl_infinite"}
    r["kl_infinite_fraction"] = float(cat["kl_infinite"].mean())
    r["n"] = int(len(cat["kl"]))
    return r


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
        chosen = [int(i) for i in np.sort(rng.choice(len(ds), size=min(n, len(ds)), replace=False))]
    else:
        chosen = [int(i) for i in indices]
    indices = chosen
    frames = np.stack([ds.frame(i) for i in indices])
    gt = np.stack([ds.map(i) for i in indices]).astype(np.float64)
    pred = _resize_maps(predict(frames), (int(size[0]), int(size[1])))
    kl, cc = np.atleast_1d(metrics.kl_divergence(gt, pred)), np.atleast_1d(metrics.cc(gt, pred))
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
