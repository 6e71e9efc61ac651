"""The arithmetic floor of the attention encoder on one core (``bulletrace bench --only floor``).

The attention tick is the encoder's convolutions (ResNet-18's stem, layer1 and layer2). Their
multiply-accumulates are counted here from the network itself (forward hooks on every Conv2d
and Linear, at each input size), and one core's float32 rate is measured on dense products it
runs well (square matrix products in PyTorch and in ONNX Runtime, one thread; the best of them).
``2 · MACs / rate`` is then an empirical floor for a direct float32 convolution: a measured rate,
not the core's datasheet peak, so it moves with the host. Beside it, the encoder as the
controllers run it (ONNX Runtime, float32, folded BatchNorm), in the same run.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np


def count_macs(module: Any, x: Any) -> int:
    """Multiply-accumulates of ``module(x)`` in its Conv2d and Linear layers (one forward pass)."""
    import torch
    from torch import nn

    total = 0

    def hook(m: nn.Module, inputs: tuple[torch.Tensor, ...], out: torch.Tensor) -> None:
        nonlocal total
        if isinstance(m, nn.Conv2d):
            k = m.kernel_size[0] * m.kernel_size[1] * (m.in_channels // m.groups)
            total += int(out.numel()) * k
        elif isinstance(m, nn.Linear):
            total += int(out.numel()) * m.in_features

    handles = [m.register_forward_hook(hook) for m in module.modules() if isinstance(m, (nn.Conv2d, nn.Linear))]
    try:
        with torch.inference_mode():
            module(x)
    finally:
        for h in handles:
            h.remove()
    return total


def gemm_gflops(sizes: tuple[int, ...] = (512, 1024, 2048), repeats: int = 5) -> dict[str, float]:
    """float32 GFLOP/s of square matrix products on the current threads, best of ``repeats``: in
    PyTorch (``torch_*``) and, when installed, in ONNX Runtime (``onnxruntime_*``: its own GEMM,
    the kernels its convolutions run on).
    """
    import torch
    from torch import nn

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.vision.inference import OrtForward, onnxruntime_available

    out = {}
    g = torch.Generator().manual_seed(0)
    for n in sizes:
        a, b = torch.rand(n, n, generator=g), torch.rand(n, n, generator=g)
        products: dict[str, Callable[[], Any]] = {"torch": partial(torch.mm, a, b)}
        if onnxruntime_available():
            dense = nn.Linear(n, n, bias=False)
            products["onnxruntime"] = partial(OrtForward(dense, a), a)
        for name, product in products.items():
            product()
            best = min(_timed(product) for _ in range(repeats))
            out[f"gemm_gflops_{name}_{n}"] = 2 * n ** 3 / best / 1e9
    return out


def _timed(fn: Any) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def bench_floor(frames: int = 20) -> dict:
    """The encoder's MACs per frame, one core's float32 GEMM rate, the floor they make, and the
    encoder in ONNX Runtime (float32) beside it, per input size (module doc).
    """
    import torch

    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.vision.attention.encoder import AttentionEncoder
    from bulletrace.vision.attention.net import AttentionNet, AttentionNetConfig
    from bulletrace.vision.inference import onnxruntime_available

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        out: dict[str, Any] = gemm_gflops()
        rate = max(out.values())
        out["gemm_gflops_best"] = rate
        rng = np.random.default_rng(0)
        runtime = "onnxruntime" if onnxruntime_available() else "torch"
        out["encoder_runtime"] = runtime
        for size in ((150, 200), (300, 400)):
            h, w = size
            net = AttentionNet(AttentionNetConfig(input_size=size)).eval()
            macs = count_macs(net.encoder, torch.zeros(1, 3, h, w))
            floor_ms = 2 * macs / (rate * 1e9) * 1e3
            enc = AttentionEncoder(net, runtime=runtime)
            frame = rng.integers(0, 255, (1, h, w, 3), dtype=np.uint8)
            encode = partial(enc, frame)
            encode()
            ms = 1e3 * float(np.median([_timed(encode) for _ in range(frames)]))
            out[f"encoder_gmac_input_{h}x{w}"] = macs / 1e9
            out[f"encoder_floor_ms_input_{h}x{w}"] = floor_ms
            out[f"encoder_ms_input_{h}x{w}"] = ms
            out[f"encoder_share_of_floor_input_{h}x{w}"] = floor_ms / ms
        return out
    finally:
        torch.set_num_threads(threads)
