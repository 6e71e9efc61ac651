"""The onboard estimator's cost (``bulletrace bench --only estimator``): per IMU sample, per gate
update, and a vision flight on ``state_source: onboard`` against real time.

Targets: ≤ 20 µs per IMU sample and ≤ 5 ms per camera frame on one core; the flight ≥ 2× real
time at 160×120 (the shipped GateNet controller's camera).
"""

from __future__ import annotations

import time

import numpy as np

from bulletrace.estimation.onboard import InertialGateEstimator
from bulletrace.geometry import quat_to_rot
from bulletrace.sim.sensors import Imu, SensorConfig
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap, reference_state


def _samples(lap, n: int, rng: np.random.Generator) -> list:
    imu = Imu(SensorConfig().imu, rng)
    imu.reset(rng, float(lap.t0))
    ts = float(lap.t0) + np.arange(n) / 500.0
    acc = lap.sample(ts).a
    states = [reference_state(lap, t) for t in ts]
    return [imu.sample(t, s[3:7], acc[k], s[10:13], 0.002) for k, (t, s) in enumerate(zip(ts, states))]


def bench_estimator(samples: int = 2000, updates: int = 500, repeats: int = 3, flight: bool = True,
                    lap_name: str = "test_00") -> dict:
    """Median µs per IMU sample and per gate update over ``repeats``; with ``flight``, the real-time
    factor of ``vision_gatemap`` flying ``lap_name`` on ``onboard`` (sim s per wall s).
    """
    track = load_track("flat")
    lap = load_lap(lap_dir("flat") / f"{lap_name}.csv", track)
    est = InertialGateEstimator(track)
    start = reference_state(lap, float(lap.t0))
    data = _samples(lap, samples, np.random.default_rng(0))
    per_sample, per_update = [], []
    centre = quat_to_rot(start[3:7]).T @ (track.positions[0] - start[:3])
    for _ in range(repeats):
        est.reset(float(lap.t0), start)
        t = time.perf_counter()
        for s in data:
            est.predict(s)
        per_sample.append(1e6 * (time.perf_counter() - t) / len(data))
        est.reset(float(lap.t0), start)
        t = time.perf_counter()
        for _ in range(updates):
            est.observe_gate(centre)
        per_update.append(1e6 * (time.perf_counter() - t) / updates)
    out = {"estimator_us_per_imu_sample": float(np.median(per_sample)),
           "estimator_us_per_gate_update": float(np.median(per_update)),
           "targets": {"us_per_imu_sample": 20.0, "ms_per_frame": 5.0, "onboard_flight_x_realtime": 2.0}}
    if flight:
        out["onboard_flight_x_realtime"] = _onboard_flight(lap, track)
    return out


def _onboard_flight(lap, track) -> float:
    """Sim seconds per wall second of the shipped GateNet controller flying ``lap`` on ``onboard``."""
    # here, not at the top: heavy (torch, PyBullet, SciPy) for a command's start
    from bulletrace.control.controller import load_controller, trained_camera
    from bulletrace.flights.rollout import RolloutConfig, rollout
    from bulletrace.sim.camera import CameraConfig
    from bulletrace.sim.world import World, WorldConfig
    from bulletrace.study.model_cards import resolve_checkpoint

    ckpt = resolve_checkpoint("vision_gatemap")
    w, h, hz = trained_camera(ckpt, 400, 300, 15.0)
    with World(track, WorldConfig(camera=CameraConfig(width=w, height=h))) as world:
        policy = load_controller(ckpt, world.require_camera().K, threads=1)
        policy.use_track(world.track)
        t = time.perf_counter()
        ep = rollout(world, policy, lap, config=RolloutConfig(camera_hz=hz, state_source="onboard", keep_frames=False),
                     rng=np.random.default_rng(0))
        wall = time.perf_counter() - t
    return float((ep.t[-1] - ep.t[0]) / wall)
