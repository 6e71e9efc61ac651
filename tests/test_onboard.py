"""The onboard estimator (state_source onboard): IMU propagation and map-anchored gate updates
recover a known motion; the truth never reaches the controller or the estimator."""

from __future__ import annotations

import numpy as np
import pytest

from bulletrace.estimation.accuracy import estimate_accuracy
from bulletrace.estimation.onboard import InertialGateEstimator, OnboardConfig
from bulletrace.geometry import quat_to_rot
from bulletrace.sim.sensors import Imu, SensorConfig
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap, reference_state

pytestmark = pytest.mark.unit


def _fly_reference(gates: bool, seed: int = 0, noise_m: float = 0.0):
    """The flat lap test_00 sensed by the simulated IMU (the true motion, unknown biases) at 500 Hz,
    with a detection of the next gate every 25 Hz frame when it lies 1-6 m ahead; returns the
    true states, the estimates and the gates the estimator counted."""
    track = load_track("flat")
    lap = load_lap(lap_dir("flat") / "test_00.csv", track)
    rng = np.random.default_rng(seed)
    sensors = SensorConfig()
    imu = Imu(sensors.imu, rng)
    t0, t1, hz = float(lap.t0), float(lap.gate_times[-1]) + 0.5, 500.0
    imu.reset(rng, t0)
    est = InertialGateEstimator(track, sensors, OnboardConfig(range_frac=0.05, bearing_deg=2.0))  # this detector's
    start = reference_state(lap, t0)
    est.reset(t0, start + np.r_[rng.uniform(-0.2, 0.2, 3), np.zeros(4), np.zeros(6)])  # the start known to ±0.2 m
    ts = t0 + np.arange(int((t1 - t0) * hz)) / hz
    truth = np.array([reference_state(lap, t) for t in ts])
    acc = lap.sample(ts).a
    out, true_next = [], 0
    for k, t in enumerate(ts):
        s = truth[k]
        while true_next < track.n_gates and t >= lap.gate_times[true_next]:
            true_next += 1
        if gates and k % 20 == 0 and true_next < track.n_gates:
            c = quat_to_rot(s[3:7]).T @ (track.positions[true_next] - s[:3])
            if 1.0 < np.linalg.norm(c) < 6.0:
                est.observe_gate(c + noise_m * rng.standard_normal(3), True)
        sample = imu.sample(t, s[3:7], acc[k], s[10:13], 1.0 / hz)
        est.predict(sample)
        out.append(est.state())
    return truth, np.array(out), est


def test_gate_detections_bound_the_drift_of_inertial_odometry():
    truth, with_gates, est = _fly_reference(gates=True, noise_m=0.05)
    acc = estimate_accuracy(truth, with_gates)
    assert est.next_gate == 10 and est.accepted > 80  # every gate counted from p̂'s own crossings
    assert acc["ate_m"] < 0.15 and acc["vel_rms_m_s"] < 0.3, acc
    truth, blind, est0 = _fly_reference(gates=False)
    drift = estimate_accuracy(truth, blind)
    assert est0.accepted == 0 and drift["ate_m"] > 5 * acc["ate_m"], (drift, acc)  # odometry alone drifts


def test_a_detection_far_from_the_prediction_is_refused():
    track = load_track("flat")
    est = InertialGateEstimator(track, config=OnboardConfig(range_frac=0.15, bearing_deg=5.0))
    lap = load_lap(lap_dir("flat") / "test_00.csv", track)
    s = reference_state(lap, float(lap.t0))
    est.reset(float(lap.t0), s)
    c = quat_to_rot(s[3:7]).T @ (track.positions[0] - s[:3])
    assert not est.observe_gate(c + np.array([0.0, 3.0, 0.0]))  # 3 m beside where the gate should be
    assert not est.observe_gate(c, visible=False) and not est.observe_gate(np.full(3, np.nan))
    assert est.observe_gate(c) and est.accepted == 1 and est.refused == 1


def _vision_flight(state_source: str, monkeypatch=None):
    """vision_gatemap on its own camera for 2 s of test_00, from a perturbed start; with
    ``monkeypatch``, the truth's two ways to the policy (the true state, the race's next gate)
    give NaN and a wrong gate instead."""
    from bulletrace.control.controller import load_controller, trained_camera
    from bulletrace.flights import rollout as ro
    from bulletrace.sim.camera import CameraConfig
    from bulletrace.sim.world import QuadState, World, WorldConfig
    from bulletrace.study.model_cards import resolve_checkpoint

    if monkeypatch is not None:
        monkeypatch.setattr(ro, "_truth_for_policy", lambda state: np.full(13, np.nan))
        monkeypatch.setattr(ro, "_true_next_gate", lambda world: 7)
    ckpt = resolve_checkpoint("vision_gatemap")
    w, h, hz = trained_camera(ckpt, 400, 300, 15.0)
    track = load_track("flat")
    lap = load_lap(lap_dir("flat") / "test_00.csv", track)
    with World(track, WorldConfig(camera=CameraConfig(width=w, height=h))) as world:
        policy = load_controller(ckpt, world.require_camera().K, threads=1)
        policy.use_track(world.track)
        start = reference_state(lap, float(lap.t0)) + np.r_[0.15, -0.1, 0.05, np.zeros(4), 0.3, 0.0, -0.2, np.zeros(3)]
        return ro.rollout(world, policy, lap, initial_state=QuadState.from_array(start),
                          config=ro.RolloutConfig(camera_hz=hz, duration=2.0, state_source=state_source,
                                                  keep_frames=False), rng=np.random.default_rng(5))


@pytest.mark.integration
def test_truth_hidden_onboard_flight_flies_bit_for_bit(monkeypatch):
    """On ``onboard`` the controller and its estimator see only the IMU, the camera and the track:
    with the truth's ways to them poisoned after the start, the flight is the same to the bit. On
    ``ground_truth`` the same poison changes the flight (so the check can fail)."""
    plain = _vision_flight("onboard")
    with monkeypatch.context() as m:
        hidden = _vision_flight("onboard", m)
    assert np.array_equal(plain.state, hidden.state) and np.array_equal(plain.estimate, hidden.estimate)
    assert np.array_equal(plain.command, hidden.command) and len(plain.t) > 50
    assert not np.allclose(plain.estimate[-1, :3], plain.state[-1, :3], atol=1e-6)  # a real estimate, not the truth
    truth = _vision_flight("ground_truth")
    with monkeypatch.context() as m:
        try:
            differs = not np.array_equal(truth.command, _vision_flight("ground_truth", m).command)
        except ValueError:  # NaN reached the command: the world refuses it
            differs = True
    assert differs


def test_a_batched_covariance_step_is_checked_and_brought_up_to_date_before_an_update():
    from bulletrace.config import ConfigError
    from bulletrace.estimation.ekf import ErrorStateEkf, EstimatorConfig

    with pytest.raises(ConfigError, match="covariance_every"):
        EstimatorConfig(covariance_every=0).validate()
    with pytest.raises(ConfigError, match="1 while history_s > 0"):
        EstimatorConfig(covariance_every=5, history_s=0.25).validate()
    track = load_track("flat")
    lap = load_lap(lap_dir("flat") / "test_00.csv", track)
    rng = np.random.default_rng(1)
    imu = Imu(SensorConfig().imu, rng)
    imu.reset(rng, float(lap.t0))
    ts = float(lap.t0) + np.arange(12) / 500.0
    acc = lap.sample(ts).a
    samples = [imu.sample(t, reference_state(lap, t)[3:7], acc[k], reference_state(lap, t)[10:13], 0.002)
               for k, t in enumerate(ts)]
    exact, batched = (ErrorStateEkf(EstimatorConfig(history_s=0.0, covariance_every=n)) for n in (1, 4))
    for f in (exact, batched):
        f.reset(float(lap.t0), *np.split(reference_state(lap, float(lap.t0))[:10], [3, 7]))
    p0 = exact.covariance.copy()
    for f in (exact, batched):
        for s in samples[:10]:  # 10 samples: two windows of 4, and 2 pending
            f.predict(s)
    assert np.array_equal(exact.state(), batched.state())  # the nominal state is the same step by step
    grown_exact, grown_batched = exact.covariance - p0, batched.covariance - p0  # the pending 2 flushed first
    miss = np.max(np.abs(grown_batched - grown_exact)) / np.max(np.abs(grown_exact))
    assert miss < 0.05, miss  # 2 samples left out would miss a fifth of the growth
    assert not np.array_equal(grown_batched, grown_exact)  # and it is the batched step, not the exact one


def test_the_imu_senses_the_true_motion_from_the_first_step_not_the_plan():
    """The start's perturbation stays unknown to the estimator: the IMU's first step is the true
    motion's, not a spike from the planned start velocity to the true one."""
    from bulletrace.flights.rollout import _Onboard
    from bulletrace.sim.world import QuadState, World, WorldConfig

    track = load_track("flat")
    lap = load_lap(lap_dir("flat") / "test_00.csv", track)
    plan = reference_state(lap, float(lap.t0))
    true = plan + np.r_[np.zeros(7), 0.5, -0.5, 0.5, np.zeros(3)]  # the protocol's velocity perturbation
    with World(track, WorldConfig()) as world:
        world.reset(QuadState.from_array(true), t=float(lap.t0))
        onboard = _Onboard(world, plan, float(lap.t0), None, np.random.default_rng(0))
        for _ in range(10):
            world.step(np.array([9.81, 0.0, 0.0, 0.0]), 1)
            onboard.observe(world.t, world.state().as_array())
    drift = np.linalg.norm(onboard.state()[7:10] - plan[7:10])
    assert drift < 0.2, drift  # a spike would have carried it 0.87 m/s to the true velocity
