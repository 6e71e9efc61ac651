"""The image branch's training step with its stacked frames channels-last (DAgger's step) against
the default NCHW layout, the same fused Adam for both, alternating step by step, one core (ad hoc,
2026-12-21; docs/bench.md, "Run 4"):

    OMP_NUM_THREADS=1 taskset -c 1 python docs/bench/layout_2026-12-21/layout.py \
        > docs/bench/layout_2026-12-21/layout.json
"""

import json
import time

import numpy as np
import torch

from bulletrace.bench.training import as_declared, random_batch, spelled_out
from bulletrace.control.dda import DDANet
from bulletrace.learning.cpu import cpu_flags
from bulletrace.learning.dagger_config import preset_config
from bulletrace.learning.training import make_optimizer, train_step

torch.set_num_threads(1)
cfg = preset_config("cpu", "image")
nets, opts = [], []
for nchw in (False, True):
    torch.manual_seed(0)
    net = DDANet(cfg.net)
    nets.append(as_declared(net) if nchw else net)  # for the image branch: the NCHW layout only
    opts.append(make_optimizer(net, cfg.lr))
rng = np.random.default_rng(1)
batches = [random_batch("image", cfg.batch_size, cfg.net.history, cfg.net.image_size, cfg.net.attention_dim, rng)
           for _ in range(4)]
runs = []
for _ in range(3):  # three runs of 60 alternating steps, the first 10 of each untimed
    ms: list[list[float]] = [[], []]
    for k in range(60):
        for i in (0, 1):
            b = batches[k % 4] if i == 0 else spelled_out(batches[k % 4])
            t = time.perf_counter()
            train_step(nets[i], opts[i], *b, cfg.grad_clip)
            ms[i].append((time.perf_counter() - t) * 1e3)
    runs.append({"channels_last_ms_median": float(np.median(ms[0][10:])),
                 "nchw_ms_median": float(np.median(ms[1][10:]))})
flags = cpu_flags() or frozenset()
print(json.dumps({"image_size": list(cfg.net.image_size), "batch_size": cfg.batch_size, "steps_timed_per_run": 50,
                  "runs": runs, "avx512f": "avx512f" in flags, "avx2": "avx2" in flags}, indent=1))
