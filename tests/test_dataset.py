"""Episode files: exact round trip, atomic writes, resumable index."""

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

from bulletrace.dataset import CorruptEpisodeError, EpisodeDataset, read_episode, write_episode
from bulletrace.types import Episode

pytestmark = pytest.mark.unit  # make test-fast


def fake_episode(n=50, frames=3, seed=0) -> Episode:
    rng = np.random.default_rng(seed)
    return Episode(t=np.arange(n) * 0.01, state=rng.normal(size=(n, 13)), reference=rng.normal(size=(n, 13)),
                   command=rng.normal(size=(n, 4)), expert_command=rng.normal(size=(n, 4)),
                   policy_command=rng.normal(size=(n, 4)), expert_acting=rng.random(n) > 0.5,
                   frame_t=np.arange(frames) / 15, frames=rng.integers(0, 255, (frames, 30, 40, 3), dtype=np.uint8),
                   events={"gate_times": [0.1, 0.2], "collision": None, "lap_complete": False},
                   meta={"track": "flat", "seed": 3})


def test_round_trip_is_exact(tmp_path):
    ep = fake_episode()
    extras = {"gaze": {"t": np.arange(5.0), "px": np.ones((5, 2))}, "tracks": np.zeros((3, 40, 5), np.float32),
              "split": "train"}
    write_episode(tmp_path / "a.h5", ep, extras)
    back, ex = read_episode(tmp_path / "a.h5")
    for name in ("t", "state", "reference", "command", "expert_command", "policy_command", "expert_acting",
                 "frame_t", "frames"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ep, name))
    assert back.events == ep.events and back.meta == ep.meta
    np.testing.assert_array_equal(ex["gaze"]["px"], extras["gaze"]["px"])
    assert ex["tracks"].dtype == np.float32 and ex["split"] == "train"


_WRITER = """
import sys, numpy as np
sys.path.insert(0, {tests!r})
from test_dataset import fake_episode
from bulletrace.dataset import write_episode
ep = fake_episode(n=20000, frames=400)  # ~1.4 MB of frames per file, written frame by frame
ep.frames[:] = np.random.default_rng(1).integers(0, 255, ep.frames.shape, dtype=np.uint8)  # incompressible
i = 0
while True:
    write_episode({root!r} + f"/ep_{{i:04d}}.h5", ep, summary={{"i": i}})
    i += 1
"""


def test_writer_killed_mid_write_leaves_no_episode(tmp_path):
    """A process writing episodes in a loop is killed with SIGKILL while a .tmp file exists."""
    code = _WRITER.format(tests=str(Path(__file__).parent), root=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        # Kill while a temporary file is being written, after at least one complete episode.
        for _ in range(100000):
            if proc.poll() is not None:
                break
            if list(tmp_path.glob("ep_*.h5")) and list(tmp_path.glob(".ep_*.tmp")):
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.002)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    leftovers = list(tmp_path.glob(".ep_*.tmp"))
    assert leftovers, "the kill did not land during a write"
    ds = EpisodeDataset(tmp_path)  # the dead writer's temporary file is removed ...
    assert not list(tmp_path.glob(".*.tmp"))
    done = sorted(p.stem for p in tmp_path.glob("ep_*.h5"))
    assert ds.names() == done and len(done) >= 1  # ... and every listed episode is whole
    for name in done:
        back, _ = read_episode(ds.path(name))
        assert back.frames.shape == (400, 30, 40, 3)


def test_corrupt_episode_is_reported_and_dropped(tmp_path):
    ds = EpisodeDataset(tmp_path)
    for name in ("a", "b", "c"):
        ds.add(name, fake_episode(seed=ord(name)), {"gates": 1})
    data = ds.path("b").read_bytes()
    ds.path("b").write_bytes(data[: len(data) // 2])  # truncated, e.g. a disk that filled up
    ds.path("c").write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 100)  # damaged header
    with pytest.raises(CorruptEpisodeError, match=r"b\.h5: not a readable bulletrace episode file"):
        read_episode(ds.path("b"))
    with pytest.warns(RuntimeWarning, match=r"2 corrupt episode file\(s\) dropped.*b\.h5.*c\.h5"):
        ds2 = EpisodeDataset(tmp_path)
    assert ds2.names() == ["a"] and not ds2.has("b") and not ds2.has("c")
    assert sorted(json.loads((tmp_path / "index.json").read_text())) == ["a"]  # the index says so too
    assert [n for n, _, _ in ds2] == ["a"]
    ds2.add("b", fake_episode(seed=5), {"gates": 2})  # the next collection writes it again
    with pytest.warns(RuntimeWarning, match=r"1 corrupt episode file\(s\).*c\.h5"):
        assert EpisodeDataset(tmp_path).names() == ["a", "b"]


def test_format_1_files_are_read(tmp_path):
    ep = fake_episode()
    write_episode(tmp_path / "old.h5", ep)
    with h5py.File(tmp_path / "old.h5", "a") as f:  # what bulletrace 0.1 wrote
        del f["label_fresh"], f["solve_ok"]
        f.attrs["format_version"] = 1
    back, _ = read_episode(tmp_path / "old.h5")
    np.testing.assert_array_equal(back.state, ep.state)
    assert back.label_fresh.shape == (50,) and not back.label_fresh.any() and back.front_end == {}


def test_front_end_outputs_round_trip(tmp_path):
    ep = fake_episode()
    ep.front_end = {"tracks": np.random.default_rng(0).normal(size=(3, 40, 5)).astype(np.float32),
                    "tracks_valid": np.array([True, False, True])}
    ep.label_fresh[::4] = True
    write_episode(tmp_path / "a.h5", ep)
    back, _ = read_episode(tmp_path / "a.h5")
    np.testing.assert_array_equal(back.front_end["tracks"], ep.front_end["tracks"])
    np.testing.assert_array_equal(back.front_end["tracks_valid"], [True, False, True])
    np.testing.assert_array_equal(back.label_fresh, ep.label_fresh)


def test_index_recovers_files_written_before_a_stop(tmp_path):
    ds = EpisodeDataset(tmp_path)
    ds.add("a", fake_episode(seed=1), {"gates": 1})
    write_episode(tmp_path / "b.h5", fake_episode(seed=2), summary={"gates": 7})  # renamed, index not updated
    ds2 = EpisodeDataset(tmp_path)
    assert ds2.names() == ["a", "b"] and ds2.index["b"]["recovered"] and ds2.index["b"]["gates"] == 7
    names = [n for n, _, _ in ds2]
    assert names == ["a", "b"]
