"""The heap keeps freed memory for reuse (bulletrace.allocator): a training step of the feature-track
branch, which allocates and frees a few MiB of activations each step, stops faulting its memory in
page by page; BULLETRACE_HEAP=default leaves glibc's defaults."""

import pytest

from bulletrace.allocator import OPT_OUT_ENV, glibc_mallopt, keep_freed_memory
from bulletrace.apps.bench_allocator import step_in_fresh_process


@pytest.mark.skipif(glibc_mallopt() is None, reason="not glibc: the allocator's settings do not apply")
def test_a_training_step_reuses_freed_memory_instead_of_faulting_it_in_again():
    before = step_in_fresh_process("tracks", keep_freed=False, steps=4, warmup=2)["faults"]
    if before < 250:
        pytest.skip(f"this C library's defaults fault only {before:.0f} pages a step: nothing to gain here")
    after = step_in_fresh_process("tracks", keep_freed=True, steps=4, warmup=2)["faults"]
    assert after < before / 10, f"{after:.0f} page faults a step keeping freed memory, {before:.0f} without"


def test_the_opt_out_leaves_the_heap_alone(monkeypatch):
    monkeypatch.setenv(OPT_OUT_ENV, "default")
    assert keep_freed_memory() is False
