"""Running independent work items (one flight each) on local worker processes or on Ray.

Backends (:class:`Backend`):

- ``process``: a process pool on this machine; ``workers <= 1`` runs the items in this
  process, which keeps tracebacks and profiling simple. Its workers are forked from a
  server process that has only imported :data:`~bulletrace.pool.worker_start.WORKER_PRELOAD` (multiprocessing's
  ``forkserver``), so a new worker starts with torch, ONNX and bulletrace already imported
  (a spawned one spends ~3.5 s importing them, in every pool, every DAgger round). Nothing
  that does not survive a fork (a PyBullet client, a CasADi function, a torch or ONNX
  Runtime session) exists in the server: each worker makes its own after the fork. Each
  worker takes the driver's environment variables as they are when the pool starts. Off
  Linux, or with ``BULLETRACE_WORKER_START=spawn``, workers are spawned
  (:mod:`bulletrace.pool.worker_start`).
- ``ray``: one Ray task per item, at most ``workers`` in flight, on a running Ray
  (``ray.init`` already called), on a cluster (``address="auto"`` or ``"host:port"``), or on
  a local instance started for this process (``address=None``: ``workers`` CPUs, no
  dashboard, every socket on loopback — checked after the start, see :func:`ray_session`;
  shut down when the process exits).

Ray has no authentication of its own: whoever reaches a Ray node's ports can run code on
it. So a local Ray never listens beyond 127.0.0.1, and a cluster is used only when the user
names its address (docs/ray.md: keep one on a trusted, firewalled network).

Data flow, the same for both: an item is a small picklable dict; ``shared`` (the track,
the reference laps, the policy checkpoint's bytes) travels once per worker, through the
pool's initializer or Ray's object store, and the worker function is called as
``fn(item, shared)``. Workers *return* their results (an episode and its row) and only the
driver writes the job's files, so a cluster needs no shared storage. (A local pool worker
hands a large result over through a file in a temporary folder of the driver's, removed when
the pool is done: :mod:`bulletrace.pool.results` says why.)

Failures: a worker that dies (killed, out of memory) costs the items it was running; they
are run again, up to ``retries`` more times (Ray: the task's ``max_retries``; process: the
pool is rebuilt and every unfinished item resubmitted). An item that still fails is left
out and reported by :class:`WorkerDied`, raised after every other result has been yielded
(callers record results as they arrive, so a re-run flies only what is missing). An
exception raised *by* ``fn`` (a bad file, a bug) is not retried: it propagates at once.
"""

from __future__ import annotations

import atexit
import hashlib
import ipaddress
import multiprocessing as mp
import os
import shutil
import socket
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bulletrace.files import MAX_CHECKPOINT_BYTES, read_bytes
from bulletrace.pool.results import Raised, make_spool, spool_result, unspool
from bulletrace.pool.worker_start import ready_context

BACKENDS = ("process", "ray")


def default_workers() -> int:
    """One worker per available core."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


@dataclass(frozen=True)
class Backend:
    """Where items run: ``kind`` process or ray, ``workers`` (process: pool size; local Ray:
    its CPUs), ``address`` (ray only: None = a local instance, ``"auto"``, ``"host:port"``),
    ``retries`` (re-runs of an item whose worker died).
    """

    kind: str = "process"
    workers: int = 1
    address: str | None = None
    retries: int = 2

    def __post_init__(self):
        if self.kind not in BACKENDS:
            raise ValueError(f"backend {self.kind!r}: expected one of {', '.join(BACKENDS)}")
        if self.workers < 1:
            raise ValueError(f"workers {self.workers}: expected an integer >= 1")
        if self.retries < 0:
            raise ValueError(f"retries {self.retries}: expected an integer >= 0")
        if self.address is not None and self.kind != "ray":
            raise ValueError("--ray-address is only for --backend ray")
        if self.address is not None:
            parse_ray_address(self.address)


#: Seconds to wait for a cluster's head to accept a connection before giving up.
RAY_CONNECT_TIMEOUT_S = 10.0


def parse_ray_address(text: str) -> tuple[str, int] | None:
    """``"auto"`` (None: the cluster this machine's ``ray start`` recorded) or ``host:port`` as
    (host, port); ValueError with one line otherwise. IPv6 hosts are written ``[addr]:port``.
    """
    if text == "auto":
        return None
    host, sep, port_text = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    if not sep or not host or not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        raise ValueError(f"--ray-address {text!r}: expected 'auto' or HOST:PORT with a port in 1..65535")
    if any(c.isspace() for c in host) or "/" in host or len(host) > 253:
        raise ValueError(f"--ray-address {text!r}: {host!r} is not a host name or IP address")
    return host, int(port_text)


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and IPv4-mapped loopback (``::ffff:127.0.0.1``)."""
    try:
        ip = ipaddress.ip_address(host.split("%", 1)[0])
    except ValueError:
        return host == "localhost"
    mapped = getattr(ip, "ipv4_mapped", None)
    return bool(ip.is_loopback or (mapped is not None and mapped.is_loopback))


def _reachable(host: str, port: int, timeout: float) -> None:
    """Raise ValueError unless a TCP connection to host:port opens within ``timeout`` s."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except socket.gaierror as e:
        raise ValueError(f"--ray-address {host}:{port}: cannot resolve {host!r} ({e.strerror})") from None
    except OSError as e:
        why = "timed out" if isinstance(e, TimeoutError) else (e.strerror or type(e).__name__)
        raise ValueError(f"--ray-address {host}:{port}: no Ray head answers there within {timeout:g} s ({why})") \
            from None


def as_backend(workers: int | Backend) -> Backend:
    """``workers`` as a :class:`Backend` (an int means the process backend with that many workers)."""
    return workers if isinstance(workers, Backend) else Backend("process", max(1, int(workers)))


@dataclass(frozen=True)
class Blob:
    """A file's bytes that travel to workers (a checkpoint): ``name`` (for messages), ``data``, ``sha256``."""

    name: str
    data: bytes
    sha256: str

    @classmethod
    def from_path(cls, path: str | Path) -> Blob:
        """The file's bytes and their SHA-256 (read once, as every checkpoint is: a regular file of
        sane size, :func:`bulletrace.files.load_checkpoint_object`'s reader).
        """
        data = read_bytes(path, "a checkpoint .pt", MAX_CHECKPOINT_BYTES)
        return cls(str(path), data, hashlib.sha256(data).hexdigest())


class WorkerDied(RuntimeError):
    """Items whose worker died on every try; ``failed`` lists them (their index and the cause)."""

    def __init__(self, failed: list[tuple[int, str]], total: int):
        self.failed = failed
        super().__init__(f"{len(failed)} of {total} items failed: their worker died on every try "
                         f"(items {[i for i, _ in failed]}; last cause: {failed[-1][1]}); every other result was "
                         "kept, and a re-run runs only what is missing")


def run_parallel(fn: Callable[[Any, Any], Any], items: Sequence[Any], workers: int | Backend = 1,
                 shared: Any = None) -> Iterator[Any]:
    """Yield ``fn(item, shared)`` for every item, in completion order (input order in-process).

    ``fn`` must be a module-level function, items and ``shared`` picklable, unless the items
    run in this process (process backend with one worker, or a single item).
    """
    backend = as_backend(workers)
    if not items:
        return
    if backend.kind == "ray":
        yield from _run_ray(fn, items, backend, shared)
    elif backend.workers <= 1 or len(items) <= 1:
        for item in items:
            yield fn(item, shared)
    else:
        yield from _run_pool(fn, items, backend, shared)


# --- process backend ------------------------------------------------------------------------

_SHARED: Any = None  # a pool worker's copy of ``shared`` (set once by the initializer)
_SPOOL = ""  # a pool worker's folder for large results (the driver's, made per pool run)


def _exit_when_orphaned() -> None:
    """Ends this worker process once the driver that started it is gone: a driver killed with
    kill -9 cannot shut its pool down, and its workers would otherwise run on unseen.

    The driver holds the write end of a pipe whose read end is the worker's
    ``multiprocessing.parent_process().sentinel``; it turns readable when the driver's end
    closes, which its death does. (A forked worker's parent is the forkserver, which lives as
    long as any of its workers: its process id would not tell.) A process the driver forks
    itself while a pool runs inherits that end, and keeps the workers alive until it ends too.
    """
    import threading
    from multiprocessing.connection import wait as wait_ready

    parent = mp.parent_process()
    if parent is None:
        return
    sentinel = parent.sentinel

    def watch() -> None:
        wait_ready([sentinel])
        os._exit(1)

    threading.Thread(target=watch, name="bulletrace-orphan-watch", daemon=True).start()


def start_worker_server(workers: int | Backend, items: int = 2) -> None:
    """Start the process pool's forkserver now, if ``workers`` will use one for ``items`` items: it
    imports :data:`~bulletrace.pool.worker_start.WORKER_PRELOAD` in the background (~3.5 s on one core) while the caller
    prepares its job, instead of when the first pool starts. Nothing happens for Ray, one worker,
    fewer than two items (they run in this process), or spawn.
    """
    backend = as_backend(workers)
    if backend.kind == "process" and backend.workers > 1 and items >= 2:
        ready_context()


def _init_worker(shared: Any, environ: dict[str, str], spool: str) -> None:
    global _SHARED, _SPOOL
    _SHARED, _SPOOL = shared, spool
    # A forked worker has the server's environment: it takes the driver's, as a spawned one has
    # it. (What a library read once when the server loaded it, such as OpenBLAS's thread count,
    # keeps the server's value: the driver's when the server started.)
    os.environ.clear()
    os.environ.update(environ)
    _exit_when_orphaned()


def _call_pooled(fn: Callable[[Any, Any], Any], item: Any) -> Any:
    """``fn``'s result or exception, a large one through a file (:mod:`~bulletrace.pool.results`)."""
    try:
        result = fn(item, _SHARED)
    except BaseException as e:  # as the executor's own worker loop does; raised again by unspool
        return spool_result(Raised.of(e), _SPOOL)
    return spool_result(result, _SPOOL)


def _run_pool(fn, items, backend: Backend, shared) -> Iterator[Any]:
    tries = [0] * len(items)
    pending = list(range(len(items)))
    failed: list[tuple[int, str]] = []
    spool = make_spool()  # for large results (pool_results)
    try:
        while pending:  # one pool per round, until every item has a result or has used its retries
            done: set[int] = set()
            pool = ProcessPoolExecutor(max_workers=min(backend.workers, len(pending)), mp_context=ready_context(),
                                       initializer=_init_worker, initargs=(shared, dict(os.environ), spool))
            try:
                futures = {pool.submit(_call_pooled, fn, items[i]): i for i in pending}
                waiting = set(futures)
                cause = ""
                while waiting:
                    finished, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        try:
                            result = unspool(fut.result())
                        except BrokenProcessPool as e:  # a worker died: every unfinished item is run again
                            cause = str(e) or "a worker process died"
                            continue
                        done.add(futures[fut])
                        yield result
            finally:  # also when the caller stops early (an error, Ctrl-C): queued items are not started
                pool.shutdown(wait=True, cancel_futures=True)
            rest = [i for i in pending if i not in done]
            for i in rest:
                tries[i] += 1
            failed += [(i, cause) for i in rest if tries[i] > backend.retries]
            pending = [i for i in rest if tries[i] <= backend.retries]
    finally:  # results left unread (an early stop) and a killed worker's partial file
        shutil.rmtree(spool, ignore_errors=True)
    if failed:
        raise WorkerDied(failed, len(items))


# --- ray backend ----------------------------------------------------------------------------

_RAY_REMOTE: dict[int, Any] = {}


# Ray on Linux replaces 127.0.0.1 by the machine's routable address (its
# ``resolve_ip_for_localhost``) and then listens on every interface, unless clustering is off
# (the switch Ray reads at import, and the module constant it reads afterwards).
_RAY_LOCAL_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def ray_session(backend: Backend) -> Any:
    """The ``ray`` module, initialised: an existing session is used as it is; otherwise Ray is
    started (or joined, with an address) for this process and shut down when it exits.

    A local instance (``backend.address`` None) is started with clustering off, so that its
    node address is 127.0.0.1 and every server binds there; after the start the node address
    is checked, and a Ray that would be reachable from the network is shut down again
    (RuntimeError). An address is parsed, and a ``host:port`` must accept a TCP connection
    within :data:`RAY_CONNECT_TIMEOUT_S` (Ray itself would retry for minutes).
    """
    local = backend.address is None
    if not local and not ("ray" in sys.modules and sys.modules["ray"].is_initialized()):
        target = parse_ray_address(str(backend.address))  # before Ray is imported: a bad address costs nothing
        if target is not None:
            _reachable(*target, RAY_CONNECT_TIMEOUT_S)
    try:
        import ray
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install 'bulletrace[ray]' (or pip install ray)") from None
    if not ray.is_initialized():
        opts: dict[str, Any] = {"log_to_driver": False, "configure_logging": False}
        if local:  # a local instance, for this process only, on loopback
            from ray._private import ray_constants

            os.environ[_RAY_LOCAL_ENV] = "0"  # for the processes Ray starts (they read it at import)
            ray_constants.ENABLE_RAY_CLUSTER = False  # for this one, which imported Ray already
            opts.update(num_cpus=backend.workers, include_dashboard=False, _node_ip_address="127.0.0.1",
                        object_store_memory=int(os.environ.get("BULLETRACE_RAY_STORE_BYTES", 1 << 30)))
        else:
            opts["address"] = backend.address
        try:
            ray.init(**opts)
        except ConnectionError as e:
            raise ValueError(f"--ray-address {backend.address}: no Ray cluster there "
                             f"({str(e).splitlines()[0][:200]})") from None
        atexit.register(ray.shutdown)
        if local:
            node_ip = ray.util.get_node_ip_address()
            if not is_loopback(node_ip):
                ray.shutdown()
                raise RuntimeError(f"the local Ray came up on {node_ip}, not on loopback, and was shut down: "
                                   "Ray has no authentication, so bulletrace does not run one reachable from the "
                                   "network (start a cluster yourself and pass --ray-address; see docs/ray.md)")
    return ray


def _ray_task(fn: Callable[[Any, Any], Any], item: Any, shared: Any) -> Any:
    return fn(item, shared)


def _run_ray(fn, items, backend: Backend, shared) -> Iterator[Any]:
    ray = ray_session(backend)
    if backend.retries not in _RAY_REMOTE:
        # max_retries: re-run a task whose worker process died; an exception from fn is not retried.
        _RAY_REMOTE[backend.retries] = ray.remote(num_cpus=1, max_retries=backend.retries)(_ray_task)
    task = _RAY_REMOTE[backend.retries]
    shared_ref = ray.put(shared)  # once, into the object store; every task reads the same copy
    # At most ``workers`` tasks in flight: on a cluster (or a Ray started with more CPUs) this
    # is the job's share; the next item is submitted as one finishes.
    queue, refs = list(enumerate(items)), {}
    waiting: list[Any] = []
    failed: list[Any] = []
    try:
        while queue or waiting:
            while queue and len(waiting) < backend.workers:
                i, item = queue.pop(0)
                ref = task.remote(fn, item, shared_ref)
                refs[ref] = i
                waiting.append(ref)
            finished, waiting = ray.wait(waiting, num_returns=1)
            for ref in finished:
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as e:  # fn raised: the original exception, at once
                    raise e.as_instanceof_cause() from None
                except (ray.exceptions.WorkerCrashedError, ray.exceptions.NodeDiedError,
                        ray.exceptions.OutOfMemoryError) as e:
                    failed.append((refs[ref], f"{type(e).__name__}: {str(e).splitlines()[0][:200]}"))
                    continue
                yield result
    finally:  # the caller stopped early (an error, Ctrl-C): the flights still running are cancelled
        for ref in waiting:
            ray.cancel(ref, force=True)
    if failed:
        raise WorkerDied(sorted(failed), len(items))
