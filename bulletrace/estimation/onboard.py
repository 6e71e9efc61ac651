"""The drone's state from its own sensors (``state_source: onboard``): the IMU, the camera's gate
measurements and the known track; nothing from the simulator.

:class:`InertialGateEstimator` is the error-state EKF of :mod:`bulletrace.estimation.ekf`
(nominal p, v, q, biases; 15-D error state; filterpy's update) driven by IMU samples, and
corrected by *map-anchored gate measurements*: a gate detector (GateNet) reports the next gate's
centre ĉ in the body frame; with that gate's known world centre g it measures ĉ = Rᵀ (g − p), the
position and the attitude together (:meth:`ErrorStateEkf.update_landmark`; covariance from the
detector's range and bearing errors, as the map localiser models them), fused when its
normalised innovation passes a χ² gate.

- It starts from the known start pose (the reference lap's state at the flight's start: the start
  pad of the protocol), uncertain by the protocol's perturbation, which it does not know.
- The next gate is the estimator's own: it advances when p̂ crosses the gate's plane inside its
  opening (with a margin for the estimate's error), never from the race's true count.
- Without gate measurements (a controller without a gate detector, or ``--without gates``) it is
  inertial odometry alone; the IMU's turn-on biases are unknown to it (zero prior, their data
  sheet spread as the prior std).

Not yet here (issue 40's next step): visual odometry from the feature tracks (an MSCKF update of
this filter, or GTSAM's preintegration in a fixed-lag smoother) between gate sightings.
Frames: world ENU m; body FLU m; q (w, x, y, z) body -> world.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from bulletrace.estimation.ekf import ErrorStateEkf, EstimatorConfig
from bulletrace.geometry import quat_to_rot
from bulletrace.sim.sensors import GRAVITY_WORLD, ImuSample, SensorConfig
from bulletrace.sim.track import Track


@dataclass(frozen=True)
class OnboardConfig:
    """The onboard estimator's priors and gate-measurement model (RMS values)."""

    prior_position_m: float = 0.3  # the start's uncertainty per axis (the protocol perturbs by ±0.2 m)
    prior_velocity_m_s: float = 0.5  # per axis (the protocol perturbs by ±0.5 m/s)
    prior_attitude_deg: float = 2.0
    # A gate measurement's relative range error and its direction error: the map localiser's (GateNet's
    # in-view error). Decided on the flat *train* laps among 0.15/5°, 0.4/5°, 0.8/8° (median ATE 0.89,
    # 1.05, 1.30 m; docs/estimation/onboard_2026-12-25/lever.py).
    range_frac: float = 0.15
    bearing_deg: float = 5.0
    max_range_m: float = 6.0  # measurements of gates further away are not used
    gate_chi2: float = 11.34  # 3 dof, 99 %: a measurement further from the prediction is refused
    crossing_margin_m: float = 0.5  # p̂ may pass this far outside a gate's opening and still count as through it
    # Without odometry: the process noise as a multiple of the IMU's (≈ 5 m/s²/√Hz and 0.3 rad/s/√Hz of
    # unmodelled acceleration and rotation, a racing drone's manoeuvres).
    no_odometry_noise_scale: float = 7000.0
    covariance_every: int = 5  # IMU samples per covariance step (10 ms at 500 Hz; brought up to date before an update)

    def validate(self) -> None:
        """ValueError naming the first setting out of range."""
        values = (self.prior_position_m, self.prior_velocity_m_s, self.prior_attitude_deg, self.range_frac,
                  self.bearing_deg, self.max_range_m, self.gate_chi2)
        if not all(math.isfinite(v) and v > 0 for v in values) or not 0 <= self.crossing_margin_m < 10:
            raise ValueError(f"onboard estimator settings out of range: {self}")


class InertialGateEstimator:
    """IMU propagation and map-anchored gate updates of one flight (see the module docstring).

    ``reset(t0, start)`` with the known start state (13,); then ``predict(imu_sample)`` for every
    IMU sample and ``observe_gate(centre, visible)`` for every frame's detection; ``state()`` is the
    estimate (13,) and ``next_gate`` the gate it believes is next.
    """

    def __init__(self, track: Track, sensors: SensorConfig | None = None, config: OnboardConfig | None = None,
                 odometry: bool = True):
        self.track = track
        self.cfg = config if config is not None else OnboardConfig()
        self.cfg.validate()
        self.odometry = odometry
        base = EstimatorConfig.matching(sensors or SensorConfig())
        self.ekf = ErrorStateEkf(dataclasses.replace(
            base, init_position_std=self.cfg.prior_position_m, init_velocity_std=self.cfg.prior_velocity_m_s,
            init_attitude_std_deg=self.cfg.prior_attitude_deg,
            history_s=0.0,  # every measurement is fused when it is made: no past states to keep
            covariance_every=self.cfg.covariance_every,
            # without odometry the IMU is not read: constant velocity and attitude, their changes as noise
            process_noise_scale=base.process_noise_scale if odometry else self.cfg.no_odometry_noise_scale))
        yaws = np.asarray(track.yaws, dtype=float)
        self._normals = np.stack([np.cos(yaws), np.sin(yaws), np.zeros_like(yaws)], axis=1)
        self._centres = np.asarray(track.positions, dtype=float)
        self._half = np.asarray(track.sizes, dtype=float) / 2 + self.cfg.crossing_margin_m
        self.next_gate = 0
        self.accepted = self.refused = 0

    def reset(self, t: float, start: np.ndarray) -> np.ndarray:
        """Start at clock ``t`` (s) from the known start state (13,): p, q, v as planned, ω unused."""
        start = np.asarray(start, dtype=float)
        self.ekf.reset(t, start[0:3], start[3:7], start[7:10])
        self.next_gate, self.accepted, self.refused = 0, 0, 0
        self._side = self._signed_distance(self.ekf.p)
        return self.state()

    def state(self) -> np.ndarray:
        """(13,) p (m, world), q (w, x, y, z), v (m/s, world), ω (rad/s, body: the bias-corrected gyro)."""
        return self.ekf.state()

    def predict(self, sample: ImuSample | None, t: float | None = None, dt: float | None = None) -> None:
        """Propagate with one IMU sample, then count a gate p̂ has just flown through. Without
        odometry (``sample`` None, the clock ``t`` and step ``dt`` s given): a constant-velocity,
        constant-attitude step whose unmodelled motion is the filter's process noise.
        """
        if sample is None:
            if t is None or dt is None:
                raise ValueError("predict without an IMU sample needs the clock t and the step dt")
            still = quat_to_rot(self.ekf.q).T @ -GRAVITY_WORLD + self.ekf.bias_accel  # reads as no acceleration
            sample = ImuSample(float(t), still, self.ekf.bias_gyro.copy(), float(dt))
        self.ekf.predict(sample)
        self._advance_gate()

    def observe_gate(self, centre: np.ndarray, visible: bool = True) -> bool:
        """Fuse a detection of the next gate's centre (3,) m, body frame; returns whether it was used."""
        centre = np.asarray(centre, dtype=float)
        rng_m = float(np.linalg.norm(centre))
        if not visible or self.next_gate >= len(self._centres) or not np.all(np.isfinite(centre)) \
                or rng_m > self.cfg.max_range_m or rng_m < 1e-3:
            return False
        b = centre / rng_m  # body frame: the detector's range and bearing errors
        along = np.outer(b, b)
        sig_r, sig_t = self.cfg.range_frac * rng_m, math.tan(math.radians(self.cfg.bearing_deg)) * rng_m
        cov = along * sig_r**2 + (np.eye(3) - along) * sig_t**2
        used = self.ekf.update_landmark(centre, self._centres[self.next_gate], cov, self.cfg.gate_chi2)
        self.accepted += int(used)
        self.refused += int(not used)
        if used:
            self._advance_gate()
        return used

    def _signed_distance(self, p: np.ndarray) -> float:
        if self.next_gate >= len(self._centres):
            return 0.0
        return float(self._normals[self.next_gate] @ (p - self._centres[self.next_gate]))

    def _advance_gate(self) -> None:
        """The next gate moves on when p̂ passes from before its plane to beyond it inside its opening."""
        if self.next_gate >= len(self._centres):
            return
        d = self._signed_distance(self.ekf.p)
        if self._side < 0 <= d:
            off = self.ekf.p - self._centres[self.next_gate]
            lateral = off - d * self._normals[self.next_gate]
            if abs(lateral[2]) <= self._half[self.next_gate] and \
                    float(np.linalg.norm(lateral[:2])) <= self._half[self.next_gate]:
                self.next_gate += 1
                d = self._signed_distance(self.ekf.p)
        self._side = d
