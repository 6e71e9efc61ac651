"""Where a frozen network runs at flight time: PyTorch eager, or ONNX Runtime (the faster on a CPU
for the attention encoder).

Training stays in PyTorch; a front end's frozen network (the attention encoder) may run its
forward pass in ONNX Runtime instead, which measured 6–9 % faster than PyTorch eager (folded
BatchNorm, channels-last) for the encoder on one quiet core of this machine: 15.1 against 16.5 ms a
frame at 150×200 (`bulletrace bench --only attention`, `docs/bench.md`). The outputs agree
within float rounding (``tests/test_inference.py`` compares them at 1e-4).

``runtime``: ``"torch"``; ``"onnxruntime"`` (the optional extra ``pip install
'bulletrace[onnx]'``: ``onnxruntime`` and ``onnx``, which the exporter needs); ``"onnxruntime-int8"``:
the same model quantised to 8 bits (ONNX Runtime's static quantisation: int8 weights per output
channel, uint8 activations calibrated on the caller's example inputs), opt-in because its outputs
are not float32's (the attention encoder's features within ~1 % relative, measured in
``docs/bench.md``); or ``"auto"`` (the default): ONNX Runtime (float32) when it is installed, else
PyTorch. Asking for an ONNX Runtime without it installed falls back to PyTorch with one line on
stderr. The exported model (and its 8-bit version) is cached by the weights' and the input shape's
hash under ``$BULLETRACE_CACHE/onnx`` (default ``~/.cache/bulletrace/onnx``), written to a temporary
name and renamed, with the SHA-256 of its bytes beside it (``.sha256``): a cached file that does not
match is said in one line and exported again.
"""

from __future__ import annotations

import hashlib
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torch import nn

from bulletrace.files import atomic_output, cache_root, write_text_atomic

RUNTIMES = ("auto", "torch", "onnxruntime", "onnxruntime-int8")
_WARNED: set[str] = set()


def onnxruntime_available() -> bool:
    """Whether ONNX Runtime and the ONNX exporter's package are importable."""
    try:
        import onnx  # noqa: F401
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


def resolve_runtime(runtime: str) -> str:
    """The runtime that runs for a requested ``runtime`` (see the module doc); ValueError if unknown."""
    if runtime not in RUNTIMES:
        raise ValueError(f"inference runtime {runtime!r}: expected one of {', '.join(RUNTIMES)}")
    if runtime == "torch":
        return "torch"
    if onnxruntime_available():
        return "onnxruntime-int8" if runtime == "onnxruntime-int8" else "onnxruntime"
    if runtime != "auto" and "missing" not in _WARNED:
        _WARNED.add("missing")
        print("bulletrace: ONNX Runtime is not installed (pip install 'bulletrace[onnx]'): the network runs "
              "in PyTorch", file=sys.stderr)
    return "torch"


def _cache_dir() -> Path:

    return cache_root() / "onnx"


def _module_hash(module: nn.Module, shape: tuple) -> str:
    """SHA-256 of a module's parameters and buffers (names, shapes, values), the input shape and torch's version."""
    h = hashlib.sha256(f"{torch.__version__}|{shape}|{type(module).__name__}".encode())
    for name, t in sorted(module.state_dict().items()):
        t = t.detach().cpu().contiguous()
        h.update(name.encode())
        h.update(str(tuple(t.shape)).encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def _cached_bytes(path: Path, make: Callable[[Path], None]) -> bytes:
    """The bytes of cached file ``path``, made by ``make(temporary path)`` when missing or damaged.

    Written to a temporary name and renamed, with its SHA-256 beside it (``.sha256``); a cached
    file that does not match is said in one line and made again.
    """
    check = path.with_suffix(".sha256")
    if path.exists():
        data = path.read_bytes()
        if check.exists() and check.read_text().strip() == hashlib.sha256(data).hexdigest():
            return data
        print(f"bulletrace: {path}: the cached ONNX export does not match its checksum: exported again",
              file=sys.stderr)
    with atomic_output(path, path.suffix) as tmp:
        make(tmp)
        data = tmp.read_bytes()
    write_text_atomic(check, hashlib.sha256(data).hexdigest() + "\n")
    return data


def _as_tuple(example: torch.Tensor | tuple[torch.Tensor, ...]) -> tuple[torch.Tensor, ...]:
    return example if isinstance(example, tuple) else (example,)


def input_names(n: int) -> list[str]:
    """ONNX input names for ``n`` inputs: ``x`` for one (as :func:`quantize_onnx` reads), else x0, x1 and so on."""
    return ["x"] if n == 1 else [f"x{i}" for i in range(n)]


def export_onnx(module: nn.Module, example: torch.Tensor | tuple[torch.Tensor, ...]) -> bytes:
    """The ONNX model (bytes) of ``module`` (eval mode) for inputs of ``example``'s shapes and dtypes
    (one tensor, or a tuple of the forward's positional inputs), cached.
    """
    examples = _as_tuple(example)
    key = tuple((tuple(x.shape), str(x.dtype)) for x in examples) if len(examples) > 1 else tuple(examples[0].shape)

    def make(tmp: Path) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the exporter's notices about its own future are not the user's business
            torch.onnx.export(module.eval(), tuple(x.contiguous() for x in examples), str(tmp),
                              input_names=input_names(len(examples)), output_names=["y"], dynamo=False,
                              opset_version=17)

    return _cached_bytes(_cache_dir() / f"{_module_hash(module, key)}.onnx", make)


def quantize_onnx(model: bytes, calibration: list[np.ndarray]) -> bytes:
    """``model`` (ONNX bytes, one input ``x``) quantised to 8 bits, calibrated on ``calibration``
    (float32 inputs of its shape), cached by both's hash: QDQ format, int8 weights per output
    channel, uint8 activations from the calibration's min-max ranges.
    """
    import tempfile

    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quant_pre_process,
        quantize_static,
    )

    h = hashlib.sha256(model)
    for x in calibration:
        h.update(np.ascontiguousarray(x, dtype=np.float32).tobytes())

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self.inputs = iter(calibration)

        def get_next(self) -> dict[str, np.ndarray] | None:
            x = next(self.inputs, None)
            return None if x is None else {"x": np.ascontiguousarray(x, dtype=np.float32)}

    def make(tmp: Path) -> None:
        with tempfile.TemporaryDirectory() as work:
            src, prepared = Path(work, "float.onnx"), Path(work, "prepared.onnx")
            src.write_bytes(model)
            quant_pre_process(str(src), str(prepared))  # shapes inferred and graph folded first, as advised
            quantize_static(str(prepared), str(tmp), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                            activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)

    return _cached_bytes(_cache_dir() / f"{h.hexdigest()}.int8.onnx", make)


class OrtForward:
    """``module``'s forward pass in an ONNX Runtime session for inputs of one shape (CPU).

    ``example``: one tensor, or a tuple of the forward's positional inputs; each input keeps its
    dtype (float32 or, e.g., uint8 frames). Called with tensors of those shapes, returns a float32
    tensor as ``module`` would; ``threads``: the session's intra-op threads (default: torch's
    current thread count); ``calibration``: inputs of a one-input model to quantise it on
    (:func:`quantize_onnx`; None: float32).
    """

    def __init__(self, module: nn.Module, example: torch.Tensor | tuple[torch.Tensor, ...],
                 threads: int | None = None, calibration: list[np.ndarray] | None = None):
        import onnxruntime as ort

        examples = _as_tuple(example)
        self.shapes = tuple(tuple(x.shape) for x in examples)
        self.shape = self.shapes[0]
        self._dtypes = [x.detach().cpu().numpy().dtype for x in examples]
        self._names = input_names(len(examples))
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or torch.get_num_threads())
        opts.inter_op_num_threads = 1
        opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        opts.log_severity_level = 3
        model = export_onnx(module, example)
        if calibration is not None:
            if len(examples) != 1:
                raise ValueError("8-bit calibration takes models of one input")
            model = quantize_onnx(model, calibration)
        self.session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])

    def __call__(self, *xs: torch.Tensor) -> torch.Tensor:
        """The module's output for inputs ``xs`` (their shapes must be the example's)."""
        if tuple(tuple(x.shape) for x in xs) != self.shapes:
            got = tuple(tuple(x.shape) for x in xs)
            want = self.shape if len(self.shapes) == 1 else self.shapes
            raise ValueError(f"this ONNX session takes inputs of shape {want}, got {got[0] if len(got) == 1 else got}")
        feed = {name: np.ascontiguousarray(x.detach().cpu().numpy(), dtype=dt)
                for name, x, dt in zip(self._names, xs, self._dtypes)}
        return torch.from_numpy(self.session.run(None, feed)[0])
