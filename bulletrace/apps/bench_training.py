"""The DDA controller's training step, per branch, as DAgger runs it (``tools/bench.py --only training``).

Each branch's network at the CPU preset's settings (:func:`bulletrace.learning.dagger.preset_config`)
takes DAgger's own step (:func:`bulletrace.learning.dagger.train_step` with its optimiser) on
batches of the preset's size whose shapes are :class:`~bulletrace.learning.dagger_data.DaggerData`'s
(random values: the arithmetic does not depend on them). Beside it, the same network computed as
its modules are declared (each temporal convolution a ``Conv1d``, PointNet's last layer on every
point) with Adam unfused: what a step cost before issue 23. The two alternate step by step, so
the host's drift (up to 2x over minutes here) falls on both alike.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from bulletrace.types import BRANCHES


def _batch(branch: str, batch: int, history: int, image_size: tuple[int, int], attention_dim: int,
           rng: np.random.Generator) -> tuple:
    import torch

    state = torch.from_numpy(rng.standard_normal((batch, history, 30), dtype=np.float32))
    visual = {"tracks": lambda: torch.from_numpy(rng.standard_normal((batch, history, 40, 5), dtype=np.float32)),
              "attention": lambda: torch.from_numpy(rng.standard_normal((batch, history, attention_dim),
                                                                        dtype=np.float32)),
              "image": lambda: torch.from_numpy(rng.integers(0, 256, (batch, history, *image_size, 3), dtype=np.uint8)),
              "none": lambda: None}[branch]()
    label = torch.from_numpy(rng.standard_normal((batch, 4), dtype=np.float32))
    return state, visual, label


def as_declared(net: Any) -> Any:
    """``net`` with its temporal branches and PointNet computing through their modules in turn
    (instance attributes: this network only).
    """
    from bulletrace.control.dda import PointNet, TemporalBranch

    for m in net.modules():
        if isinstance(m, TemporalBranch):
            m.forward = lambda x, m=m: m.dense(m.conv(x.transpose(1, 2)))
        elif isinstance(m, PointNet):
            m.forward = lambda x, m=m: m.net(x.transpose(1, 2)).mean(dim=2)
    return net


def bench_training(steps: int = 40, passes: int = 3, warmup: int = 10) -> dict:
    """Median ms per training step and samples per second, per branch, on this process's threads;
    ``*_reference``: the same step as declared, before issue 23 (module docstring).
    """
    import torch

    from bulletrace.control.dda import DDANet
    from bulletrace.learning.dagger import make_optimizer, preset_config, train_step

    runs: dict[str, list] = {}
    for branch in BRANCHES:
        # the attention checkpoint is only named (the step trains on stored features, not frames)
        cfg = preset_config("cpu", branch, attention="models/attention_net.pt")
        rng = np.random.default_rng(0)
        batches = [_batch(branch, cfg.batch_size, cfg.net.history, tuple(cfg.net.image_size),
                          cfg.net.attention_dim, rng) for _ in range(4)]
        pair = []
        for reference in (False, True):
            torch.manual_seed(0)
            net = DDANet(cfg.net)
            net.train()
            opt = torch.optim.Adam(net.parameters(), lr=cfg.lr) if reference else make_optimizer(net, cfg.lr)
            pair.append((as_declared(net) if reference else net, opt))
        runs[branch] = [pair, batches, cfg]
    times: dict[str, list[list[float]]] = {b: [[], []] for b in BRANCHES}
    for p in range(passes):
        for branch, (pair, batches, cfg) in runs.items():
            for k in range(steps + (warmup if p == 0 else 0)):
                for which, (net, opt) in enumerate(pair):
                    t = time.perf_counter()
                    train_step(net, opt, *batches[k % len(batches)], cfg.grad_clip)
                    if p > 0 or k >= warmup:
                        times[branch][which].append(time.perf_counter() - t)
    out: dict = {"threads": torch.get_num_threads(), "steps": steps * passes,
                 "batch_size": preset_config("cpu", "none").batch_size}
    for branch in BRANCHES:
        ms, ref = (1e3 * float(np.median(t)) for t in times[branch])
        out[f"{branch}_ms_per_step"] = ms
        out[f"{branch}_ms_per_step_reference"] = ref
        out[f"{branch}_samples_per_s"] = 1e3 * out["batch_size"] / ms
        out[f"{branch}_speedup"] = ref / ms
    return out
