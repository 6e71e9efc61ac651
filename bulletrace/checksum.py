"""Checksums of what bulletrace writes and reads back: checkpoints and episode files.

:func:`content_sha256` hashes a nested structure of plain values, tensors and arrays in a
canonical order (mapping keys sorted; a tensor or array by dtype, shape and little-endian
bytes), so the same content gives the same digest on every machine and a single changed
weight, sample or field gives another. A file stores the digest of its content beside it
and the reader recomputes it: a file damaged in a way that still parses is refused.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np


class ChecksumMismatch(ValueError):
    """Stored and recomputed checksums differ (a damaged file)."""


def _feed(h: Any, obj: Any) -> None:
    if isinstance(obj, (np.ndarray, np.generic)):  # first: np.float64 is also a float
        _feed_array(h, np.asarray(obj))
    elif isinstance(obj, bytes):
        h.update(f"bytes:{len(obj)}:".encode() + obj)
    elif obj is None or isinstance(obj, (bool, int, str)):
        h.update(f"{type(obj).__name__}:{obj!r};".encode())
    elif isinstance(obj, float):
        h.update(f"float:{obj!r};".encode())
    elif isinstance(obj, dict):
        h.update(f"dict:{len(obj)}{{".encode())
        for key in sorted(obj, key=str):
            _feed(h, str(key))
            _feed(h, obj[key])
        h.update(b"}")
    elif isinstance(obj, (list, tuple)):
        h.update(f"list:{len(obj)}[".encode())
        for v in obj:
            _feed(h, v)
        h.update(b"]")
    elif type(obj).__module__.startswith("torch"):  # a tensor (torch imported only by its users)
        t = obj.detach().cpu().contiguous()
        if t.dtype.is_floating_point and t.dtype.itemsize == 2:  # bfloat16 / half: no numpy twin for bf16
            t = t.float()
        _feed_array(h, t.numpy())
    else:
        raise TypeError(f"cannot checksum a {type(obj).__name__}")


def _feed_array(h: Any, a: np.ndarray) -> None:
    a = np.ascontiguousarray(a)
    if a.dtype.byteorder == ">":
        a = a.astype(a.dtype.newbyteorder("<"))
    h.update(f"array:{a.dtype.str}:{a.shape}[".encode())
    if a.dtype.kind in "OUS":
        h.update(repr(a.tolist()).encode())
    else:
        h.update(a.tobytes())
    h.update(b"]")


def content_sha256(obj: Any) -> str:
    """SHA-256 hex digest of a nested structure of plain values, dicts, lists, tensors and arrays."""
    h = hashlib.sha256()
    _feed(h, obj)
    return h.hexdigest()


def non_finite(tensors: dict[str, Any]) -> list[str]:
    """Names of the floating-point tensors or arrays in ``tensors`` holding NaN or ±inf."""
    bad = []
    for name, t in tensors.items():
        if type(t).__module__.startswith("torch"):
            if t.dtype.is_floating_point and not bool(t.isfinite().all()):
                bad.append(name)
        else:
            a = np.asarray(t)
            if a.dtype.kind in "fc" and not np.isfinite(a).all():
                bad.append(name)
    return bad

