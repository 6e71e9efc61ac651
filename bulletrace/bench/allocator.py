"""The heap's settings against glibc's defaults on a training step (``bulletrace bench --only allocator``).

Each measurement is a fresh Python process (the allocator's settings are the process's, made once):
one branch's DAgger training step (:func:`bulletrace.learning.training.train_step`, the CPU preset's
batch, one thread) with glibc's defaults or with :func:`bulletrace.pool.allocator.keep_freed_memory`,
its median ms per step and its minor page faults per step. The two kinds alternate, so that the
host's drift falls on both alike.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np

from bulletrace.pool.allocator import OPT_OUT_ENV, glibc_mallopt

_STEP = """
import json, resource, sys, time
import numpy as np, torch
torch.set_num_threads(1)
branch, apply, warmup, steps = sys.argv[1], sys.argv[2] == "1", int(sys.argv[3]), int(sys.argv[4])
if apply:
    from bulletrace.pool.allocator import keep_freed_memory
    assert keep_freed_memory()
from bulletrace.bench.training import random_batch
from bulletrace.control.dda import DDANet
from bulletrace.learning.dagger_config import preset_config
from bulletrace.learning.training import make_optimizer, train_step
# the attention checkpoint is only named (the step trains on stored features, not frames)
cfg = preset_config("cpu", branch, attention="models/attention_net.pt")
net = DDANet(cfg.net)
opt = make_optimizer(net, cfg.lr)
batch = random_batch(branch, cfg.batch_size, cfg.net.history, cfg.net.image_size, cfg.net.attention_dim,
                     np.random.default_rng(0))
for _ in range(warmup):
    train_step(net, opt, *batch, grad_clip=cfg.grad_clip)
f0, times = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, []
for _ in range(steps):
    t = time.perf_counter()
    train_step(net, opt, *batch, grad_clip=cfg.grad_clip)
    times.append(time.perf_counter() - t)
faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
print(json.dumps({"ms": 1e3 * sorted(times)[len(times) // 2], "faults": faults / steps}))
"""


def step_in_fresh_process(branch: str, keep_freed: bool, steps: int = 40, warmup: int = 5) -> dict[str, float]:
    """``{"ms": median ms per step, "faults": minor page faults per step}`` of ``branch``'s training
    step in a new Python process, with the heap's settings (``keep_freed``) or glibc's defaults.
    """
    env = {k: v for k, v in os.environ.items() if k != OPT_OUT_ENV}
    out = subprocess.run([sys.executable, "-c", _STEP, branch, "1" if keep_freed else "0", str(warmup), str(steps)],
                         capture_output=True, text=True, check=True, env=env)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def bench_allocator(branches: tuple[str, ...] = ("tracks", "attention", "image"), passes: int = 3) -> dict:
    """Per branch: median over ``passes`` alternating pairs of processes of the ms and faults per step,
    with glibc's defaults (``*_default``) and with the heap keeping freed memory (``*_keep_freed``).
    """
    if glibc_mallopt() is None:
        return {"applies": False}
    out: dict[str, float | bool] = {"applies": True}
    for branch in branches:
        runs: dict[str, list[dict[str, float]]] = {"default": [], "keep_freed": []}
        for _ in range(passes):
            runs["default"].append(step_in_fresh_process(branch, False, steps=12 if branch == "image" else 40))
            runs["keep_freed"].append(step_in_fresh_process(branch, True, steps=12 if branch == "image" else 40))
        for kind, rs in runs.items():
            out[f"{branch}_ms_per_step_{kind}"] = float(np.median([r["ms"] for r in rs]))
            out[f"{branch}_faults_per_step_{kind}"] = float(np.median([r["faults"] for r in rs]))
        out[f"{branch}_speedup"] = out[f"{branch}_ms_per_step_default"] / out[f"{branch}_ms_per_step_keep_freed"]
    return out
