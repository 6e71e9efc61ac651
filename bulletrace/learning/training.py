"""DAgger's training: the optimiser, one step on a batch, a round's epochs (resumable), the loss.

:func:`train_epochs` is step 3 of a round (:mod:`bulletrace.learning.dagger`): epochs over every
sample so far, shuffled by a generator seeded from the run's seed, the round and the epoch (so a
resumed run draws the same batches), a checkpoint of network and optimiser after each epoch.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from tqdm import tqdm

from bulletrace.control.dda import DDANet
from bulletrace.control.dda_inputs import FrameWindows
from bulletrace.files import load_checkpoint_object
from bulletrace.learning.dagger_data import DaggerData

if TYPE_CHECKING:
    from bulletrace.learning.dagger_config import DaggerConfig


def import_optimiser() -> None:
    """Import what torch's first optimiser imports (``torch._dynamo``, ~1.5 s, which
    ``torch.optim`` loads on first use): before the flights, while the pool's forkserver imports
    too, rather than on the first round's training time.
    """
    import torch._dynamo  # noqa: F401


def make_optimizer(net: DDANet, lr: float) -> torch.optim.Optimizer:
    """DAgger's optimiser: Adam at ``lr``, fused (one kernel over all parameters: the same update,
    a third of the unfused optimiser's time on this network).
    """
    return torch.optim.Adam(net.parameters(), lr=lr, fused=True)


def train_step(net: DDANet, opt: torch.optim.Optimizer, state: torch.Tensor,
               visual: torch.Tensor | FrameWindows | None, label: torch.Tensor, grad_clip: float,
               precision: str = "float32") -> float:
    """One step on a batch: MSE of the normalised command (``label`` in physical units, (B, 4)),
    gradients clipped to ±``grad_clip`` element-wise; returns the batch's loss. ``precision``: one
    of :data:`~bulletrace.control.dda.PRECISIONS` (:meth:`DDANet.forward`).
    """
    pred = net(state, visual, precision)
    loss = torch.mean((pred - (label - net.out_mean) / net.out_std) ** 2)
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_value_(net.parameters(), grad_clip)
    opt.step()
    return float(loss.detach())


def train_epochs(net: DDANet, data: DaggerData, cfg: DaggerConfig, r: int, state_path: Path,
                 progress: bool) -> dict[str, Any]:
    """Train round ``r``'s ``cfg.epochs[r]`` epochs of ``cfg.batch_size`` samples a step (at most
    ``cfg.max_samples_per_epoch`` an epoch), resuming from ``state_path`` when it holds this round;
    returns the round's loss record (per epoch: train and validation MSE of the normalised command,
    and the validation samples it was taken on: :func:`validation_rows` in the training's precision
    before the round's last epoch, every validation sample in float32 at the last; the round's
    ``val_loss`` is the last epoch's).
    """
    opt = make_optimizer(net, cfg.lr)
    start, history = 0, []
    if state_path.exists():
        st, _ = load_checkpoint_object(state_path, "a training round's resume state (.pt)")
        if st["round"] == r:
            net.load_state_dict(st["net"])
            opt.load_state_dict(st["opt"])
            start, history = int(st["epoch"]), list(st["history"])
    train_idx, val_idx = data.samples(split="train"), data.samples(split="val")
    val_early = validation_rows(val_idx, cfg.val_samples_per_epoch, cfg.seed, r)
    for epoch in range(start, cfg.epochs[r]):
        rng = np.random.default_rng([cfg.seed, r, epoch])
        order = rng.permutation(train_idx)
        if cfg.max_samples_per_epoch and len(order) > cfg.max_samples_per_epoch:
            order = order[: cfg.max_samples_per_epoch]
        net.train()
        total, n = 0.0, 0
        batches = range(0, len(order), cfg.batch_size)
        for b in tqdm(batches, desc=f"round {r} epoch {epoch + 1}/{cfg.epochs[r]}", leave=False,
                      disable=not progress):
            state, visual, label = data.batch(order[b:b + cfg.batch_size])
            total += train_step(net, opt, state, visual, label, cfg.grad_clip, cfg.train_precision) * len(label)
            n += len(label)
        last = epoch == cfg.epochs[r] - 1  # the round's loss: every sample, in float32 (as it flies)
        val, precision = (val_idx, "float32") if last else (val_early, cfg.train_precision)
        history.append({"epoch": epoch + 1, "train_loss": total / max(n, 1),
                        "val_loss": evaluate_loss(net, data, val, precision=precision),
                        "val_samples": len(val)})
        torch.save({"round": r, "epoch": epoch + 1, "net": net.state_dict(), "opt": opt.state_dict(),
                    "history": history}, state_path.with_suffix(".tmp"))
        state_path.with_suffix(".tmp").replace(state_path)
    return {"epochs": history, "train_loss": history[-1]["train_loss"] if history else None,
            "val_loss": history[-1]["val_loss"] if history else None}


def validation_rows(val_idx: np.ndarray, n: int, seed: int, r: int) -> np.ndarray:
    """The validation samples round ``r``'s epochs before its last are scored on: all of ``val_idx``
    when ``n`` is 0 or they are no more than ``n``, else ``n`` of them without replacement, drawn
    from a generator seeded by (``seed``, ``r``) (the same rows in every epoch of the round and in a
    resumed run), in ``val_idx``'s order. Validation only reports: it changes no weight.
    """
    if n == 0 or len(val_idx) <= n:
        return val_idx
    keep = np.random.default_rng([seed, r, 0x7A1]).choice(len(val_idx), n, replace=False)
    return val_idx[np.sort(keep)]


@torch.no_grad()
def evaluate_loss(net: DDANet, data: DaggerData, idx: np.ndarray, batch: int = 256,
                  precision: str = "float32") -> float | None:
    """Mean squared error of the normalised command over samples ``idx`` (None when empty), the
    network computing in ``precision`` (between epochs, the training's: for the image branch in
    bfloat16, on round 0's 972 validation samples, ~0.6 of float32's time and the loss 3e-4 above
    float32's, relative).
    """
    if len(idx) == 0:
        return None
    net.eval()
    total = 0.0
    for b in range(0, len(idx), batch):
        state, visual, label = data.batch(idx[b:b + batch])
        total += float(torch.sum((net(state, visual, precision) - (label - net.out_mean) / net.out_std) ** 2)) / 4
    return total / len(idx)
