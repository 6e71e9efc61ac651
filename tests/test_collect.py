"""Collection: episodes on disk with their summary, front-end extras, and resume after kill -9."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bulletrace.dataset import EpisodeDataset, read_episode
from bulletrace.flights.collect import CollectConfig, collect

ROOT = Path(__file__).resolve().parent.parent


def test_collect_writes_episodes_with_expert_labels(tmp_path):
    cfg = CollectConfig(laps=["train_01"], repetitions=2, perturb_pos=0.2, perturb_vel=0.5)
    rows = collect(cfg, tmp_path, workers=1, progress=False)
    assert [r["episode"] for r in rows] == ["train_01_r00", "train_01_r01"]
    assert all(r["success"] for r in rows)
    ep, extras = read_episode(tmp_path / "train_01_r00.h5")
    assert extras["split"] == "train" and extras["lap"] == "train_01"
    # The expert flew: its 20 Hz solves are the fresh labels (every 5th 100 Hz row), all successful.
    assert ep.expert_acting.all() and ep.label_fresh.sum() == len(np.arange(0, ep.t[-1] - ep.t[0] + 1e-9, 0.05))
    np.testing.assert_allclose(np.diff(ep.t[ep.label_fresh]), 0.05, atol=1e-9)
    assert ep.solve_ok[ep.label_fresh].all()
    # The two repetitions start from different perturbed states.
    ep1, _ = read_episode(tmp_path / "train_01_r01.h5")
    assert np.abs(ep.state[0, :3] - ep1.state[0, :3]).max() > 1e-3
    # A re-run has nothing left to do.
    assert collect(cfg, tmp_path, progress=False) == []


def test_replay_with_camera_features_and_gaze(tmp_path):
    cfg = CollectConfig(laps=["test_02"], mode="replay", camera=True, width=160, height=120, camera_hz=10.0,
                        features=True, gaze=True)
    (row,) = collect(cfg, tmp_path, progress=False)
    ep, extras = read_episode(tmp_path / "test_02_r00.h5")
    assert ep.frames.shape[1:] == (120, 160, 3) and len(ep.frames) == len(ep.frame_t)
    np.testing.assert_allclose(ep.state[:, :3], ep.reference[:, :3], atol=1e-9)  # kinematic: on the lap
    f = ep.front_end
    assert f["tracks"].shape == (len(ep.frame_t), 40, 5) and f["tracks_valid"][1:].all()
    assert np.median(f["n_tracks"]) >= 40 and np.abs(f["tracks"][..., :2]).max() < 1.5  # normalised coordinates
    g = extras["gaze"]
    assert np.allclose(np.diff(g["t"]), 1 / 60) and g["px"].shape == (len(g["t"]), 2)
    assert row["gates"] == 10


def test_collection_killed_with_sigkill_mid_write_resumes(tmp_path):
    """SIGKILL while an episode file is being written (frames make each write take ~0.3 s)."""
    out = tmp_path / "ds"
    cmd = [sys.executable, "-m", "bulletrace", "collect", "--out", str(out), "--laps", "train_02", "train_03",
           "train_04", "--workers", "1", "--camera", "--camera-hz", "10"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=ROOT)
    killed_during_write = False
    try:
        while proc.poll() is None:
            if list(out.glob("*.h5")) and list(out.glob(".*.h5.*.tmp")):
                proc.send_signal(signal.SIGKILL)
                killed_during_write = True
                break
            time.sleep(0.003)
    finally:
        proc.kill()
        proc.wait()
    assert killed_during_write, proc.stderr.read().decode()[-2000:]
    assert list(out.glob(".*.tmp"))  # the interrupted write's leftover
    done = sorted(p.name for p in out.glob("*.h5"))
    assert 1 <= len(done) < 3, done
    first = out / done[0]
    mtime = first.stat().st_mtime_ns
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=ROOT)
    ds = EpisodeDataset(out)
    assert ds.names() == ["train_02_r00", "train_03_r00", "train_04_r00"]
    assert first.stat().st_mtime_ns == mtime  # the complete episode was kept, not redone
    assert not list(out.glob(".*.tmp"))
    for name in ds.names():
        ep, _ = read_episode(ds.path(name))
        assert ep.success and ep.frames is not None and len(ep.frames) == len(ep.frame_t)
