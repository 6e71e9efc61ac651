"""How a process-pool worker's result reaches the driver (:mod:`bulletrace.parallel`): small
ones through the pool's pipe, large ones (a flight's episode) through a file.

Why: CPython's ``ProcessPoolExecutor`` sends every result through one pipe that all its
workers keep open. A worker killed (SIGKILL, the out-of-memory killer) while it writes a large
result leaves half a message in that pipe, and the pool's reader thread waits for the rest for
ever: the pool never notices the dead worker, and the run hangs instead of re-running the item
(seen: the worker-kill test hung until the suite's hang guard ended it). A message of at most
``PIPE_BUF`` bytes (4096 on Linux) is written to a pipe in one piece, so a kill cannot split it.
So a result whose pickle is larger than :data:`INLINE_BYTES` is written by its worker to a
file in the driver's temporary folder (a temporary name, then a rename: a kill leaves no
complete-looking file), and only a :class:`Spooled` note of it crosses the pipe.
"""

from __future__ import annotations

import os
import pickle
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

#: Results whose pickle is at most this many bytes travel through the pipe as they are: with
#: the executor's own framing they stay well under the 4096 bytes written in one piece.
INLINE_BYTES = 2048


@dataclass(frozen=True)
class Spooled:
    """A result left in a file by a pool worker: its path and its pickle's length in bytes."""

    path: str
    size: int


def spool_result(result: Any, folder: str) -> Any:
    """In a worker: ``result`` itself if its pickle is small, else a :class:`Spooled` note of a
    file under ``folder`` (which the driver made and removes) holding that pickle.
    """
    data = pickle.dumps(result, protocol=pickle.HIGHEST_PROTOCOL)
    if len(data) <= INLINE_BYTES:
        return result
    fd, tmp = tempfile.mkstemp(dir=folder, prefix="result-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        final = tmp[: -len(".tmp")] + ".pkl"
        os.replace(tmp, final)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return Spooled(final, len(data))


def unspool(result: Any) -> Any:
    """In the driver: the result a worker returned, read back (and its file removed) if it was
    spooled; RuntimeError if that file is missing or not the length its worker wrote.
    """
    if not isinstance(result, Spooled):
        return result
    path = Path(result.path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise RuntimeError(f"{path}: a pool worker's result is gone ({e.strerror}); was the temporary "
                           "folder cleaned while the pool ran?") from None
    if len(data) != result.size:
        raise RuntimeError(f"{path}: a pool worker's result has {len(data)} bytes, its worker wrote {result.size}")
    path.unlink()
    return pickle.loads(data)
