"""The suite's hang guard (tests/conftest.py): a test that hangs fails the run instead of holding it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.unit


def test_a_test_stuck_in_its_fixture_is_interrupted_and_fails_the_run(tmp_path):
    """A fixture blocked on a lock for ever: with the guard at 2 s the run ends, rc 2, at that line."""
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_stuck.py").write_text(
        "import threading\nimport pytest\n\n\n@pytest.fixture\ndef stuck():\n"
        "    lock = threading.Lock()\n    lock.acquire()\n    lock.acquire()  # never returns\n\n\n"
        "def test_stuck(stuck):\n    pass\n\n\ndef test_fine():\n    pass\n")
    report = tmp_path / "hang-report.txt"
    env = {**os.environ, "BULLETRACE_TEST_HANG_S": "2", "BULLETRACE_HANG_REPORT": str(report)}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                          str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    out = run.stdout + run.stderr
    assert run.returncode == 2, out
    assert "KeyboardInterrupt" in out and "test_stuck.py:9" in out, out
    # Written down too, with where every thread waited (what CI shows of a hung xdist worker)
    text = report.read_text()
    assert "test_stuck.py::test_stuck: still running after 2 s" in text and "test_stuck.py\", line 9" in text, text
    # Without the guard the same run would wait for ever; a fine test alone passes under it.
    fine = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                           str(tmp_path), "-k", "fine"], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path, env=env)
    assert fine.returncode == 0, fine.stdout + fine.stderr


def test_a_test_that_outlives_the_interrupt_ends_its_process_and_is_written_down(tmp_path):
    """A test that catches the interrupt and waits again (a pool's shutdown joining a stuck thread):
    its process exits with code 3, and the report holds both tracebacks."""
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_stubborn.py").write_text(
        "import threading\n\n\ndef test_stubborn():\n    lock = threading.Lock()\n    lock.acquire()\n"
        "    try:\n        lock.acquire()\n    finally:\n        lock.acquire()  # waits again\n")
    report = tmp_path / "hang-report.txt"
    env = {**os.environ, "BULLETRACE_TEST_HANG_S": "2", "BULLETRACE_TEST_HANG_GRACE_S": "2",
           "BULLETRACE_HANG_REPORT": str(report)}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-p", "no:xdist",
                          str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert run.returncode == 3, run.stdout + run.stderr
    text = report.read_text()
    assert "still running after 2 s" in text and "still running 2 s after the interrupt" in text, text
    assert 'test_stubborn.py", line 10' in text, text  # where it waited the second time


def test_a_report_that_cannot_be_written_does_not_stop_the_guard(tmp_path):
    """The report's folder missing: the stuck test is still interrupted and the run fails."""
    shutil.copy(Path(__file__).with_name("conftest.py"), tmp_path / "conftest.py")
    (tmp_path / "test_stuck.py").write_text(
        "import threading\n\n\ndef test_stuck():\n    lock = threading.Lock()\n    lock.acquire()\n"
        "    lock.acquire()\n")
    env = {**os.environ, "BULLETRACE_TEST_HANG_S": "2", "BULLETRACE_HANG_REPORT": str(tmp_path / "no" / "r.txt")}
    run = subprocess.run([sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider", "-p", "no:xdist",
                          str(tmp_path)], capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    out = run.stdout + run.stderr
    assert run.returncode == 2 and "KeyboardInterrupt" in out, out
    assert "could not be written" in out, out
