"""The pilots' gaze model along reference laps, and the reader for real gaze logs."""

import numpy as np
import pytest

from bulletrace.sim.camera import CameraConfig, CameraModel
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap
from bulletrace.vision.attention.gaze import GazeConfig, load_gaze_log, model_gaze

pytestmark = pytest.mark.unit  # make test-fast


@pytest.fixture(scope="module")
def setup():
    track = load_track("flat")
    lap = load_lap(lap_dir("flat") / "train_05.csv", track)
    cam = CameraModel(CameraConfig(width=800, height=600))
    return track, lap, cam


def test_gaze_fixates_the_upcoming_gate(setup):
    track, lap, cam = setup
    cfg = GazeConfig(noise_deg=0.0, bias_m=0.0)
    g = model_gaze(lap, track, cam, np.random.default_rng(0), cfg)
    assert np.allclose(np.diff(g.t), 1 / 60)
    s = lap.sample(g.t)
    err = []
    for k in np.where(g.target >= 0)[0]:
        uv, _ = cam.project(track.positions[g.target[k]][None], s.p[k], s.q[k])
        err.append(np.linalg.norm(g.px[k] - uv[0]))
    err = np.array(err)
    # Mostly on the gate centre (pursuit lag and saccades account for the rest).
    assert np.median(err) < 15.0 and np.mean(err < 60.0) > 0.9
    # Every gate gets fixated, in order.
    seen = [t for t in g.target if t >= 0]
    firsts = [seen.index(i) for i in range(1, track.n_gates) if i in seen]
    assert len(firsts) >= track.n_gates - 2 and firsts == sorted(firsts)


def test_saccade_to_next_gate_before_passing(setup):
    track, lap, cam = setup
    cfg = GazeConfig(noise_deg=0.0)
    g = model_gaze(lap, track, cam, np.random.default_rng(1), cfg)
    lead = cfg.saccade_lead_s
    for i in range(2, 10):
        after = g.t >= lap.gate_times[i - 1] - lead + 1 / 60
        before = (g.t < lap.gate_times[i - 1] - lead) & (g.t >= lap.gate_times[i - 2] - lead + 1 / 60)
        # Before the lead: fixating gate i-1 (or nothing in view); after it: never gate i-1 any more.
        assert not np.any(g.target[after] == i - 1)
        assert np.all(np.isin(g.target[before], [i - 1, -1]))


def test_fallback_is_direction_of_flight(setup):
    track, lap, cam = setup
    g = model_gaze(lap, track, cam, np.random.default_rng(2), GazeConfig(noise_deg=0.0))
    s = lap.sample(g.t)
    k = np.where(g.target == -1)[0]
    k = k[k > 30]  # settled
    assert len(k) > 0
    cfg = GazeConfig()
    ahead = s.p[k] + cfg.lookahead_m * s.v[k] / np.linalg.norm(s.v[k], axis=1, keepdims=True)
    uv = np.array([cam.project(a[None], p, q)[0][0] for a, p, q in zip(ahead, s.p[k], s.q[k])])
    uv = np.clip(uv, 0, [cam.cfg.width - 1, cam.cfg.height - 1])  # looked at from the screen's edge
    d = np.linalg.norm(g.px[k] - uv, axis=1)
    assert np.nanmedian(d) < 40.0


def test_seeded_and_noisy(setup):
    track, lap, cam = setup
    a = model_gaze(lap, track, cam, np.random.default_rng(5))
    b = model_gaze(lap, track, cam, np.random.default_rng(5))
    c = model_gaze(lap, track, cam, np.random.default_rng(6))
    np.testing.assert_array_equal(a.px, b.px)
    assert np.nanmax(np.abs(a.px - c.px)) > 1.0
    assert a.in_image.mean() > 0.99  # pilots look at the screen: gaze stays in the image


def test_gaze_log_reader(tmp_path):
    p = tmp_path / "gaze.csv"
    t = np.arange(0, 1.0, 1 / 120)
    rows = ["t,x,y"] + [f"{ti:.6f},{0.25 + 0.5 * ti:.6f},{0.5:.6f}" for ti in t]
    for k in range(40, 60):  # a dropout of 1/6 s
        rows[k + 1] = f"{t[k]:.6f},,"
    p.write_text("\n".join(rows) + "\n")
    g = load_gaze_log(p, 800, 600)
    assert np.allclose(np.diff(g.t), 1 / 60)
    ok = np.isfinite(g.px[:, 0])
    np.testing.assert_allclose(g.px[ok, 0], (0.25 + 0.5 * g.t[ok]) * 800 - 0.5, atol=1e-3)
    np.testing.assert_allclose(g.px[ok, 1], 0.5 * 600 - 0.5, atol=1e-9)
    assert (~ok).sum() >= 1 and (g.target == -1).all()
    flipped = load_gaze_log(p, 800, 600, origin="bottom-left")
    np.testing.assert_allclose(flipped.px[ok, 1], 0.5 * 600 - 0.5, atol=1e-9)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x\n0,0.5\n")
    with pytest.raises(ValueError, match="lacks column"):
        load_gaze_log(bad, 800, 600)
