"""The DDA controller's training step, per branch, as DAgger runs it (``bulletrace bench --only training``).

Each branch's network at the CPU preset's settings (:func:`bulletrace.learning.dagger_config.preset_config`)
takes DAgger's own step (:func:`bulletrace.learning.training.train_step` with its optimiser) on
batches of the preset's size whose shapes are :class:`~bulletrace.learning.dagger_data.DaggerData`'s
(random values: the arithmetic does not depend on them; the visual windows repeat frames as a
flight's do, :func:`window_frames`). Beside it, the same network computed as its modules are
declared (each temporal convolution a ``Conv1d``, PointNet's last layer on every point, every step
of every window embedded, the image branch's stacked frames in the default NCHW layout) with Adam
unfused: what a step cost before the visual windows were fused; and, for the image branch, the
step now with its front in
bfloat16 (DAgger's ``train_precision: bfloat16``). They alternate step by step, so the host's drift
(up to 2x over minutes here) falls on all alike.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from bulletrace.types import BRANCHES

if TYPE_CHECKING:
    from bulletrace.control.dda_inputs import FrameWindows

Batch = tuple[torch.Tensor, "FrameWindows | torch.Tensor | None", torch.Tensor]  # (state, visual, label)


def window_frames(batch: int, history: int, rng: np.random.Generator, net_hz: float = 25.0,
                  camera_hz: float = 15.0) -> np.ndarray:
    """(B, H) frame ids of B windows as a flight records them: each row the latest camera frame at
    that network tick (so a window repeats frames: ~5 distinct of 8 at 25 / 15 Hz), each window at a
    random phase and from its own frames, as in a shuffled batch.
    """
    ticks = rng.integers(0, 10_000, batch)[:, None] + np.arange(history)
    f = np.floor(ticks * camera_hz / net_hz).astype(np.int64)
    return f - f[:, :1] + (np.arange(batch) * (history + 1))[:, None]


def random_batch(branch: str, batch: int, history: int, image_size: Sequence[int], attention_dim: int,
                 rng: np.random.Generator) -> Batch:
    """(state, visual, label) of a batch shaped as DaggerData.batch makes it (the visual windows a
    :class:`~bulletrace.control.dda_inputs.FrameWindows` over :func:`window_frames`), random values.
    """
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.control.dda_inputs import FrameWindows

    state = torch.from_numpy(rng.standard_normal((batch, history, 30), dtype=np.float32))
    ids = window_frames(batch, history, rng)
    n = int(ids.max()) + 1
    visual = {"tracks": lambda: torch.from_numpy(rng.standard_normal((n, 40, 5), dtype=np.float32)),
              "attention": lambda: torch.from_numpy(rng.standard_normal((n, attention_dim), dtype=np.float32)),
              "image": lambda: torch.from_numpy(rng.integers(0, 256, (n, *image_size, 3), dtype=np.uint8)),
              "none": lambda: None}[branch]()
    label = torch.from_numpy(rng.standard_normal((batch, 4), dtype=np.float32))
    return state, None if visual is None else FrameWindows.select(visual.numpy(), ids), label


def spelled_out(batch: Batch) -> Batch:
    """``batch`` with its visual windows spelled out step by step (B, H, ...), as before they were fused."""
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.control.dda_inputs import FrameWindows

    state, visual, label = batch
    return state, visual.full() if isinstance(visual, FrameWindows) else visual, label


def as_declared(net: Any) -> Any:
    """``net`` with its temporal branches and PointNet computing through their modules in turn and
    its image branch on frames in the default layout (instance attributes: this network only);
    feed it :func:`spelled_out` batches.
    """
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.control.dda import ImageBranch, PointNet, TemporalBranch

    def temporal(m: TemporalBranch) -> Callable[[torch.Tensor], torch.Tensor]:
        return lambda x: m.dense(m.conv(x.transpose(1, 2)))

    def pointnet(m: PointNet) -> Callable[[torch.Tensor], torch.Tensor]:
        return lambda x: m.net(x.transpose(1, 2)).mean(dim=2)

    def image(m: ImageBranch) -> Callable[..., torch.Tensor]:
        def forward(x: torch.Tensor, bfloat16: bool = False) -> torch.Tensor:
            assert not bfloat16, "the reference computes in float32"
            return m.net(x.contiguous())  # the stacked frames in the default layout (NCHW)

        return forward

    for m in net.modules():
        if isinstance(m, ImageBranch):
            setattr(m, "forward", image(m))  # noqa: B010
        elif isinstance(m, TemporalBranch):
            setattr(m, "forward", temporal(m))  # noqa: B010  (an instance attribute, not the class's method)
        elif isinstance(m, PointNet):
            setattr(m, "forward", pointnet(m))  # noqa: B010
    return net


def bench_training(steps: int = 40, passes: int = 3, warmup: int = 10) -> dict:
    """Median ms per training step and samples per second, per branch, on one thread per core this
    process may use (one, as the tool pins it; DAgger trains on every core); ``*_reference``: the
    same step as declared, unfused; ``image_ms_per_step_bfloat16``: the image branch's step
    with its front in bfloat16 (module docstring).
    """
    threads = torch.get_num_threads()
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    torch.set_num_threads(cores)  # more threads than cores spin against each other
    try:
        return _bench(steps, passes, warmup)
    finally:
        torch.set_num_threads(threads)


def _kinds(branch: str) -> list[tuple[str, str, bool]]:
    """(key suffix, precision, as declared) of the steps timed for ``branch``: now, as declared,
    and (image branch) now with ``train_precision: bfloat16``.
    """
    kinds = [("", "float32", False), ("_reference", "float32", True)]
    return kinds + ([("_bfloat16", "bfloat16", False)] if branch == "image" else [])


def _bench(steps: int, passes: int, warmup: int) -> dict:
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.control.dda import DDANet
    from bulletrace.learning.dagger_config import preset_config
    from bulletrace.learning.training import make_optimizer, train_step

    runs: dict[str, tuple[list[tuple[DDANet, torch.optim.Optimizer]], list[list[Batch]], float]] = {}
    for branch in BRANCHES:
        # the attention checkpoint is only named (the step trains on stored features, not frames)
        cfg = preset_config("cpu", branch, attention="models/attention_net.pt")
        rng = np.random.default_rng(0)
        batches = [random_batch(branch, cfg.batch_size, cfg.net.history, cfg.net.image_size,
                          cfg.net.attention_dim, rng) for _ in range(4)]
        nets: list[tuple[DDANet, torch.optim.Optimizer]] = []
        for _, _, reference in _kinds(branch):
            torch.manual_seed(0)
            net = DDANet(cfg.net)
            net.train()
            opt = torch.optim.Adam(net.parameters(), lr=cfg.lr) if reference else make_optimizer(net, cfg.lr)
            nets.append((as_declared(net) if reference else net, opt))
        forms = [[spelled_out(b) for b in batches] if reference else batches for _, _, reference in _kinds(branch)]
        runs[branch] = (nets, forms, cfg.grad_clip)
    times: dict[str, list[list[float]]] = {b: [[] for _ in _kinds(b)] for b in BRANCHES}
    for p in range(passes):
        for branch, (nets, forms, clip) in runs.items():
            for k in range(steps + (warmup if p == 0 else 0)):
                for which, (net, opt) in enumerate(nets):
                    t = time.perf_counter()
                    state, visual, label = forms[which][k % len(forms[which])]
                    train_step(net, opt, state, visual, label, clip, _kinds(branch)[which][1])
                    if p > 0 or k >= warmup:
                        times[branch][which].append(time.perf_counter() - t)
    out: dict = {"threads": torch.get_num_threads(), "steps": steps * passes,
                 "batch_size": preset_config("cpu", "none").batch_size}
    for branch in BRANCHES:
        ms = {suffix: 1e3 * float(np.median(t)) for (suffix, _, _), t in zip(_kinds(branch), times[branch])}
        for suffix, v in ms.items():
            out[f"{branch}_ms_per_step{suffix}"] = v
        out[f"{branch}_samples_per_s"] = 1e3 * out["batch_size"] / ms[""]
        out[f"{branch}_speedup"] = ms["_reference"] / ms[""]
        if "_bfloat16" in ms:
            out[f"{branch}_bfloat16_speedup"] = ms[""] / ms["_bfloat16"]
    return out
