"""How a process-pool worker's result reaches the driver (:mod:`bulletrace.pool.parallel`): small
ones through the pool's pipe, large ones (a flight's episode) through a file.

Why: CPython's ``ProcessPoolExecutor`` sends every result through one pipe that all its
workers keep open. A worker killed (SIGKILL, the out-of-memory killer) while it writes a large
result leaves half a message in that pipe, and the pool's reader thread waits for the rest for
ever: the pool never notices the dead worker, and the run hangs instead of re-running the item
(seen: the worker-kill test hung until the suite's hang guard ended it). A message of at most
``PIPE_BUF`` bytes (4096 on Linux, 512 on macOS) is written to a pipe in one piece, so a kill
cannot split it. So a result whose pickle is larger than :data:`INLINE_BYTES` is written by its
worker to a file in the driver's temporary folder (a temporary name, then a rename: a kill
leaves no complete-looking file), and only a :class:`Spooled` note of it crosses the pipe. An
exception raised by the worker's function travels the same way (:class:`Raised`: with its
formatted traceback it is often larger than a pipe's piece), and is raised again in the driver.

Still through the pipe at full size: an error of the hand-over itself (a result that does not
pickle, a full disk), which the executor reports with its traceback; that ends the run anyway.

The folder (:func:`make_spool`) is named after the driver's host and process id: one left by a
driver killed with SIGKILL (holding at most the results that were in flight) is removed by the
next pool that starts on the same host.
"""

from __future__ import annotations

import os
import pickle
import select
import shutil
import tempfile
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

from bulletrace.files import host_tag

#: Results whose pickle is at most this many bytes travel through the pipe as they are: half a
#: pipe's atomic piece (2048 on Linux, 256 on macOS), so that with the executor's own framing
#: (about 130 bytes) a message stays within it.
INLINE_BYTES = getattr(select, "PIPE_BUF", 512) // 2


@dataclass(frozen=True)
class Spooled:
    """A result left in a file by a pool worker: its path and its pickle's length in bytes."""

    path: str
    size: int


SPOOL_PREFIX = "bulletrace-results-"


def make_spool() -> str:
    """A new folder in the temporary folder for one pool run's large results, named
    ``bulletrace-results-<host>-<pid>-<random>``; first, this host's folders whose driver is gone
    are removed (a driver killed with SIGKILL cannot remove its own).
    """
    remove_stale_spools()
    return tempfile.mkdtemp(prefix=f"{SPOOL_PREFIX}{host_tag()}-{os.getpid()}-")


def remove_stale_spools() -> None:
    """Remove this host's result folders (in the temporary folder) whose driver is gone."""
    mine = f"{SPOOL_PREFIX}{host_tag()}-"
    for folder in Path(tempfile.gettempdir()).glob(f"{mine}*-*"):
        pid_text = folder.name[len(mine):].split("-", 1)[0]
        if pid_text.isdigit() and not _running(int(pid_text)):
            shutil.rmtree(folder, ignore_errors=True)


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


class RemoteTraceback(Exception):
    """The formatted traceback of an exception raised in a pool worker (its ``__cause__``)."""

    def __init__(self, tb: str) -> None:
        super().__init__(tb)
        self.tb = tb

    def __str__(self) -> str:
        return self.tb


@dataclass(frozen=True)
class Raised:
    """An exception raised by a pool worker's function, and its formatted traceback."""

    error: BaseException
    tb: str

    @classmethod
    def of(cls, error: BaseException) -> Raised:
        """In the worker: ``error`` with its traceback as text (a traceback does not pickle)."""
        return cls(error, "".join(traceback.format_exception(type(error), error, error.__traceback__)))

    def throw(self) -> NoReturn:
        """In the driver: raise the worker's exception, its traceback text as the cause."""
        raise self.error from RemoteTraceback(f"\n\"\"\"\n{self.tb}\"\"\"")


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
    spooled, its exception raised if it was :class:`Raised`; RuntimeError if a spooled file is
    missing or not the length its worker wrote.
    """
    if isinstance(result, Spooled):
        result = _read_spooled(result)
    if isinstance(result, Raised):
        result.throw()
    return result


def _read_spooled(result: Spooled) -> Any:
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
