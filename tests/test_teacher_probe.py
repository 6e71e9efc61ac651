"""The teacher probe's pieces: progress along a lap, the next gate in the body frame, the R² fit."""

import numpy as np
import pytest

from bulletrace.control.privileged import gate_centre_body
from bulletrace.control.teachers import progress_times
from bulletrace.evaluation.teacher_probe import fit_r2
from bulletrace.geometry import quat_from_yaw
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap

pytestmark = pytest.mark.unit  # make test-fast


def test_progress_recovers_a_known_lag_and_lead():
    """On the reference's own path, flown 0.2 s late, τ is the reference time of each position
    (within the search step), not the clock."""
    lap = load_lap(lap_dir("flat") / "test_00.csv", load_track("flat"))
    t = np.arange(1.0, 4.0, 0.04)
    p = lap.sample(t - 0.2).p  # 0.2 s behind the clock
    tau = progress_times(p, t, lap)
    np.testing.assert_allclose(tau[5:], t[5:] - 0.2, atol=0.006)  # the first rows catch up from tau = t


def test_gate_centre_in_the_body_frame():
    track = load_track("flat")
    g = track.spec.gates[0]
    yaw = float(np.radians(g.yaw_deg))
    p = np.asarray(g.position) - 3.0 * np.array([np.cos(yaw), np.sin(yaw), 0.0])  # 3 m before it, facing it
    c = gate_centre_body(track, np.array([0]), p[None], quat_from_yaw(yaw)[None])
    np.testing.assert_allclose(c[0], [3.0, 0.0, 0.0], atol=1e-9)


def test_fit_r2_tells_a_function_from_noise():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(2000, 3))
    y = np.stack([np.sin(x[:, 0]), x[:, 1] * x[:, 2], x[:, 0] + x[:, 1], np.cos(x[:, 2])], axis=1)
    assert fit_r2(x[:1500], y[:1500], x[1500:], y[1500:], epochs=30) > 0.9
    noise = rng.normal(size=(2000, 4))
    assert fit_r2(x[:1500], noise[:1500], x[1500:], noise[1500:], epochs=30) < 0.05
