"""The heap keeps freed memory for reuse (bulletrace.allocator): a training step of the feature-track
branch, which allocates and frees a few MiB of activations each step, stops faulting its memory in
page by page."""

import subprocess
import sys

import pytest

from bulletrace.allocator import keep_freed_memory

# Minor page faults over 4 steps of the tracks branch's training, after 2 warm-up steps.
_PROBE = """
import resource, sys
import numpy as np, torch
torch.set_num_threads(1)
if sys.argv[1] == "1":
    from bulletrace.allocator import keep_freed_memory
    assert keep_freed_memory()
from bulletrace.apps.bench_training import random_batch
from bulletrace.control.dda import DDAConfig, DDANet
from bulletrace.learning.dagger import make_optimizer, train_step
net = DDANet(DDAConfig(branch="tracks"))
opt = make_optimizer(net, 3e-4)
batch = random_batch("tracks", 32, 8, (60, 80), 475, np.random.default_rng(0))
for _ in range(2):
    train_step(net, opt, *batch, grad_clip=0.2)
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(4):
    train_step(net, opt, *batch, grad_clip=0.2)
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
"""


def _faults(apply: bool) -> int:
    out = subprocess.run([sys.executable, "-c", _PROBE, "1" if apply else "0"], capture_output=True, text=True,
                         check=True)
    return int(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(not keep_freed_memory(), reason="not glibc: the allocator's settings do not apply")
def test_a_training_step_reuses_freed_memory_instead_of_faulting_it_in_again():
    before = _faults(False)
    if before < 1000:
        pytest.skip(f"this C library's defaults fault only {before} pages in 4 steps: nothing to gain here")
    after = _faults(True)
    assert after < before / 10, f"{after} page faults in 4 steps with the heap keeping freed memory, {before} without"


def test_keep_freed_memory_is_idempotent():
    assert keep_freed_memory() == keep_freed_memory()
