"""Episode files: exact round trip, atomic writes, resumable index."""

import numpy as np

from bulletrace.dataset import EpisodeDataset, is_complete, read_episode, write_episode
from bulletrace.rollout import Episode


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


def test_interrupted_write_leaves_no_episode(tmp_path):
    (tmp_path / ".lap_00.h5.999999999.tmp").write_bytes(b"partial")  # what a kill -9 mid-write leaves
    ds = EpisodeDataset(tmp_path)
    assert not ds.has("lap_00") and len(ds) == 0
    assert not list(tmp_path.glob(".*.tmp"))  # the dead writer's leftover is removed
    ds.add("lap_00", fake_episode(), {"gates": 2})
    assert ds.has("lap_00") and is_complete(ds.path("lap_00"))


def test_index_recovers_files_written_before_a_stop(tmp_path):
    ds = EpisodeDataset(tmp_path)
    ds.add("a", fake_episode(seed=1), {"gates": 1})
    write_episode(tmp_path / "b.h5", fake_episode(seed=2), summary={"gates": 7})  # renamed, index not updated
    ds2 = EpisodeDataset(tmp_path)
    assert ds2.names() == ["a", "b"] and ds2.index["b"]["recovered"] and ds2.index["b"]["gates"] == 7
    names = [n for n, _, _ in ds2]
    assert names == ["a", "b"]
