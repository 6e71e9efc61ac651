"""The heap keeps freed memory for reuse (bulletrace.pool.allocator): a training step of the feature-track
branch, which allocates and frees a few MiB of activations each step, faults its memory in at least
fourfold less often; BULLETRACE_HEAP=default leaves glibc's defaults."""

import pytest

from bulletrace.bench.allocator import step_in_fresh_process
from bulletrace.pool.allocator import OPT_OUT_ENV, glibc_mallopt, keep_freed_memory


@pytest.mark.skipif(glibc_mallopt() is None, reason="not glibc: the allocator's settings do not apply")
def test_a_training_step_reuses_freed_memory_instead_of_faulting_it_in_again():
    # Measured here: 2 800-8 800 faults a step with glibc's defaults, 0-280 keeping freed memory
    # (0-560 with fewer warm-up steps under CI's load): a fourfold fall is the test's margin.
    before = step_in_fresh_process("tracks", keep_freed=False, steps=5, warmup=5)["faults"]
    if before < 250:
        pytest.skip(f"this C library's defaults fault only {before:.0f} pages a step: nothing to gain here")
    after = step_in_fresh_process("tracks", keep_freed=True, steps=5, warmup=5)["faults"]
    assert after < before / 4, f"{after:.0f} page faults a step keeping freed memory, {before:.0f} without"


def test_the_opt_out_leaves_the_heap_alone(monkeypatch):
    monkeypatch.setenv(OPT_OUT_ENV, "default")
    assert keep_freed_memory() is False
