"""Feature tracks on frames rendered along a reference lap of the flat track (400×300)."""

import numpy as np
from helpers import HoverPolicy

from bulletrace.flights.rollout import RolloutConfig, rollout
from bulletrace.sim.camera import CameraConfig
from bulletrace.sim.track import load_track
from bulletrace.sim.world import World, WorldConfig
from bulletrace.trajectory import lap_dir, load_lap
from bulletrace.vision.features import FeatureTracker, sample_tracks


def test_enough_features_along_a_lap():
    track = load_track("flat")
    lap = load_lap(lap_dir("flat") / "test_07.csv", track)
    with World(track, WorldConfig(camera=CameraConfig(width=400, height=300))) as w:
        ep = rollout(w, HoverPolicy(15.0), reference=lap, config=RolloutConfig(camera_hz=15.0, kinematic=True))
        tracker = FeatureTracker(w.camera.K)
    counts, samples = [], []
    rng = np.random.default_rng(0)
    for t, frame in zip(ep.frame_t, ep.frames):
        res = tracker.track(frame, float(t))
        counts.append(len(res.ids))
        s, ok = sample_tracks(res.tracks, 40, rng=rng)
        samples.append(ok)
    counts = np.array(counts)
    assert len(counts) > 150
    assert np.mean(counts >= 40) >= 0.95, np.percentile(counts, [1, 5, 50])
    assert all(samples[1:])
