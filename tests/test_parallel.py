"""The parallel backends: the same seeds give the same episodes with either backend and any
number of workers, a worker killed with SIGKILL costs at most its flights (they are run
again), an item that kills its worker every time is reported, and stale temporary files are
cleaned only where their writer is known to be gone.

The Ray checks run in a process of their own (tests/ray_checks.py: a local Ray with 2 CPUs on
127.0.0.1, no dashboard, shut down at the end, killed if it takes over 10 minutes), so that Ray's
start, worker kills and shutdown cannot touch the pytest process.
"""

import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import threading
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from helpers import signal_name

from bulletrace.dataset import EpisodeDataset, read_episode
from bulletrace.evaluation.protocol import EvalConfig, evaluate
from bulletrace.flights.collect import CollectConfig, collect
from bulletrace.pool.parallel import Backend, WorkerDied, is_loopback, parse_ray_address, ray_session, run_parallel
from bulletrace.pool.worker_start import WORKER_START_ENV, pool_context

ROOT = Path(__file__).resolve().parent.parent
ORACLE = str(ROOT / "models" / "oracle.pt")  # blind + position: flies without a camera (~1 s a flight)
EVAL = EvalConfig(laps=["test_00", "test_01", "test_02", "test_03"], repetitions=2)  # 8 flights
ARRAYS = ("t", "state", "reference", "command", "policy_command", "expert_command", "expert_acting",
          "label_fresh", "solve_ok", "frame_t")


@pytest.fixture(scope="module")
def reference_flights(tmp_path_factory):
    """The 8 evaluation flights flown in this process (one worker): what every backend must give."""
    out = tmp_path_factory.mktemp("eval_in_process")
    evaluate(ORACLE, EVAL, out, workers=Backend("process", 1), progress=False)
    return out / "flights"


def assert_same_episodes(a: Path, b: Path) -> int:
    """Every episode of folder ``a`` is in ``b`` with bit-identical arrays, events and meta."""
    names = sorted(p.stem for p in a.glob("*.h5"))
    assert names and names == sorted(p.stem for p in b.glob("*.h5"))
    for n in names:
        (ea, xa), (eb, xb) = read_episode(a / f"{n}.h5"), read_episode(b / f"{n}.h5")
        for k in ARRAYS:
            assert np.array_equal(getattr(ea, k), getattr(eb, k), equal_nan=True), (n, k)
        assert ea.events == eb.events and ea.meta == eb.meta, n
        assert sorted(xa) == sorted(xb), n
    return len(names)


def test_evaluation_is_the_same_with_two_processes(reference_flights, tmp_path):
    evaluate(ORACLE, EVAL, tmp_path / "p2", workers=Backend("process", 2), progress=False)
    assert assert_same_episodes(reference_flights, tmp_path / "p2" / "flights") == 8


@contextmanager
def kill_when_busy(out: Path, find_pids, log: list):
    """While the block runs: SIGKILL one worker as soon as a first flight is on disk and a worker
    is running one (once). The watcher stops with the block."""
    stop = threading.Event()

    def watch():
        while not stop.is_set():
            if list(out.glob("*.h5")):
                pids = find_pids()
                if pids:
                    os.kill(pids[0], signal.SIGKILL)
                    log.append(pids[0])
                    return
            time.sleep(0.02)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    try:
        yield
    finally:
        stop.set()
        th.join(timeout=5)


def worker_pids(kind: str, procs: list | None = None) -> list[int]:
    """Process ids of the workers among ``procs`` (default: this process's descendants, read from
    /proc by psutil, never multiprocessing's own bookkeeping, which the pool's threads use): Ray's
    tasks (process title ``ray::_ray_task``); a pool's spawned workers (``spawn_main``) or forked
    ones (the forkserver's children). Never this process, its forkserver or resource tracker.
    """
    import psutil

    if procs is None:
        procs = psutil.Process().children(recursive=True)
    names = {}
    for p in procs:
        try:
            names[p.pid] = (" ".join(p.cmdline()), p.ppid())
        except psutil.Error:  # ended meanwhile
            pass
    if kind == "ray":
        return sorted(pid for pid, (n, _) in names.items() if n.startswith("ray::_ray_task"))
    servers = {pid for pid, (n, _) in names.items() if "multiprocessing.forkserver" in n}
    return sorted(pid for pid, (n, parent) in names.items()
                  if pid != os.getpid() and ("spawn_main" in n or parent in servers))


def ray_task_pids() -> list[int]:
    """This process's Ray workers running a task."""
    return worker_pids("ray")


def test_killed_pool_worker_costs_only_its_flight(reference_flights, tmp_path):
    """The kill and the evaluation run in a process of their own (tests/pool_kill_check.py, Python's
    fault handler on), so that nothing a killed worker leaves behind can touch the pytest process."""
    res = subprocess.run([sys.executable, "-X", "faulthandler", str(Path(__file__).with_name("pool_kill_check.py")),
                          str(reference_flights), str(tmp_path)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, f"the driver ended with {signal_name(res.returncode)}: {res.stderr[-3000:]}"
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["killed"], "no worker was killed: the test did not test anything"
    assert out["same_after_kill"] == 8  # every flight, as without the kill


_ORPHAN_DRIVER = """
import signal
from bulletrace.pool.parallel import Backend, run_parallel
# each item waits 120 s for a signal that never comes (a builtin: importable by every worker)
for _ in run_parallel(signal.sigtimedwait, [[signal.SIGUSR2]] * 4, Backend({kind!r}, 2), shared=120.0):
    pass
"""


def _busy_workers(kind: str, procs: list) -> int:
    """How many of a driver's descendants ``procs`` are its workers (:func:`worker_pids`)."""
    return len(worker_pids(kind, procs))


@pytest.mark.parametrize("kind,start", [("process", "forkserver"), ("process", "spawn"), ("ray", None)])
def test_workers_end_when_their_driver_is_killed(kind, start):
    """kill -9 of a driver leaves no process behind: each pool worker watches its parent (the
    driver, or the forkserver, which ends with it); a local Ray's reaper ends its GCS, raylet and
    workers, and its agents follow their raylet (~1 min)."""
    import psutil

    if kind == "ray":
        import importlib.util

        if importlib.util.find_spec("ray") is None:  # found, not imported: Ray stays out of the pytest process
            pytest.skip("Ray is not installed")
    env = {**os.environ, **({WORKER_START_ENV: start} if start else {})}
    driver = subprocess.Popen([sys.executable, "-c", _ORPHAN_DRIVER.format(kind=kind)], cwd=ROOT,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    spawned: list = []
    try:
        proc, deadline = psutil.Process(driver.pid), time.monotonic() + 180
        while time.monotonic() < deadline:  # both workers started and inside their item
            time.sleep(0.5)
            spawned = proc.children(recursive=True)
            if _busy_workers(kind, spawned) >= 2:
                break
        else:
            pytest.fail(f"the driver's {kind} workers did not start")
        time.sleep(1.0)
        driver.kill()
        driver.wait()
        _, alive = psutil.wait_procs(spawned, timeout=150)
        assert not alive, f"{[(p.pid, p.name()) for p in alive]} outlived their driver"
    finally:
        driver.kill()
        for p in spawned:  # a failed run's orphans
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        from bulletrace.pool.results import remove_stale_spools

        remove_stale_spools()  # the result folder the killed driver left (the next pool would remove it too)


def test_loopback_and_ray_address_rules():
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.3.0.1", "::1", "::ffff:127.0.0.1", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "::", "192.0.2.2", "10.0.0.1", "::ffff:10.0.0.1", "example"))
    assert parse_ray_address("auto") is None
    assert parse_ray_address("head.lan:6379") == ("head.lan", 6379)
    assert parse_ray_address("[::1]:6379") == ("::1", 6379)
    for bad in ("notahost:99999", "host", ":6379", "host:0", "host:x", "a b:1", ""):
        with pytest.raises(ValueError, match="--ray-address"):
            parse_ray_address(bad)
    with pytest.raises(ValueError, match="--ray-address"):
        Backend("ray", 1, "notahost:99999")


def test_ray_address_nobody_answers_is_one_line():
    """A closed loopback port: refused in well under Ray's own minutes of retries, before Ray starts."""
    import socket

    with socket.socket() as s:  # a port that was free a moment ago, now closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(ValueError, match=f"--ray-address 127.0.0.1:{port}: no Ray head answers"):
        ray_session(Backend("ray", 1, f"127.0.0.1:{port}"))


def test_ray_backend(reference_flights, tmp_path):
    """Bit-identical evaluation and collection with 2 Ray workers (a user policy's too), a killed Ray
    worker costing nothing, the function's own error propagated (tests/ray_checks.py, in its own process)."""
    res = subprocess.run([sys.executable, str(Path(__file__).with_name("ray_checks.py")), str(reference_flights),
                          str(tmp_path)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    out = json.loads(res.stdout.strip().splitlines()[-1])
    # Nothing exposed: the node address and every listening socket of every Ray process are loopback,
    # and the list holds Ray's own servers (so the check saw them).
    assert is_loopback(out["node_ip"]), out["node_ip"]
    names = {name for name, _, _ in out["listening"]}
    assert {"gcs_server", "raylet"} <= names, out["listening"]
    assert out["all_loopback"], [s for s in out["listening"] if not is_loopback(s[1])]
    assert out["same_evaluation"] == 8 and out["same_collection"] == 3
    assert out["killed"], "no Ray worker was killed: the check did not test anything"
    assert out["same_after_kill"] == 8
    assert out["same_user_policy"] == 2, "fly --policy's flights differ on Ray"
    assert out["results"] == [0.5, 1.0, 1.5, 2.0] and out["error"] == "ZeroDivisionError"
    assert "division by zero" in out["error_message"]


def test_collection_is_the_same_with_two_processes(tmp_path):
    """The MPC expert from perturbed starts (its warm start is reset per flight, whatever ran before)."""
    cfg = CollectConfig(laps=["train_01"], repetitions=3, perturb_pos=0.2, perturb_vel=0.5, seed=4)
    collect(cfg, tmp_path / "one", workers=1, progress=False)
    collect(cfg, tmp_path / "two", workers=Backend("process", 2), progress=False)
    assert assert_same_episodes(tmp_path / "one", tmp_path / "two") == 3


def _die_on(item: int, shared: int) -> int:
    """Kill this worker (SIGKILL) for the item equal to ``shared``, after a pause; else return 2·item."""
    if item == shared:
        time.sleep(3)
        os.kill(os.getpid(), signal.SIGKILL)
    return 2 * item


def test_an_item_that_kills_every_worker_is_reported():
    results, err = [], None
    try:
        for r in run_parallel(_die_on, [1, 3], Backend("process", 2, retries=1), shared=3):
            results.append(r)
    except WorkerDied as e:
        err = e
    assert results == [2]  # the other item's result still arrived
    assert err is not None and [i for i, _ in err.failed] == [1]


def test_stale_temporary_files(tmp_path):
    import socket

    dead = 2**22 + 12345  # above the default pid_max: no such process
    host = socket.gethostname().replace(".", "_").replace("-", "_")
    mine_dead = tmp_path / f".a.h5.{host}-{dead}.tmp"
    mine_alive = tmp_path / f".b.h5.{host}-{os.getpid()}.tmp"
    other_host = tmp_path / f".c.h5.otherhost-{dead}.tmp"
    legacy_dead = tmp_path / f".d.h5.{dead}.tmp"  # written before the host was in the name
    for p in (mine_dead, mine_alive, other_host, legacy_dead):
        p.write_bytes(b"partial")
    EpisodeDataset(tmp_path)
    assert not mine_dead.exists() and not legacy_dead.exists()
    assert mine_alive.exists() and other_host.exists()


def test_backend_arguments_are_checked():
    with pytest.raises(ValueError, match="expected one of process, ray"):
        Backend("dask", 2)
    with pytest.raises(ValueError, match="only for --backend ray"):
        Backend("process", 2, address="auto")


def test_results_and_errors_of_the_function_itself():
    """operator.truediv(item, shared): importable everywhere (tests/ray_checks.py runs it on Ray too)."""
    import operator

    assert sorted(run_parallel(operator.truediv, [1, 2, 3, 4], Backend("process", 2), shared=2)) == [0.5, 1, 1.5, 2]
    with pytest.raises(ZeroDivisionError):  # raised by fn: not retried, propagated as itself
        list(run_parallel(operator.truediv, [1, 2, 3, 4], Backend("process", 2), shared=0))


def _libraries_in_a_worker(item: int, shared: str) -> dict:
    """What a worker computes with each library the forkserver preloads (BLAS, OpenCV's parallel
    filters, torch on two threads, an ONNX Runtime session), and what it sees of the environment.
    """
    import cv2
    import torch

    from bulletrace.vision.inference import OrtForward

    rng = np.random.default_rng(item)
    a = rng.standard_normal((600, 600))
    img = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    torch.set_num_threads(2)
    torch.manual_seed(item)
    net = torch.nn.Sequential(torch.nn.Conv2d(3, 4, 3), torch.nn.ReLU())
    x = torch.randn(1, 3, 16, 16)
    out = {"blas": float(np.trace(a @ a.T)), "cv2": float(cv2.GaussianBlur(img, (9, 9), 2).astype(float).sum()),
           "torch": float((torch.from_numpy(a) @ torch.from_numpy(a)).sum()), "env": os.environ.get(shared)}
    try:
        out["ort"] = float(OrtForward(net, x)(x).sum())
        out["ort_ref"] = float(net(x).detach().sum())
    except ImportError:  # ONNX Runtime not installed: the rest still counts
        pass
    return out


def test_pool_workers_take_the_drivers_environment_and_run_every_library(monkeypatch):
    """Workers forked from the forkserver compute what this process computes with BLAS, OpenCV and
    torch (relative 1e-9), run an ONNX Runtime session (equal to torch's within 1e-5), and see the
    environment as it is when each pool starts (the server itself started with an older one), as
    spawned workers do."""
    import torch

    monkeypatch.delenv(WORKER_START_ENV, raising=False)
    if sys.platform.startswith("linux"):
        assert pool_context().get_start_method() == "forkserver"
    threads = torch.get_num_threads()
    for value in ("first", "second"):
        monkeypatch.setenv("BULLETRACE_TEST_VALUE", value)
        results = list(run_parallel(_libraries_in_a_worker, [1, 2], Backend("process", 2), "BULLETRACE_TEST_VALUE"))
        for r in results:
            assert r["env"] == value
        for item in (1, 2):
            try:
                with torch.random.fork_rng():  # this process's generator and threads as they were
                    mine = _libraries_in_a_worker(item, "BULLETRACE_TEST_VALUE")
            finally:
                torch.set_num_threads(threads)
            theirs = next(r for r in results if r["blas"] == pytest.approx(mine["blas"], rel=1e-9))
            for key in ("cv2", "torch"):
                assert theirs[key] == pytest.approx(mine[key], rel=1e-9)
            if "ort" in theirs:
                assert theirs["ort"] == pytest.approx(theirs["ort_ref"], rel=1e-5, abs=1e-5)


def _parent(item: int, shared: object) -> int:
    return os.getppid()


def test_worker_start_method_is_chosen_by_the_environment(monkeypatch):
    """Spawned workers are this process's children; forked ones the forkserver's."""
    monkeypatch.setenv(WORKER_START_ENV, "spawn")
    assert pool_context().get_start_method() == "spawn"
    assert set(run_parallel(_parent, [1, 2], Backend("process", 2))) == {os.getpid()}
    if "forkserver" in mp.get_all_start_methods():
        monkeypatch.setenv(WORKER_START_ENV, "forkserver")
        parents = set(run_parallel(_parent, [1, 2], Backend("process", 2)))
        assert len(parents) == 1 and os.getpid() not in parents
    monkeypatch.setenv(WORKER_START_ENV, "fork")
    with pytest.raises(ValueError, match="BULLETRACE_WORKER_START='fork': expected forkserver or spawn"):
        pool_context()


_SHADOW_DRIVER = """
import bulletrace, os, sys
from bulletrace.pool.parallel import Backend, run_parallel

def where(item, shared):
    import bulletrace
    return bulletrace.__file__

if __name__ == "__main__":
    print(bulletrace.__file__)
    for f in run_parallel(where, [0, 1], Backend("process", 2)):
        print(f)
    from multiprocessing import forkserver
    import signal
    server = forkserver._forkserver._forkserver_pid
    os.kill(server, signal.SIGKILL)  # a server that died: the next pool starts another, as carefully
    os.waitid(os.P_PID, server, os.WEXITED | os.WNOWAIT)
    for f in run_parallel(where, [0, 1], Backend("process", 2)):
        print(f)
    assert forkserver._forkserver._forkserver_pid != server
"""


def test_pool_workers_import_the_drivers_bulletrace(tmp_path):
    """A driver started from a folder that holds another ``bulletrace`` (another checkout) gives
    its workers its own bulletrace, not the folder's: the forkserver starts without its working
    folder on its path (Python before 3.12.8 ignores the path multiprocessing hands it)."""
    shadow = tmp_path / "shadow"
    (shadow / "bulletrace").mkdir(parents=True)
    (shadow / "bulletrace" / "__init__.py").write_text("SHADOW = True\n")
    script = tmp_path / "driver" / "driver.py"
    script.parent.mkdir()
    script.write_text(_SHADOW_DRIVER)
    env = {k: v for k, v in os.environ.items() if k not in (WORKER_START_ENV, "PYTHONSAFEPATH")}
    env["PYTHONPATH"] = str(ROOT)  # the driver's bulletrace: this checkout's, whatever the folder
    out = subprocess.run([sys.executable, str(script)], cwd=shadow, capture_output=True, text=True, env=env,
                         check=True).stdout.split()
    assert len(out) == 5 and "shadow" not in out[0]
    assert out[1:] == [out[0]] * 4  # the first server's workers, then its successor's


def test_a_running_forkserver_leaves_the_environment_alone(monkeypatch):
    """Every pool asks for the server; only its start changes the environment (setenv while other
    threads run is unsafe in C)."""
    if "forkserver" not in mp.get_all_start_methods():
        pytest.skip("no forkserver on this platform")
    from bulletrace.pool.worker_start import ready_context

    monkeypatch.delenv(WORKER_START_ENV, raising=False)
    assert ready_context().get_start_method() == "forkserver"  # started now, or already running
    changed: list[str] = []
    monkeypatch.setattr(os, "putenv", lambda k, v: changed.append(k))
    monkeypatch.setattr(os, "unsetenv", lambda k: changed.append(k))
    ready_context()
    assert changed == []
