"""How the process pool's workers start (:mod:`bulletrace.pool.parallel`): forked from
multiprocessing's forkserver, which has imported the slow modules once, or spawned.

A spawned worker imports torch, ONNX and bulletrace (~3.5 s) before its first item, in every
pool; a forked one starts with them imported, and only the first pool of a driver waits for the
server's imports (:func:`bulletrace.pool.parallel.start_worker_server` starts it early).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
import threading
from typing import Any

#: Modules a pool's worker processes start with, imported once by the forkserver: the slow ones
#: (torch ~1.3 s, onnx ~0.8 s) and the flight workers' own; a name that does not import (an
#: optional package) is skipped. Not ``__main__`` (the driver's script is not run in the server,
#: so nothing it makes at module level is forked into every worker), and not ``onnxruntime``: it
#: starts a thread when imported (a fork copies only the forking thread), and imports in 0.03 s.
#: The threads numpy's and OpenCV's OpenBLAS start are fork-safe (OpenBLAS shuts its pool down
#: around a fork); ``tests/test_parallel.py`` runs BLAS, OpenCV, torch and ONNX Runtime in forked
#: workers.
WORKER_PRELOAD = ("numpy", "cv2", "torch", "torch.onnx", "pybullet", "casadi", "onnx",
                  "bulletrace.flights.policy_flights", "bulletrace.flights.collect", "bulletrace.evaluation.protocol",
                  "bulletrace.vision.inference", "bulletrace.vision.attention.encoder", "bulletrace.vision.features",
                  "bulletrace.control.mpc")

#: The environment variable that picks how pool workers start: ``forkserver`` (the default on
#: Linux) or ``spawn`` (the default elsewhere).
WORKER_START_ENV = "BULLETRACE_WORKER_START"


def pool_context() -> Any:
    """The multiprocessing context the process pool starts its workers with: ``forkserver``
    preloading :data:`WORKER_PRELOAD` (the default on Linux), or ``spawn`` (elsewhere: on macOS a
    forked process may crash in system frameworks, which is why Python spawns there; or with
    ``BULLETRACE_WORKER_START=spawn``); ValueError for another value of that variable.

    The forkserver is multiprocessing's one per process: another user of it in the same process
    shares it (and whoever starts it first sets what it preloads).
    """
    default = "forkserver" if sys.platform.startswith("linux") else "spawn"  # macOS: a fork may break system libraries
    wanted = os.environ.get(WORKER_START_ENV, default)
    if wanted not in ("forkserver", "spawn"):
        raise ValueError(f"{WORKER_START_ENV}={wanted!r}: expected forkserver or spawn")
    if wanted == "spawn" or "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(WORKER_PRELOAD))  # read when the server starts; later calls change nothing
    return ctx


_SERVER_LOCK = threading.Lock()


def ensure_server() -> None:
    """Start the forkserver (once per process) with this process's module search path.

    The server runs ``python -c``, which would put its working folder first on its path, and
    Python before 3.12.8 ignores the path multiprocessing hands it (CPython gh-117378): started
    from another checkout's folder, it would preload that checkout's bulletrace into every worker.
    So it starts with ``PYTHONSAFEPATH`` (no working folder) and ``PYTHONPATH`` set to this
    process's ``sys.path``, and both are put back at once. A server already running is left as
    it is and the environment untouched: changing it while other threads run is unsafe in C
    (``setenv`` against another thread's ``getenv``), and every pool calls this.
    """
    from multiprocessing import forkserver

    with _SERVER_LOCK:  # two threads starting pools at once: one starts the server, one environment saved
        if _server_running(forkserver):
            return
        saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "PYTHONSAFEPATH")}
        os.environ["PYTHONPATH"] = os.pathsep.join(p or os.getcwd() for p in sys.path)
        os.environ["PYTHONSAFEPATH"] = "1"
        try:
            forkserver.ensure_running()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v


def _server_running(forkserver: Any) -> bool:
    """Whether this process's forkserver was started and has not ended (the process is not
    reaped here: ``ensure_running`` reaps and restarts a dead one itself).
    """
    pid = getattr(getattr(forkserver, "_forkserver", None), "_forkserver_pid", None)
    if pid is None or not hasattr(os, "waitid"):  # macOS before Python 3.13: asked as before
        return False
    try:
        return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is None
    except ChildProcessError:  # not a child of this process (or reaped elsewhere)
        return False


def ready_context() -> Any:
    """:func:`pool_context`, with its forkserver started (:func:`ensure_server`) when it has one."""
    ctx = pool_context()
    if ctx.get_start_method() == "forkserver":
        ensure_server()
    return ctx
