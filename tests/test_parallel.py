"""The parallel backends: the same seeds give the same episodes with either backend and any
number of workers, a worker killed with SIGKILL costs at most its flights (they are run
again), an item that kills its worker every time is reported, and stale temporary files are
cleaned only where their writer is known to be gone.

Ray runs on a local instance started here (2 CPUs, 127.0.0.1, no dashboard), shut down at the
end; faulthandler ends the test process if this module hangs for 10 minutes.
"""

import faulthandler
import multiprocessing as mp
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from bulletrace.collect import CollectConfig, collect
from bulletrace.dataset import EpisodeDataset, read_episode
from bulletrace.evaluation import EvalConfig, evaluate
from bulletrace.parallel import Backend, WorkerDied, run_parallel

ROOT = Path(__file__).resolve().parent.parent
ORACLE = str(ROOT / "models" / "oracle.pt")  # blind + position: flies without a camera (~1 s a flight)
EVAL = EvalConfig(laps=["test_00", "test_01", "test_02", "test_03"], repetitions=2)  # 8 flights
ARRAYS = ("t", "state", "reference", "command", "policy_command", "expert_command", "expert_acting",
          "label_fresh", "solve_ok", "frame_t")


@pytest.fixture(scope="module")
def local_ray():
    import ray

    faulthandler.dump_traceback_later(600, exit=True)  # bounded in time, whatever happens below
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1", log_to_driver=False,
             configure_logging=False, object_store_memory=256 * 1024 * 1024)
    try:
        yield ray
    finally:
        ray.shutdown()
        faulthandler.cancel_dump_traceback_later()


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


def test_evaluation_is_the_same_on_every_backend(reference_flights, local_ray, tmp_path):
    for label, backend in (("process2", Backend("process", 2)), ("ray2", Backend("ray", 2))):
        evaluate(ORACLE, EVAL, tmp_path / label, workers=backend, progress=False)
        assert assert_same_episodes(reference_flights, tmp_path / label / "flights") == 8


def test_collection_is_the_same_on_every_backend(local_ray, tmp_path):
    """The MPC expert from perturbed starts (its warm start is reset per flight, whatever ran before)."""
    cfg = CollectConfig(laps=["train_01"], repetitions=3, perturb_pos=0.2, perturb_vel=0.5, seed=4)
    collect(cfg, tmp_path / "one", workers=1, progress=False)
    collect(cfg, tmp_path / "ray", workers=Backend("ray", 2), progress=False)
    assert assert_same_episodes(tmp_path / "one", tmp_path / "ray") == 3


def _kill_when_busy(out: Path, find_pids, log: list) -> threading.Thread:
    """SIGKILL one worker as soon as a first flight is on disk and a worker is running one."""

    def watch():
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if list(out.glob("*.h5")):
                pids = find_pids()
                if pids:
                    os.kill(pids[0], signal.SIGKILL)
                    log.append(pids[0])
                    return
            time.sleep(0.02)

    th = threading.Thread(target=watch, daemon=True)
    th.start()
    return th


def _ray_task_pids() -> list[int]:
    """Ray workers running a task (their process title is ray::<function>)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if (d / "cmdline").read_bytes().startswith(b"ray::_ray_task"):
                    pids.append(int(d.name))
            except OSError:
                pass
    return pids


@pytest.mark.parametrize("kind", ["process", "ray"])
def test_killed_worker_costs_only_its_flight(kind, reference_flights, local_ray, tmp_path):
    if kind == "ray":
        find = _ray_task_pids
    else:
        def find():
            return [p.pid for p in mp.active_children()]
    killed: list[int] = []
    out = tmp_path / "eval"
    th = _kill_when_busy(out / "flights", find, killed)
    evaluate(ORACLE, EVAL, out, workers=Backend(kind, 2), progress=False)
    th.join(timeout=5)
    assert killed, "no worker was killed: the test did not test anything"
    assert assert_same_episodes(reference_flights, out / "flights") == 8  # every flight, as without the kill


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


@pytest.mark.parametrize("kind", ["process", "ray"])
def test_results_and_errors_of_the_function_itself(kind, local_ray):
    """operator.truediv(item, shared): importable everywhere, so it also runs on Ray workers."""
    import operator

    assert sorted(run_parallel(operator.truediv, [1, 2, 3, 4], Backend(kind, 2), shared=2)) == [0.5, 1.0, 1.5, 2.0]
    with pytest.raises(ZeroDivisionError):  # raised by fn: not retried, propagated as itself
        list(run_parallel(operator.truediv, [1, 2, 3, 4], Backend(kind, 2), shared=0))
