import os
import tempfile

# Generated textures go to a per-session cache so tests never depend on a user's cache.
os.environ.setdefault("BULLETRACE_CACHE", os.path.join(tempfile.gettempdir(), "bulletrace-test-cache"))


def pytest_collection_modifyitems(config, items):
    """Tests are ``integration`` unless their module (or they) say ``unit``: ``make test-fast`` runs
    the unit tests alone (pure functions, parsers, file formats: no flight, no training, no Ray)."""
    import pytest

    for item in items:
        if item.get_closest_marker("unit") is None:
            item.add_marker(pytest.mark.integration)



# A test that hangs (a deadlocked worker after a fork, a pool waiting on a dead process) is
# interrupted, as Ctrl-C would, so the run fails with the traceback of where it waited instead of
# holding CI to its limit; if even that does not end it, the process exits a minute later. Not a
# speed bound: the whole suite takes ~5 minutes on 2 cores and no test takes more than a few.
HANG_S = float(os.environ.get("BULLETRACE_TEST_HANG_S", "900"))
_watch = {}


def _hung(nodeid: str, stage: int) -> None:
    import faulthandler
    import signal
    import sys
    import threading

    if stage == 0:
        print(f"\n{nodeid}: still running after {HANG_S:.0f} s (BULLETRACE_TEST_HANG_S): interrupting it",
              file=sys.stderr, flush=True)
        _watch["timer"] = threading.Timer(60.0, _hung, args=(nodeid, 1))
        _watch["timer"].daemon = True
        _watch["timer"].start()
        os.kill(os.getpid(), signal.SIGINT)
    else:
        faulthandler.dump_traceback(all_threads=True)
        os._exit(3)


def pytest_runtest_call(item):
    import threading

    if HANG_S > 0:
        _watch["timer"] = threading.Timer(HANG_S, _hung, args=(item.nodeid, 0))
        _watch["timer"].daemon = True
        _watch["timer"].start()


def pytest_runtest_teardown(item, nextitem):
    timer = _watch.pop("timer", None)
    if timer is not None:
        timer.cancel()
