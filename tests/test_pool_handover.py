"""A pool worker's result on its way to the driver (bulletrace.pool.results), through real pools:
a worker killed while it hands 64 MB over costs a retry, never a hang; results and exceptions on
either side of INLINE_BYTES arrive as returned and raised. (Each path alone: tests/test_pool_results.py.)"""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from helpers import signal_name

from bulletrace.pool.parallel import Backend, run_parallel

ROOT = Path(__file__).resolve().parent.parent


_HANDOVER_DRIVER = """
import os, signal, sys, threading, time
from pathlib import Path
from bulletrace.pool.parallel import Backend, run_parallel

SIZE = 64 << 20
# the old path (the pool's pipe), the new one (bulletrace/pool/results.py)
HANDOVER = {("connection.py", "_send"), ("results.py", "spool_result")}


def kill_during_handover():
    main = threading.main_thread().ident
    while True:
        frame = sys._current_frames().get(main)
        while frame is not None:
            if (Path(frame.f_code.co_filename).name, frame.f_code.co_name) in HANDOVER:
                open(sys.argv[1] + ".killed", "w").close()
                os.kill(os.getpid(), signal.SIGKILL)
            frame = frame.f_back
        time.sleep(0.0005)


def big(item, marker):
    if item == 0 and not os.path.exists(marker):  # first try: killed while its result is handed over
        open(marker, "w").close()
        threading.Thread(target=kill_during_handover, daemon=True).start()
    return bytes([item]) * SIZE


if __name__ == "__main__":
    import faulthandler

    faulthandler.dump_traceback_later(240, exit=True)  # a hang says where it waits, before the test's timeout
    print(sorted((r[0], len(r)) for r in run_parallel(big, [0, 1], Backend("process", 2), shared=sys.argv[1])))
"""


def test_a_worker_killed_while_handing_over_a_large_result_costs_a_retry(tmp_path):
    """A worker SIGKILLed while its 64 MB result is on its way to the driver: the item is run again
    and the run ends. (Through the pool's pipe, half a message would block the pool's reader for
    ever: bulletrace.pool.results.) The kill is timed by the worker's own stack, not by a clock."""
    import shutil
    import tempfile

    script = tmp_path / "handover.py"
    script.write_text(_HANDOVER_DRIVER)
    # The driver's temporary folder, short: multiprocessing puts its forkserver's socket there too
    # (an AF_UNIX path has at most 107 bytes; pytest's tmp_path under xdist can be longer).
    temp = Path(tempfile.mkdtemp(prefix="bt-"))
    try:
        res = subprocess.run([sys.executable, "-X", "faulthandler", str(script), str(tmp_path / "tried")], cwd=ROOT,
                             capture_output=True, text=True, timeout=300,  # the old pipe path hung here
                             env={**os.environ, "TMPDIR": str(temp)})
        assert res.returncode == 0, f"{signal_name(res.returncode)}: {res.stderr[-3000:]}"
        assert (tmp_path / "tried.killed").exists(), "the worker was not killed during the handover: nothing tested"
        assert res.stdout.split("\n")[-2] == f"[(0, {64 << 20}), (1, {64 << 20})]"
        assert list(temp.glob("bulletrace-results-*")) == []  # the killed worker's partial file went with its folder
    finally:
        shutil.rmtree(temp, ignore_errors=True)


def test_large_and_small_results_arrive_as_returned_and_leave_no_file(tmp_path, monkeypatch):
    """Results on either side of pool_results.INLINE_BYTES come back equal through a pool; the folder
    that carried the large ones is gone when the pool is done (tests/test_pool_results.py: each path alone)."""
    import tempfile

    from bulletrace.pool.results import INLINE_BYTES
    from bulletrace.pool.worker_start import ready_context

    ready_context()  # the forkserver first: its socket goes in the temporary folder too, and tmp_path can be too long
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the driver's temporary folder, here
    sizes = [0, INLINE_BYTES // 2, INLINE_BYTES * 4, 3 << 20]
    got = sorted(run_parallel(_ones, sizes, Backend("process", 2)), key=len)
    assert [len(g) for g in got] == sizes and all(g == b"\1" * len(g) for g in got)
    assert list(tmp_path.glob("bulletrace-results-*")) == [] and list(tmp_path.glob("*.pkl")) == []


def _ones(item: int, shared: object) -> bytes:
    return b"\1" * item


def _raise_long(item: int, shared: object) -> None:
    raise ValueError("x" * item)


def test_an_exception_of_any_size_is_raised_as_itself_with_the_workers_traceback():
    """A worker's exception is raised in the driver as itself; a long one (over a pipe's atomic
    piece with its traceback) comes through a file, as large results do."""
    from bulletrace.pool.results import INLINE_BYTES

    for n in (10, 4 * INLINE_BYTES):
        with pytest.raises(ValueError) as err:
            list(run_parallel(_raise_long, [n, n], Backend("process", 2)))
        assert str(err.value) == "x" * n
        assert "_raise_long" in str(err.value.__cause__)  # where it was raised, in the worker
