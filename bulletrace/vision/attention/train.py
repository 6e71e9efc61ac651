"""Training of the attention prediction network (Pfeiffer et al. 2022).

Data, augmentation and evaluation (Table 1) live in :mod:`bulletrace.vision.attention.data`,
:mod:`~bulletrace.vision.attention.augment` and :mod:`~bulletrace.vision.attention.evaluate`;
their public names are importable from here too.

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
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from tqdm import tqdm

from bulletrace.vision.attention.augment import AugmentConfig, augment_batch
from bulletrace.vision.attention.data import (
    AttentionDataset,
    EpisodeInfo,
    list_episode_files,
    scan_episode,
    scan_episodes,
    split_train_val_laps,
)
from bulletrace.vision.attention.evaluate import (
    Predictor,
    evaluate_attention,
    format_table,
    plot_examples,
    save_results,
)
from bulletrace.vision.attention.net import (
    AttentionNet,
    AttentionNetConfig,
    kl_loss,
    load_checkpoint,
    make_checkpoint,
    normalise,
    save_checkpoint,
)

__all__ = [
    "PRESETS", "AttentionDataset", "AugmentConfig", "EpisodeInfo", "Predictor", "TrainConfig", "augment_batch",
    "evaluate_attention", "format_table", "list_episode_files", "plot_examples", "preset", "save_results",
    "scan_episode", "scan_episodes", "split_train_val_laps", "train_attention", "validation_loss",
]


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
        """The config as plain JSON types (stored with a training run)."""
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


# --------------------------------------------------------------------------- training


def _frames_to_input(frames_u8: torch.Tensor, device: torch.device) -> torch.Tensor:
    """(B, H, W, 3) uint8 -> (B, 3, H, W) float in [0, 1] on ``device`` (channels-last strides)."""
    return frames_u8.to(device).permute(0, 3, 1, 2).float().div_(255.0)


def _memory_format(channels_last: bool) -> torch.memory_format:
    return torch.channels_last if channels_last else torch.contiguous_format


def _save_atomic(obj: dict[str, Any], path: Path) -> None:
    save_checkpoint(path, obj)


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


def _resume_checkpoint(config: TrainConfig, last_path: Path, size: tuple[int, int], resume: bool,
                       say: Callable[[str], None]) -> dict[str, Any] | None:
    """The checkpoint to resume from (None: start from scratch); refuses one made otherwise."""
    if not resume:
        return None
    if not last_path.exists():
        say(f"no {last_path}: starting from scratch")
        return None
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
    return ckpt


@dataclass
class _Data:
    """The run's episodes, lap split and datasets."""

    infos: list[Any]
    train_laps: list[str]
    val_laps: list[str]
    train_set: AttentionDataset
    val_set: AttentionDataset | None

    @property
    def n_val(self) -> int:
        return len(self.val_set) if self.val_set is not None else 0

    def close(self) -> None:
        self.train_set.close()
        if self.val_set is not None:
            self.val_set.close()


def _load_data(config: TrainConfig, data: Any, ckpt: dict[str, Any] | None, size: tuple[int, int],
               say: Callable[[str], None]) -> _Data:
    """Scan the episodes, split the laps (a resumed run keeps its split), build the datasets."""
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
    common: dict[str, Any] = dict(size=size, split="train", frame_stride=config.frame_stride,
                                  subset_fraction=config.subset_fraction, seed=config.seed, cache=cache)
    d = _Data(infos, train_laps, val_laps, AttentionDataset(infos, laps=train_laps, **common),
              AttentionDataset(infos, laps=val_laps, **common) if val_laps else None)
    if len(d.train_set) == 0:
        raise ValueError("no valid training frames (no gaze inside the image?)")
    say(f"data: {len(d.train_set)} train frames ({len(train_laps)} laps), {d.n_val} val frames "
        f"({len(val_laps)} laps) at {size[0]}x{size[1]}, cache={cache}, "
        f"loaded in {time.perf_counter() - t_load:.1f} s")
    return d


@dataclass
class _Run:
    """What a training run carries from epoch to epoch (and into its checkpoints)."""

    config: TrainConfig
    model: AttentionNet
    opt: torch.optim.Optimizer
    aug_gen: torch.Generator
    mean_map: torch.Tensor
    data: _Data
    fmt: torch.memory_format
    device: torch.device
    start_epoch: int = 0
    start_step: int = 0
    best_val: float = float("inf")
    history: list[dict[str, Any]] = dataclasses.field(default_factory=list)

    def checkpoint(self, epoch: int, step: int) -> dict[str, Any]:
        d = self.data
        return make_checkpoint(
            self.model, train_config=self.config.to_dict(), optimizer=self.opt.state_dict(), epoch=epoch,
            step_in_epoch=step, best_val_loss=self.best_val, history=self.history,
            aug_rng_state=self.aug_gen.get_state(), mean_map=self.mean_map, train_laps=d.train_laps,
            val_laps=d.val_laps, data_files=[str(i.path) for i in d.infos], n_train=len(d.train_set),
            n_val=d.n_val)


def _start_run(config: TrainConfig, data: _Data, ckpt: dict[str, Any] | None, size: tuple[int, int],
               device: torch.device, last_path: Path, say: Callable[[str], None]) -> _Run:
    """The model, optimiser and augmentation generator, fresh or as the checkpoint left them."""
    model = AttentionNet(AttentionNetConfig(input_size=size), generator=torch.Generator().manual_seed(config.seed))
    if ckpt is None and config.pretrained:
        model.load_pretrained_encoder(config.pretrained)
        say(f"encoder initialised from {config.pretrained}")
    fmt = _memory_format(config.channels_last)
    cast(Any, model).to(device=device, memory_format=fmt)  # torch's stub lacks memory_format
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    aug_gen = torch.Generator().manual_seed(config.seed + 17)
    mean_map = ckpt.get("mean_map") if ckpt is not None else None
    if mean_map is None:
        mean_map = torch.from_numpy(data.train_set.mean_map(config.mean_map_max_frames, config.seed).astype(np.float32))
    run = _Run(config, model, opt, aug_gen, mean_map, data, fmt, device)
    if ckpt is not None:
        model.load_state_dict(ckpt["state_dict"])
        opt.load_state_dict(ckpt["optimizer"])
        for group in opt.param_groups:
            group["lr"] = config.lr
        aug_gen.set_state(ckpt["aug_rng_state"])
        run.start_epoch, run.start_step = int(ckpt["epoch"]), int(ckpt["step_in_epoch"])
        run.best_val, run.history = float(ckpt["best_val_loss"]), list(ckpt["history"])
        n = len(data.train_set)
        if int(ckpt["n_train"]) != n:
            if run.start_step > 0:
                raise ValueError(f"{last_path} was trained on {ckpt['n_train']} frames, the data now has {n}")
            say(f"note: the checkpoint saw {ckpt['n_train']} training frames, the data now has {n}")
    return run


def _train_epoch(run: _Run, epoch: int, last_path: Path, progress: bool) -> tuple[float, int, float, int]:
    """One epoch from its first unfinished step: (mean train KL, images, seconds, first step)."""
    config, n = run.config, len(run.data.train_set)
    steps = math.ceil(n / config.batch_size)
    run.model.train()
    order = _epoch_order(n, config.seed, epoch)
    batches = [order[k * config.batch_size:(k + 1) * config.batch_size].tolist() for k in range(steps)]
    first = run.start_step if epoch == run.start_epoch else 0
    loader = torch.utils.data.DataLoader(run.data.train_set, batch_sampler=batches[first:],
                                         num_workers=config.num_workers, persistent_workers=False)
    bar = tqdm(total=steps, initial=first, desc=f"epoch {epoch + 1}/{config.epochs}", disable=not progress,
               dynamic_ncols=True)
    aug_cfg = AugmentConfig(p=config.augment_p)
    loss_sum, images = 0.0, 0
    t_epoch = t_ckpt = time.perf_counter()
    for k, batch in enumerate(loader, start=first):
        x = _frames_to_input(batch["frame"], run.device)
        if config.augment:
            x = augment_batch(x, aug_cfg, run.aug_gen)
        x = normalise(x, tuple(run.model.config.mean), tuple(run.model.config.std)).contiguous(memory_format=run.fmt)
        loss = kl_loss(run.model(x), batch["map"].to(run.device))
        run.opt.zero_grad(set_to_none=True)
        loss.backward()
        run.opt.step()
        loss_sum += loss.item() * x.shape[0]
        images += x.shape[0]
        rate = images / max(time.perf_counter() - t_epoch, 1e-9)
        bar.set_postfix(loss=f"{loss_sum / images:.4f}", img_s=f"{rate:.1f}")
        bar.update(1)
        if config.checkpoint_every_s and time.perf_counter() - t_ckpt > config.checkpoint_every_s:
            _save_atomic(run.checkpoint(epoch, k + 1), last_path)
            t_ckpt = time.perf_counter()
    bar.close()
    return loss_sum / max(images, 1), images, time.perf_counter() - t_epoch, first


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

    ckpt = _resume_checkpoint(config, last_path, size, resume, say)
    d = _load_data(config, data, ckpt, size, say)
    run = _start_run(config, d, ckpt, size, device, last_path, say)
    run_images, run_time = 0, 0.0
    for epoch in range(run.start_epoch, config.epochs):
        train_loss, images, train_time, first = _train_epoch(run, epoch, last_path, progress)
        run_images, run_time = run_images + images, run_time + train_time
        t_val = time.perf_counter()
        val = float("nan")
        if d.val_set is not None:
            val = validation_loss(run.model, d.val_set, config.batch_size, device, config.num_workers,
                                  config.channels_last)
        val_time = time.perf_counter() - t_val
        # Without validation laps the training loss picks best.pt (said in the log).
        score = val if math.isfinite(val) else train_loss
        run.history.append({"epoch": epoch + 1, "train_loss": train_loss, "val_loss": val,
                            "images_per_s": images / max(train_time, 1e-9), "train_s": train_time,
                            "val_s": val_time, "resumed_at_step": first})
        improved = score < run.best_val
        if improved:
            run.best_val = score
        ck = run.checkpoint(epoch + 1, 0)
        _save_atomic(ck, last_path)
        if improved:
            _save_atomic(ck, best_path)
        say(f"epoch {epoch + 1}: train KL {train_loss:.4f}, val KL {val:.4f}"
            f"{'' if d.val_set else ' (no val laps: best by train loss)'}, "
            f"{images / max(train_time, 1e-9):.1f} img/s, train {train_time:.0f} s, val {val_time:.0f} s"
            f"{' (best)' if improved else ''}")
        (out / "history.json").write_text(json.dumps(run.history, indent=1))
    d.close()
    return {"best_val_loss": run.best_val, "history": run.history,
            "images_per_s": run_images / run_time if run_time > 0 else float("nan"),
            "n_train": len(d.train_set), "n_val": d.n_val, "train_laps": d.train_laps, "val_laps": d.val_laps,
            "best_path": str(best_path), "last_path": str(last_path)}
