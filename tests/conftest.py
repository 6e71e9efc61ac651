import os
import tempfile

import pytest

# Generated textures go to a per-session cache so tests never depend on a user's cache.
os.environ.setdefault("BULLETRACE_CACHE", os.path.join(tempfile.gettempdir(), "bulletrace-test-cache"))


def pytest_collection_modifyitems(config, items):
    """Tests are ``integration`` unless their module (or they) say ``unit``: ``make test-fast`` runs
    the unit tests alone (pure functions, parsers, file formats: no flight, no training, no Ray)."""
    for item in items:
        if item.get_closest_marker("unit") is None:
            item.add_marker(pytest.mark.integration)


# A test that hangs (a deadlocked worker after a fork, a pool waiting on a dead process) is
# interrupted, as Ctrl-C would, so the run fails with the traceback of where it waited instead of
# holding CI to its limit; if even that does not end it, the process exits a minute later. Not a
# speed bound: the whole suite takes ~5 minutes on 2 cores and no test takes more than a few.
HANG_S = float(os.environ.get("BULLETRACE_TEST_HANG_S", "900"))


def _hung(nodeid: str, stage: int) -> None:
    import faulthandler
    import signal
    import sys
    import threading

    if stage == 0:
        print(f"\n{nodeid}: still running after {HANG_S:.0f} s (BULLETRACE_TEST_HANG_S): interrupting it",
              file=sys.stderr, flush=True)
        last = threading.Timer(60.0, _hung, args=(nodeid, 1))
        last.daemon = True
        last.start()
        os.kill(os.getpid(), signal.SIGINT)
    else:
        faulthandler.dump_traceback(all_threads=True)
        os._exit(3)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """The watch runs over a test's setup, call and teardown (fixtures can hang too)."""
    import threading

    timer = None
    if HANG_S > 0:
        timer = threading.Timer(HANG_S, _hung, args=(item.nodeid, 0))
        timer.daemon = True
        timer.start()
    try:
        yield
    finally:
        if timer is not None:
            timer.cancel()
