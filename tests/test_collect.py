"""Collection: episodes on disk with their summary, front-end extras, and resume after kill -9."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bulletrace.collect import CollectConfig, collect
from bulletrace.dataset import EpisodeDataset, read_episode

ROOT = Path(__file__).resolve().parent.parent


def test_collect_writes_episodes_with_expert_labels(tmp_path):
    rows = collect(CollectConfig(laps=["train_01"], repetitions=2, perturb_pos=0.2, perturb_vel=0.5),
                   tmp_path, workers=1, progress=False)
    assert [r["episode"] for r in rows] == ["train_01_r00", "train_01_r01"]
    assert all(r["success"] for r in rows)
    ep, extras = read_episode(tmp_path / "train_01_r00.h5")
    assert extras["split"] == "train" and extras["lap"] == "train_01"
    np.testing.assert_array_equal(ep.command, ep.expert_command)  # the expert flew and labelled
    assert ep.expert_acting.all()
    # The two repetitions start from different perturbed states.
    ep1, _ = read_episode(tmp_path / "train_01_r01.h5")
    assert np.abs(ep.state[0, :3] - ep1.state[0, :3]).max() > 1e-3
    # A re-run has nothing left to do.
    assert collect(CollectConfig(laps=["train_01"], repetitions=2), tmp_path, progress=False) == []


def test_replay_with_camera_features_and_gaze(tmp_path):
    cfg = CollectConfig(laps=["test_02"], mode="replay", camera=True, width=160, height=120, camera_hz=10.0,
                        features=True, gaze=True)
    (row,) = collect(cfg, tmp_path, progress=False)
    ep, extras = read_episode(tmp_path / "test_02_r00.h5")
    assert ep.frames.shape[1:] == (120, 160, 3) and len(ep.frames) == len(ep.frame_t)
    np.testing.assert_allclose(ep.state[:, :3], ep.reference[:, :3], atol=1e-9)  # kinematic: on the lap
    f = extras["features"]
    assert f["sample"].shape == (len(ep.frame_t), 40, 5) and f["offsets"][-1] == len(f["tracks"])
    g = extras["gaze"]
    assert np.allclose(np.diff(g["t"]), 1 / 60) and g["px"].shape == (len(g["t"]), 2)
    assert row["gates"] == 10


def test_collection_killed_with_sigkill_resumes(tmp_path):
    out = tmp_path / "ds"
    cmd = [sys.executable, str(ROOT / "tools" / "collect.py"), "--out", str(out), "--laps", "train_02", "train_03",
           "train_04", "--workers", "1"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=ROOT)
    deadline = time.time() + 120
    while time.time() < deadline and not list(out.glob("*.h5")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted(p.name for p in out.glob("*.h5"))
    assert 1 <= len(done) < 3, done  # killed mid-collection
    first = out / done[0]
    mtime = first.stat().st_mtime_ns
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd=ROOT)
    ds = EpisodeDataset(out)
    assert ds.names() == ["train_02_r00", "train_03_r00", "train_04_r00"]
    assert first.stat().st_mtime_ns == mtime  # the complete episode was kept, not redone
    assert not list(out.glob(".*.tmp"))
