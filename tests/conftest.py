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
HANG_GRACE_S = float(os.environ.get("BULLETRACE_TEST_HANG_GRACE_S", "60"))  # after the interrupt
# Where a hang is written down (what pytest-xdist shows of a worker that had to exit is one line,
# "node down"): every thread's traceback at the interrupt and at the exit. .ci/run prints it.
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HANG_REPORT = os.environ.get("BULLETRACE_HANG_REPORT", os.path.join(_ROOT, "hang-report.txt"))


def _report_hang(text: str) -> None:
    """On stderr, and with every thread's traceback in HANG_REPORT; never raises (the guard's
    interrupt and exit must follow whatever happens to the report)."""
    import faulthandler
    import sys

    print(f"\n{text}", file=sys.stderr, flush=True)
    try:
        with open(HANG_REPORT, "a") as f:
            f.write(f"{text} (pid {os.getpid()}); every thread:\n")
            f.flush()
            faulthandler.dump_traceback(file=f, all_threads=True)
            f.write("\n")
    except OSError as e:
        print(f"the hang report {HANG_REPORT} could not be written ({e})", file=sys.stderr, flush=True)


def _hung(nodeid: str, stage: int) -> None:
    import signal
    import threading

    if stage == 0:
        _report_hang(f"{nodeid}: still running after {HANG_S:.0f} s (BULLETRACE_TEST_HANG_S): interrupting it")
        last = threading.Timer(HANG_GRACE_S, _hung, args=(nodeid, 1))
        last.daemon = True
        last.start()
        # To the main thread itself: a process-directed kill() may be taken by this timer thread (the
        # one running), and then the main thread's blocking wait is never woken (seen under load).
        signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)
    else:
        try:
            _report_hang(f"{nodeid}: still running {HANG_GRACE_S:.0f} s after the interrupt: this test process "
                         "exits (code 3)")
        finally:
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


def pytest_configure(config):
    """The guard's interrupt needs Python's SIGINT handler: a suite started in the background by a
    non-interactive shell (``make test &``) inherits SIGINT ignored, and Python then installs none,
    so the interrupt would do nothing and every hang would wait for the grace period's exit.
    """
    import signal

    if HANG_S > 0 and signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)
