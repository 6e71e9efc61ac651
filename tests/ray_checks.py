"""The Ray backend's checks, run by tests/test_parallel.py in a process of their own (so that
Ray's start, worker kills and shutdown cannot touch the pytest process).

Usage: python tests/ray_checks.py REFERENCE_FLIGHTS_DIR WORK_DIR  -> prints one JSON line.

Starts the project's local Ray (``parallel.ray_session``: 2 CPUs, no dashboard) and lists every
listening socket of the Ray processes (this process and all its descendants: GCS, raylet,
agents, workers) with psutil, after the workers have started; then: the 8 evaluation flights with 2 Ray
workers; a perturbed MPC collection with 2 Ray workers; the same 8 flights while one running
Ray worker is killed with SIGKILL; the function's own error propagating; a researcher's own
policy (``fly --policy``: examples/reference_tracker.py) flown by Ray workers as by one process.
Shuts Ray down.
"""

import json
import operator
import sys
from pathlib import Path

import psutil

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parent.parent))  # examples/ (as fly --policy adds the cwd)
from test_parallel import EVAL, ORACLE, assert_same_episodes, kill_when_busy, ray_task_pids  # noqa: E402

from bulletrace.evaluation.protocol import EvalConfig, evaluate  # noqa: E402
from bulletrace.flights.collect import CollectConfig, collect  # noqa: E402
from bulletrace.pool.parallel import Backend, is_loopback, ray_session, run_parallel  # noqa: E402


def listening_sockets() -> list[list]:
    """[process name, ip, port] of every listening TCP/UDP socket of this process and its descendants."""
    me = psutil.Process()
    found = []
    for proc in [me, *me.children(recursive=True)]:
        try:
            name = proc.name()
            for c in proc.net_connections(kind="inet"):
                if c.status == psutil.CONN_LISTEN or (c.type == 2 and not c.raddr):  # TCP listen, bound UDP
                    found.append([name, c.laddr.ip, c.laddr.port])
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return sorted(found)


def main(reference: Path, work: Path) -> dict:
    out: dict = {}
    ray2 = Backend("ray", 2)
    ray = ray_session(ray2)
    try:
        out["node_ip"] = ray.util.get_node_ip_address()
        sorted(run_parallel(operator.truediv, [1, 2, 3, 4], ray2, shared=2))  # the workers are up
        out["listening"] = listening_sockets()
        out["all_loopback"] = bool(out["listening"]) and all(is_loopback(ip) for _, ip, _ in out["listening"])
        evaluate(ORACLE, EVAL, work / "eval", workers=ray2, progress=False)
        out["same_evaluation"] = assert_same_episodes(reference, work / "eval" / "flights")
        cfg = CollectConfig(laps=["train_01"], repetitions=3, perturb_pos=0.2, perturb_vel=0.5, seed=4)
        collect(cfg, work / "collect_one", workers=1, progress=False)
        collect(cfg, work / "collect_ray", workers=ray2, progress=False)
        out["same_collection"] = assert_same_episodes(work / "collect_one", work / "collect_ray")
        killed: list[int] = []
        with kill_when_busy(work / "killed" / "flights", ray_task_pids, killed):
            evaluate(ORACLE, EVAL, work / "killed", workers=ray2, progress=False)
        out["killed"] = killed
        out["same_after_kill"] = assert_same_episodes(reference, work / "killed" / "flights")
        own, cfg_own = "policy:examples.reference_tracker:factory", EvalConfig(laps=["test_03"], repetitions=2)
        evaluate(own, cfg_own, work / "own_one", workers=1, progress=False)
        evaluate(own, cfg_own, work / "own_ray", workers=ray2, progress=False)
        out["same_user_policy"] = assert_same_episodes(work / "own_one" / "flights", work / "own_ray" / "flights")
        out["results"] = sorted(run_parallel(operator.truediv, [1, 2, 3, 4], ray2, shared=2))
        try:
            list(run_parallel(operator.truediv, [1, 2, 3, 4], ray2, shared=0))
            out["error"] = None
        except ZeroDivisionError as e:  # raised by the function: not retried, an instance of its own type
            out["error"], out["error_message"] = "ZeroDivisionError", str(e)[-300:]
    finally:
        ray.shutdown()
    return out


if __name__ == "__main__":
    print(json.dumps(main(Path(sys.argv[1]), Path(sys.argv[2]))))
