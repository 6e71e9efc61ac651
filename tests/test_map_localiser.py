"""The map localiser (ours): dead reckoning exact for constant acceleration, noisy gate
measurements averaged, outliers and far gates refused, and the gatemap10 rung built from it
carries no true position."""

import numpy as np
import pytest

from bulletrace.control.privileged import features_from_measurement, gate_centre_body
from bulletrace.estimation.map_localiser import LocaliserConfig, MapLocaliser
from bulletrace.geometry import quat_from_yaw, quat_to_rot
from bulletrace.sim.track import load_track

pytestmark = pytest.mark.unit


def test_prediction_is_exact_for_constant_acceleration():
    loc = MapLocaliser()
    loc.reset(np.zeros(3), 0.0)
    a, v0 = np.array([2.0, -1.0, 0.5]), np.array([5.0, 0.0, 1.0])
    loc.predict(v0, 0.0)  # a flight's first tick: no time has passed
    for t in np.arange(1, 26) * 0.04:
        loc.predict(v0 + a * t, float(t))
    t = 1.0
    np.testing.assert_allclose(loc.position, v0 * t + 0.5 * a * t**2, atol=1e-9)


def _noisy(c: np.ndarray, rng: np.random.Generator, frac: float = 0.10, deg: float = 2.0) -> np.ndarray:
    d = np.linalg.norm(c)
    b = c / d + rng.normal(size=3) * np.radians(deg) / np.sqrt(2)
    return b / np.linalg.norm(b) * d * (1 + frac * rng.normal())


def test_noisy_measurements_are_averaged():
    """Hovering 5 m before a gate, 50 measurements with 10 % / 2° noise: p̂'s error is well below
    one measurement's (0.5 m RMS along the range)."""
    R = np.eye(3)
    gate, p_true = np.array([5.0, 0.0, 2.0]), np.array([0.0, 0.0, 2.0])
    single, fused = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        loc = MapLocaliser()
        loc.reset(p_true + np.array([0.4, -0.3, 0.2]), 0.0)  # a prior 0.5 m off
        for k in range(1, 51):
            loc.predict(np.zeros(3), k * 0.04)
            z = _noisy(gate - p_true, rng)
            single.append(np.linalg.norm(gate - z - p_true))
            loc.update(gate, R, z)
        fused.append(np.linalg.norm(loc.position - p_true))
    assert np.sqrt(np.mean(np.square(single))) > 0.4
    assert np.sqrt(np.mean(np.square(fused))) < 0.15


def test_outliers_and_far_gates_are_refused():
    loc = MapLocaliser(LocaliserConfig(max_range_m=8.0))
    loc.reset(np.zeros(3), 0.0)
    gate = np.array([5.0, 0.0, 0.0])
    for k in range(1, 21):
        loc.predict(np.zeros(3), k * 0.04)
        assert loc.update(gate, np.eye(3), gate.copy())
    before = loc.position
    assert not loc.update(gate, np.eye(3), gate + np.array([0.0, 3.0, 0.0]))  # 3 m beside the prediction
    assert not loc.update(np.array([12.0, 0.0, 0.0]), np.eye(3), np.array([12.0, 0.0, 0.0]))  # beyond 8 m
    np.testing.assert_allclose(loc.position, before)
    assert loc.refused == 1  # the far gate is ignored, not refused


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="localiser settings"):
        MapLocaliser(LocaliserConfig(range_frac=-1.0))
    with pytest.raises(ValueError, match="reset"):
        MapLocaliser().predict(np.zeros(3), 0.1)


def _approach(track, n: int = 25, dist: float = 6.0, speed: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """(states (n, 13), times (n,)) flying at ``speed`` m/s straight at gate 0 from ``dist`` m, facing it."""
    g = track.spec.gates[0]
    yaw = float(np.radians(g.yaw_deg))
    axis = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    t = np.arange(n) * 0.04
    state = np.zeros((n, 13))
    state[:, :3] = np.asarray(g.position) - (dist - speed * t)[:, None] * axis
    state[:, 3:7] = quat_from_yaw(yaw)
    state[:, 7:10] = speed * axis
    return state, t


def test_gatemap_rung_corrects_its_prior_from_exact_measurements():
    """The reference's start 0.4 m off the drone; exact measurements: the rung's gate centre
    converges to the true one."""
    track = load_track("flat")
    state, t = _approach(track)
    ref = state.copy()
    ref[:, :3] += np.array([0.2, 0.3, -0.2])
    true_c = gate_centre_body(track, np.zeros(len(t), int), state[:, :3], state[:, 3:7])
    out = features_from_measurement("gatemap10", track, np.zeros(len(t), int), state, ref, true_c,
                                    np.ones(len(t), bool), t, {})
    assert np.linalg.norm(out[0] - true_c[0]) > 0.15  # one measurement moves it part of the way (6 m: 0.9 m noise)
    assert np.linalg.norm(out[-1] - true_c[-1]) < 0.05


def test_gatemap_rung_carries_no_true_position():
    """With no measurement the rung's values depend on the reference's start, the velocity and the
    attitude only: moving the true positions changes nothing."""
    track = load_track("flat")
    state, t = _approach(track)
    n = len(t)
    args = (track, np.zeros(n, int))
    centre = np.zeros((n, 3))
    a = features_from_measurement("gatemap10", *args, state, state, centre, np.zeros(n, bool), t, {})
    moved = state.copy()
    moved[:, :3] += np.array([1.0, -2.0, 0.5])
    b = features_from_measurement("gatemap10", *args, moved, state, centre, np.zeros(n, bool), t, {})
    np.testing.assert_allclose(a, b, atol=1e-6)
    R = quat_to_rot(state[-1, 3:7][None])[0]
    start = state[0, :3] + state[0, 7:10] * t[-1]
    np.testing.assert_allclose(a[-1], R.T @ (np.asarray(track.spec.gates[0].position) - start), atol=1e-5)
