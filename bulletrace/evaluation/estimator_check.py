"""Estimator accuracy and cost on reference laps: simulated sensors along the lap, the EKF on them.

The truth is the reference lap sampled at the IMU rate (p, q, v, a, ω from
:meth:`bulletrace.trajectory.ReferenceLap.sample`); :class:`bulletrace.sim.sensors.SensorSuite`
senses it, :class:`bulletrace.estimation.ekf.ErrorStateEkf` estimates from those readings,
started at the true initial pose and velocity with zero bias estimates (the true biases
are the sensor's turn-on draws). Errors: position ‖p̂ − p‖ (m), attitude angle of q̂⁻¹ q
(deg), velocity ‖v̂ − v‖ (m/s), RMS over all IMU steps after ``settle_s``. Cost: process
time (``time.process_time``, one thread) of every ``predict`` and every ``update_pose``
call (the latter includes re-propagating the buffered IMU samples), median and mean.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.estimation.ekf import ErrorStateEkf, EstimatorConfig
from bulletrace.geometry import attitude_error_deg
from bulletrace.sim.sensors import SensorConfig, SensorSuite
from bulletrace.trajectory import ReferenceLap, load_lap


def run_on_reference(lap: ReferenceLap, sensors: SensorConfig | None = None,
                     estimator: EstimatorConfig | None = None, seed: int = 0,
                     settle_s: float = 0.0) -> dict[str, Any]:
    """Fly the sensors and the filter along ``lap`` at the IMU rate; errors, biases and costs.

    Returns a dict with the per-step arrays ``t`` (N,) s, ``true`` and ``est`` (N, 13), the
    error series ``pos_err`` m, ``att_err_deg``, ``vel_err`` m/s, their RMS values, the
    final true and estimated biases, and the mean / median cost per IMU and per pose update (s).
    """
    sensors = sensors or SensorConfig()
    estimator = estimator or EstimatorConfig.matching(sensors)
    rng = np.random.default_rng(seed)
    suite = SensorSuite(sensors, rng)
    t = lap.sample_times(sensors.imu.rate_hz)
    ref = lap.sample(t)
    suite.reset(rng, float(t[0]))
    ekf = ErrorStateEkf(estimator)
    ekf.reset(float(t[0]), ref.p[0], ref.q[0], ref.v[0])
    est = np.empty((len(t), 13))
    cost_imu: list[float] = []
    cost_pose: list[float] = []
    clock = time.process_time
    for k in range(len(t)):
        out = suite.step(float(t[k]), ref.p[k], ref.q[k], ref.v[k], ref.omega[k], ref.a[k])
        for m in out.poses:
            c0 = clock()
            ekf.update_pose(m)
            cost_pose.append(clock() - c0)
        # The estimate at t[k]: propagated to t[k], with the poses delivered by t[k] fused.
        est[k] = ekf.state()
        if out.imu is not None:
            c0 = clock()
            ekf.predict(out.imu)
            cost_imu.append(clock() - c0)
        est[k, 10:13] = ekf.omega  # ω at t[k]: this sample, bias-corrected
    true = np.column_stack([ref.p, ref.q, ref.v, ref.omega])
    pos_err = np.linalg.norm(est[:, 0:3] - true[:, 0:3], axis=1)
    att_err = attitude_error_deg(est[:, 3:7], true[:, 3:7])
    vel_err = np.linalg.norm(est[:, 7:10] - true[:, 7:10], axis=1)
    rate_err = np.linalg.norm(est[:, 10:13] - true[:, 10:13], axis=1)
    keep = t >= t[0] + settle_s

    def rms(x: np.ndarray) -> float:
        return float(np.sqrt(np.mean(x[keep] ** 2)))

    return {
        "t": t, "true": true, "est": est, "pos_err": pos_err, "att_err_deg": att_err, "vel_err": vel_err,
        "rms_position_m": rms(pos_err), "rms_attitude_deg": rms(att_err), "rms_velocity_mps": rms(vel_err),
        "rms_rate_radps": rms(rate_err), "max_position_m": float(pos_err[keep].max()),
        "max_attitude_deg": float(att_err[keep].max()),
        "bias_accel_true": suite.imu.bias_accel.tolist(), "bias_accel_est": ekf.bias_accel.tolist(),
        "bias_gyro_true": suite.imu.bias_gyro.tolist(), "bias_gyro_est": ekf.bias_gyro.tolist(),
        "imu_updates": len(cost_imu), "pose_updates": len(cost_pose), "late_updates": ekf.late_updates,
        "cost_imu_mean_s": float(np.mean(cost_imu)), "cost_imu_median_s": float(np.median(cost_imu)),
        "cost_pose_mean_s": float(np.mean(cost_pose)) if cost_pose else float("nan"),
        "cost_pose_median_s": float(np.median(cost_pose)) if cost_pose else float("nan"),
        "duration_s": float(t[-1] - t[0]),
    }


SUMMARY_KEYS = ("rms_position_m", "rms_attitude_deg", "rms_velocity_mps", "rms_rate_radps", "max_position_m",
                "max_attitude_deg", "imu_updates", "pose_updates", "late_updates", "cost_imu_mean_s",
                "cost_imu_median_s", "cost_pose_mean_s", "cost_pose_median_s", "duration_s", "bias_accel_true",
                "bias_accel_est", "bias_gyro_true", "bias_gyro_est")


def check_laps(paths: list[str | Path], sensors: SensorConfig | None = None,
               estimator: EstimatorConfig | None = None, seed: int = 0, settle_s: float = 0.0) -> dict[str, Any]:
    """:func:`run_on_reference` on each lap CSV (seed ``seed + i`` for the i-th); a JSON-ready report."""
    sensors = sensors or SensorConfig()
    estimator = estimator or EstimatorConfig.matching(sensors)
    rows = []
    for i, path in enumerate(paths):
        r = run_on_reference(load_lap(path), sensors, estimator, seed + i, settle_s)
        rows.append({"lap": Path(path).stem, "seed": seed + i, **{k: r[k] for k in SUMMARY_KEYS}})
    return {"sensors": dataclasses.asdict(sensors), "estimator": dataclasses.asdict(estimator),
            "settle_s": settle_s, "rows": rows,
            "targets": {"rms_position_m": 0.1, "rms_attitude_deg": 2.0}}


def table(report: dict[str, Any]) -> str:
    """One line per lap: RMS errors and costs, fixed width."""
    head = (f"{'lap':9s} {'pos m':>7s} {'att deg':>7s} {'vel m/s':>7s} {'max pos':>7s} {'max att':>7s} "
            f"{'imu us':>7s} {'pose us':>7s} {'n_imu':>6s} {'n_pose':>6s}")
    lines = [head]
    for r in report["rows"]:
        lines.append(f"{r['lap']:9s} {r['rms_position_m']:7.4f} {r['rms_attitude_deg']:7.3f} "
                     f"{r['rms_velocity_mps']:7.4f} {r['max_position_m']:7.4f} {r['max_attitude_deg']:7.3f} "
                     f"{1e6 * r['cost_imu_median_s']:7.1f} {1e6 * r['cost_pose_median_s']:7.1f} "
                     f"{r['imu_updates']:6d} {r['pose_updates']:6d}")
    return "\n".join(lines)
