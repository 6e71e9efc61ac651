"""How a pool worker's result reaches the driver (bulletrace.pool.results), each path alone: small
results as they are, large ones and long exceptions through a file, a missing file said in one
line, a killed driver's folder removed by the next pool. (Through a real pool, and a worker killed
mid-handover: tests/test_parallel.py.)"""

import os
from pathlib import Path

import numpy as np
import pytest

from bulletrace.pool.results import INLINE_BYTES, Raised, Spooled, spool_result, unspool

pytestmark = pytest.mark.unit


def test_small_results_stay_large_ones_go_through_a_file(tmp_path):
    small, large = b"\1" * (INLINE_BYTES // 2), np.arange(INLINE_BYTES, dtype=np.float64)
    assert spool_result(small, str(tmp_path)) is small  # through the pipe as it is
    note = spool_result(large, str(tmp_path))
    assert isinstance(note, Spooled) and Path(note.path).stat().st_size == note.size
    assert list(tmp_path.glob("*.tmp")) == []  # renamed into place
    assert np.array_equal(unspool(note), large) and not Path(note.path).exists()
    with pytest.raises(RuntimeError, match="a pool worker's result is gone"):
        unspool(note)


def test_a_spooled_file_of_the_wrong_length_is_refused(tmp_path):
    note = spool_result(np.zeros(INLINE_BYTES), str(tmp_path))
    with open(note.path, "ab") as f:
        f.write(b"x")
    with pytest.raises(RuntimeError, match=f"has {note.size + 1} bytes, its worker wrote {note.size}"):
        unspool(note)


def test_a_long_exception_goes_through_a_file_and_is_raised_as_itself(tmp_path):
    try:
        raise ValueError("x" * (4 * INLINE_BYTES))
    except ValueError as e:
        note = spool_result(Raised.of(e), str(tmp_path))
    assert isinstance(note, Spooled)  # not through the pipe
    with pytest.raises(ValueError, match="x" * 100) as err:
        unspool(note)
    assert "test_a_long_exception_goes_through_a_file" in str(err.value.__cause__)  # where it was raised


def test_a_killed_drivers_result_folder_is_removed_by_the_next_pool(tmp_path, monkeypatch):
    """Only this host's folders whose driver is gone; a live driver's and another host's stay."""
    import tempfile

    from bulletrace.files import host_tag
    from bulletrace.pool.results import SPOOL_PREFIX, make_spool

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = 2**22 + 12345  # above the default pid_max: no such process
    gone = tmp_path / f"{SPOOL_PREFIX}{host_tag()}-{dead}-abc"
    alive = tmp_path / f"{SPOOL_PREFIX}{host_tag()}-{os.getpid()}-def"
    other = tmp_path / f"{SPOOL_PREFIX}otherhost-{dead}-ghi"
    for d in (gone, alive, other):
        d.mkdir()
        (d / "result-x.pkl").write_bytes(b"partial")
    new = Path(make_spool())
    assert not gone.exists() and alive.exists() and other.exists()
    assert new.parent == tmp_path and new.name.startswith(f"{SPOOL_PREFIX}{host_tag()}-{os.getpid()}-")
