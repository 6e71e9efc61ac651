"""The process pool's worker-kill check, run by tests/test_parallel.py in a process of its own
(with ``-X faulthandler``), so that whatever a killed worker leaves behind cannot touch the
pytest process, and a driver that dies or hangs says how (its signal; its threads' tracebacks,
printed after 540 s at the latest).

Usage: python tests/pool_kill_check.py REFERENCE_FLIGHTS_DIR WORK_DIR  -> prints one JSON line.

The 8 evaluation flights with 2 pool workers, one of which is killed with SIGKILL once a first
flight is on disk; the flights must equal those flown in one process (REFERENCE_FLIGHTS_DIR).
The worker is found among this process's descendants by psutil (:func:`test_parallel.worker_pids`).
"""

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_parallel import EVAL, ORACLE, assert_same_episodes, kill_when_busy, worker_pids  # noqa: E402

from bulletrace.evaluation.protocol import evaluate  # noqa: E402
from bulletrace.pool.parallel import Backend  # noqa: E402


def main(reference: Path, work: Path) -> dict:
    killed: list[int] = []
    with kill_when_busy(work / "killed" / "flights", lambda: worker_pids("process"), killed):
        evaluate(ORACLE, EVAL, work / "killed", workers=Backend("process", 2), progress=False)
    return {"killed": killed, "same_after_kill": assert_same_episodes(reference, work / "killed" / "flights")}


if __name__ == "__main__":
    import faulthandler

    # A hang says where each thread waits (and ends this process) before the test's 600 s timeout,
    # itself under the suite's 900 s hang guard.
    faulthandler.dump_traceback_later(540, exit=True)
    print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2]))))
