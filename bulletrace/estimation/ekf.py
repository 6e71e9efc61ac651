"""State estimation: an error-state extended Kalman filter fusing IMU and delayed pose measurements.

Interface (one call per sensor event; see :mod:`bulletrace.sim.sensors` for the inputs)::

    ekf = ErrorStateEkf(EstimatorConfig.matching(sensor_config))
    ekf.reset(t0, p0, q0, v0)              # initial guess, covariance from the config
    ekf.predict(imu_sample)                # every IMU sample: propagate to imu_sample.t + dt
    ekf.update_pose(pose_measurement)      # every delivered pose (stamped with its capture time)
    ekf.state()                            # (13,) p, q (w, x, y, z), v, ω (bias-corrected gyro)
    ekf.bias_accel, ekf.bias_gyro          # (3,) m/s², rad/s, body frame

or ``ekf.step(readings)`` with a :class:`bulletrace.sim.sensors.SensorReadings` per physics step.

**Nominal state** p (m, world), v (m/s, world), q (w, x, y, z, body -> world), accelerometer
bias b_a (m/s², body), gyro bias b_g (rad/s, body). **Error state** (15,) δp, δv, δθ, δb_a,
δb_g with the attitude error a *body-frame rotation vector*, q_true = q ⊗ Exp(δθ).

Attitude handling: error-state (multiplicative) EKF. The quaternion is integrated exactly
in the nominal state and never enters the covariance; the filter's 3-D δθ is minimal (no
unit-norm constraint, no singular 4×4 covariance as in a renormalised-quaternion EKF), stays
small so the linearisation holds at any attitude (the drone flies through ±90° of roll
on a lap), and after every update it is folded into q and reset to zero (with the reset
Jacobian G = I − [δθ/2]× applied to the covariance).

Propagation with IMU sample (f_m, ω_m) held over dt: f = f_m − b_a, ω = ω_m − b_g,
a = R f + g, p += v dt + a dt²/2, v += a dt, q ← q ⊗ Exp(ω dt); error dynamics
δṗ = δv, δv̇ = −R[f]× δθ − R δb_a, δθ̇ = −[ω]× δθ − δb_g, biases random walks; F = I + A dt,
Q = diag(0, σ_a² dt, σ_g² dt, σ_ba² dt, σ_bg² dt) from the noise densities.
filterpy's :class:`filterpy.kalman.KalmanFilter` is the covariance/update engine: its
``predict`` with (F, Q) propagates P, its ``update`` (Joseph form) computes the error-state
correction from the residual r = (p_m − p, Log(q⁻¹ ⊗ q_m)), H = [I 0 0 0 0; 0 0 I 0 0].

Latency: every prediction is kept in a history buffer (``history_s`` long) with the filter
state before it. A pose stamped at capture time t_m is fused at the buffered state closest
to t_m, and the stored IMU samples after it are re-propagated up to the present (cost grows
with latency × IMU rate; 10 re-propagations at 20 ms and 500 Hz). A measurement older than
the buffer is fused at the oldest buffered state (``late_updates`` counts these).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from filterpy.kalman import KalmanFilter

from bulletrace.config import ConfigError
from bulletrace.geometry import quat_conj, quat_exp, quat_log, quat_mul, quat_normalize, skew
from bulletrace.sim.sensors import (
    ACCEL_BIAS_INIT_STD,
    ACCEL_BIAS_RANDOM_WALK,
    ACCEL_NOISE_DENSITY,
    GRAVITY_WORLD,
    GYRO_BIAS_INIT_STD,
    GYRO_BIAS_RANDOM_WALK,
    GYRO_NOISE_DENSITY,
    ImuSample,
    PoseMeasurement,
    SensorConfig,
    SensorReadings,
    SensorSuite,
    StepAcceleration,
)

_I3 = np.eye(3)


def _rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of one unit quaternion (w, x, y, z); :func:`bulletrace.geometry.quat_to_rot`
    for a single quaternion without the broadcasting overhead (it runs at every IMU sample).
    """
    w, x, y, z = q.tolist()
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _qmul_exp(q: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """Q ⊗ Exp(rotvec), renormalised, for one quaternion (w, x, y, z) and rotation vector (rad)."""
    bw, bx, by, bz = quat_exp(rotvec).tolist()
    aw, ax, ay, az = q.tolist()
    out = np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                    aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])
    return out / math.sqrt(float(out @ out))


@dataclass
class EstimatorConfig:
    """Filter noise model and initial uncertainty (units in the comments; 1σ, per axis).

    The IMU and pose noise should describe the sensors (:meth:`matching` copies them from
    a :class:`SensorConfig`); ``process_noise_scale`` inflates the IMU noise to cover
    unmodelled effects (zero-order hold of the IMU between samples).
    """

    accel_noise_density: float = ACCEL_NOISE_DENSITY  # m/s²/√Hz
    gyro_noise_density: float = GYRO_NOISE_DENSITY  # rad/s/√Hz
    accel_bias_random_walk: float = ACCEL_BIAS_RANDOM_WALK  # m/s²/√s
    gyro_bias_random_walk: float = GYRO_BIAS_RANDOM_WALK  # rad/s/√s
    process_noise_scale: float = 3.0  # × the IMU white-noise densities
    pose_position_std: float = 0.02  # m
    pose_attitude_std_deg: float = 0.5  # deg
    init_position_std: float = 0.05  # m
    init_velocity_std: float = 0.2  # m/s
    init_attitude_std_deg: float = 2.0  # deg
    init_accel_bias_std: float = ACCEL_BIAS_INIT_STD  # m/s²
    init_gyro_bias_std: float = GYRO_BIAS_INIT_STD  # rad/s
    history_s: float = 0.25  # s of predictions kept to fuse delayed measurements
    # The covariance is propagated every this many IMU samples (the nominal state at every one):
    # 1, exact; more, a cheaper step over the window (before any update it is brought up to date).
    covariance_every: int = 1

    def validate(self, source: str = "<EstimatorConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        for name in ("accel_noise_density", "gyro_noise_density", "accel_bias_random_walk",
                     "gyro_bias_random_walk", "process_noise_scale", "init_position_std", "init_velocity_std",
                     "init_attitude_std_deg", "init_accel_bias_std", "init_gyro_bias_std", "history_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise ConfigError(source, prefix + name, "a finite number >= 0", v)
        if not (isinstance(self.covariance_every, int) and not isinstance(self.covariance_every, bool)
                and 1 <= self.covariance_every <= 100):
            raise ConfigError(source, prefix + "covariance_every", "an integer in [1, 100]", self.covariance_every)
        if self.covariance_every > 1 and self.history_s > 0:
            raise ConfigError(source, prefix + "covariance_every", "1 while history_s > 0 (a delayed measurement "
                                                                   "replays exact steps)", self.covariance_every)
        for name in ("pose_position_std", "pose_attitude_std_deg"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
                raise ConfigError(source, prefix + name, "a finite standard deviation > 0 (the filter divides "
                                                         "by the measurement covariance)", v)

    @classmethod
    def matching(cls, sensors: SensorConfig, **overrides) -> EstimatorConfig:
        """A configuration whose noise model is that of ``sensors`` (other fields default)."""
        imu, pose = sensors.imu, sensors.pose
        kw: dict[str, Any] = dict(accel_noise_density=imu.accel_noise_density,
                  gyro_noise_density=imu.gyro_noise_density,
                  accel_bias_random_walk=imu.accel_bias_random_walk,
                  gyro_bias_random_walk=imu.gyro_bias_random_walk,
                  pose_position_std=max(pose.position_std, 1e-4),
                  pose_attitude_std_deg=max(pose.attitude_std_deg, 1e-3),
                  init_accel_bias_std=max(imu.accel_bias_init_std, 1e-4),
                  init_gyro_bias_std=max(imu.gyro_bias_init_std, 1e-5),
                  history_s=max(0.25, 2 * pose.latency_s + 2.0 / imu.rate_hz))
        kw.update(overrides)
        return cls(**kw)


class ErrorStateEkf:
    """Error-state EKF over (p, v, q, b_a, b_g) with delayed pose updates (see the module doc)."""

    def __init__(self, config: EstimatorConfig):
        config.validate()
        self.config = config
        c = config
        s = c.process_noise_scale
        self._q_diag = np.concatenate([np.zeros(3), np.full(3, (s * c.accel_noise_density) ** 2),
                                       np.full(3, (s * c.gyro_noise_density) ** 2),
                                       np.full(3, c.accel_bias_random_walk ** 2),
                                       np.full(3, c.gyro_bias_random_walk ** 2)])  # per second
        self._r = np.diag(np.concatenate([np.full(3, c.pose_position_std ** 2),
                                          np.full(3, math.radians(c.pose_attitude_std_deg) ** 2)]))
        self._h = np.zeros((6, 15))
        self._h[0:3, 0:3] = _I3
        self._h[3:6, 6:9] = _I3
        self._q_dt, self._q_mat = -1.0, np.zeros((15, 15))
        self.kf = KalmanFilter(dim_x=15, dim_z=6)
        self._kf3 = KalmanFilter(dim_x=15, dim_z=3)  # position-only updates (gate detections)
        self.reset(0.0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))

    # -- state ----------------------------------------------------------------------------

    def reset(self, t: float, p, q, v=(0.0, 0.0, 0.0), bias_accel=(0.0, 0.0, 0.0),
              bias_gyro=(0.0, 0.0, 0.0)) -> None:
        """Start at time ``t`` (s) from the guess p (m), q (w, x, y, z), v (m/s), biases (body)."""
        c = self.config
        self.t = float(t)
        self.p = np.array(p, dtype=float)
        self.v = np.array(v, dtype=float)
        self.q = quat_normalize(np.array(q, dtype=float))
        self.bias_accel = np.array(bias_accel, dtype=float)
        self.bias_gyro = np.array(bias_gyro, dtype=float)
        self.omega = np.zeros(3)  # rad/s body, latest bias-corrected gyro
        std = np.concatenate([np.full(3, c.init_position_std), np.full(3, c.init_velocity_std),
                              np.full(3, math.radians(c.init_attitude_std_deg)),
                              np.full(3, c.init_accel_bias_std), np.full(3, c.init_gyro_bias_std)])
        self.kf.x = np.zeros((15, 1))
        self.kf.P = np.diag(std ** 2)
        self._history: deque = deque()
        self._pending: list | None = None  # the samples whose covariance step is still to come
        self.late_updates = 0
        self.n_predictions = 0
        self.n_updates = 0

    def _nominal(self) -> tuple:
        return (self.t, self.p.copy(), self.v.copy(), self.q.copy(), self.bias_accel.copy(),
                self.bias_gyro.copy(), self.omega.copy(), self.kf.P.copy())

    def _restore(self, snap: tuple) -> None:
        self.t, self.p, self.v, self.q, self.bias_accel, self.bias_gyro, self.omega, P = snap
        self.p, self.v, self.q = self.p.copy(), self.v.copy(), self.q.copy()
        self.bias_accel, self.bias_gyro, self.omega = self.bias_accel.copy(), self.bias_gyro.copy(), self.omega.copy()
        self.kf.P = P.copy()

    def state(self) -> np.ndarray:
        """(13,) p (m world), q (w, x, y, z), v (m/s world), ω (rad/s body, bias-corrected gyro)."""
        return np.concatenate([self.p, self.q, self.v, self.omega])

    @property
    def covariance(self) -> np.ndarray:
        """(15, 15) error-state covariance over δp, δv, δθ (rad, body), δb_a, δb_g."""
        self._flush_covariance()
        return self.kf.P

    # -- propagation ----------------------------------------------------------------------

    def _propagate(self, sample: ImuSample) -> None:
        dt = sample.dt
        f = sample.accel - self.bias_accel
        w = sample.gyro - self.bias_gyro
        r = _rot(self.q)
        a = r @ f + GRAVITY_WORLD
        self.p = self.p + self.v * dt + 0.5 * dt * dt * a
        self.v = self.v + a * dt
        self.q = _qmul_exp(self.q, w * dt)
        self.omega = w
        self.t = sample.t + dt
        if self.config.covariance_every == 1:
            self._predict_covariance(dt, f, w, r)
            return
        if self._pending is None:  # the window's start: its attitude, then the sums of f dt and ω dt
            self._pending = [0, 0.0, np.zeros(3), np.zeros(3), r]
        acc = self._pending
        acc[0] += 1
        acc[1] += dt
        acc[2] = acc[2] + f * dt
        acc[3] = acc[3] + w * dt
        if acc[0] >= self.config.covariance_every:
            self._flush_covariance()

    def _predict_covariance(self, dt: float, f: np.ndarray, w: np.ndarray, r: np.ndarray) -> None:
        """P ← F P Fᵀ + Q over ``dt`` s with the specific force ``f``, rate ``w`` (body) and attitude ``r``."""
        F = np.eye(15)
        F[0:3, 3:6] = _I3 * dt
        F[3:6, 6:9] = -(r @ skew(f)) * dt
        F[3:6, 9:12] = -r * dt
        F[6:9, 6:9] = _I3 - skew(w) * dt
        F[6:9, 12:15] = -_I3 * dt
        if dt != self._q_dt:  # the discrete process noise, cached for the usual constant dt
            self._q_dt, self._q_mat = dt, np.diag(self._q_diag * dt)
        self.kf.predict(F=F, Q=self._q_mat)

    def _flush_covariance(self) -> None:
        """Propagate P over the samples gathered since the last time (``covariance_every`` > 1): one
        step of their length with their mean specific force and rate, at the window's first attitude.
        """
        if self._pending is None:
            return
        _, span, f_dt, w_dt, r = self._pending
        self._pending = None
        self._predict_covariance(span, f_dt / span, w_dt / span, r)

    def predict(self, sample: ImuSample) -> None:
        """Propagate with ``sample`` held from ``sample.t`` for ``sample.dt`` seconds."""
        horizon = self.config.history_s
        if horizon > 0:  # kept for delayed measurements (none: nothing to keep)
            self._history.append((self._nominal(), sample))
            while self._history and self._history[0][1].t < sample.t - horizon:
                self._history.popleft()
        self._propagate(sample)
        self.n_predictions += 1

    # -- correction -----------------------------------------------------------------------

    def _correct(self, p_m: np.ndarray, q_m: np.ndarray) -> None:
        self._flush_covariance()
        z = np.concatenate([p_m - self.p, quat_log(quat_mul(quat_conj(self.q), q_m))])
        self.kf.x = np.zeros((15, 1))
        self.kf.update(z.reshape(6, 1), R=self._r, H=self._h)
        self._inject(self.kf)

    def update_landmark(self, c_m: np.ndarray, landmark: np.ndarray, cov: np.ndarray,
                        chi2: float | None = None) -> bool:
        """Fuse a measurement ``c_m`` (3,) m, body frame, of a landmark at the known world point
        ``landmark`` (3,) m (a gate's centre: map-anchored), with covariance ``cov`` (3, 3) m², now.

        Model: c = Rᵀ (g − p); with q_true = q ⊗ Exp(δθ), c_true ≈ c − Rᵀ δp + [c]× δθ, so the
        detection corrects the position and the attitude (yaw included) together. Refused,
        returning False, when the normalised innovation exceeds ``chi2`` (None: never).
        """
        self._flush_covariance()
        r_wb = _rot(self.q)
        c = r_wb.T @ (np.asarray(landmark, dtype=float) - self.p)
        h = np.zeros((3, 15))
        h[:, 0:3] = -r_wb.T
        h[:, 6:9] = skew(c)
        res = np.asarray(c_m, dtype=float) - c
        nis = float(res @ np.linalg.solve(h @ self.kf.P @ h.T + cov, res))
        if not math.isfinite(nis) or (chi2 is not None and nis > chi2):
            return False
        kf3 = self._kf3
        kf3.x, kf3.P = np.zeros((15, 1)), self.kf.P
        kf3.update(res.reshape(3, 1), R=np.asarray(cov, dtype=float), H=h)
        self._inject(kf3)
        self.n_updates += 1
        return True

    def _inject(self, kf: KalmanFilter) -> None:
        """Fold the error-state correction of ``kf``'s last update into the nominal state and reset it."""
        dx = kf.x.ravel()
        self.p = self.p + dx[0:3]
        self.v = self.v + dx[3:6]
        self.q = _qmul_exp(self.q, dx[6:9])
        self.bias_accel = self.bias_accel + dx[9:12]
        self.bias_gyro = self.bias_gyro + dx[12:15]
        g = np.eye(15)
        g[6:9, 6:9] = _I3 - skew(0.5 * dx[6:9])
        self.kf.P = g @ kf.P @ g.T
        self.kf.x = np.zeros((15, 1))

    def update_pose(self, meas: PoseMeasurement) -> None:
        """Fuse a pose captured at ``meas.t`` (s): at the buffered state nearest that time, then
        re-propagate the IMU samples since (see the module doc).
        """
        p_m, q_m = np.asarray(meas.p, dtype=float), np.asarray(meas.q, dtype=float)
        hist = self._history
        if not hist or meas.t >= self.t - 0.5 * hist[-1][1].dt:
            self._correct(p_m, q_m)  # no delay to undo (or nothing buffered)
            self.n_updates += 1
            return
        times = [snap[0] for snap, _ in hist]
        j = int(np.argmin(np.abs(np.asarray(times) - meas.t)))
        if j == 0 and meas.t < times[0] - hist[0][1].dt:
            self.late_updates += 1
        self._restore(hist[j][0])
        self._correct(p_m, q_m)
        replay = [sample for _, sample in list(hist)[j:]]
        for _ in range(len(hist) - j):
            hist.pop()
        for sample in replay:
            hist.append((self._nominal(), sample))
            self._propagate(sample)
        self.n_updates += 1

    def step(self, readings: SensorReadings) -> np.ndarray:
        """Predict with the step's IMU sample, fuse its delivered poses; returns :meth:`state`."""
        if readings.imu is not None:
            self.predict(readings.imu)
        for m in readings.poses:
            self.update_pose(m)
        return self.state()


class OnboardEstimator:
    """The drone's own estimate of its state during a flight (``state_source: estimate``).

    The sensor suite senses the *true* state at every physics step (accelerometer input: the
    finite difference of the true velocity over the step), the EKF fuses it; the estimate at
    time t has the poses delivered by t fused and the IMU samples before t propagated. The
    filter starts at the true initial pose and velocity (the drone knows its start), with
    zero bias estimates and the configured initial covariance; the sensors' biases are
    drawn from the flight's generator.
    """

    def __init__(self, sensors: SensorConfig | None = None, estimator: EstimatorConfig | None = None):

        self.sensors = sensors or SensorConfig()
        self.sensors.validate()
        self.config = estimator or EstimatorConfig.matching(self.sensors)
        self.config.validate()
        self.suite = SensorSuite(self.sensors, np.random.default_rng(0))
        self.ekf = ErrorStateEkf(self.config)
        self._accel = StepAcceleration(np.zeros(3))
        self._est = np.full(13, np.nan)

    def reset(self, t: float, state: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Start a flight at time ``t`` (s) from the true ``state`` (13,); returns the estimate at t."""
        state = np.asarray(state, dtype=float)
        self.suite.reset(rng, t)
        self.ekf.reset(t, state[0:3], state[3:7], state[7:10])
        self._accel = StepAcceleration(state[7:10])
        return self.observe(t, state)

    def observe(self, t: float, state: np.ndarray) -> np.ndarray:
        """Sense the true ``state`` (13,) at physics time ``t``; returns the estimate (13,) at t."""
        p, q, v, w = state[0:3], state[3:7], state[7:10], state[10:13]
        out = self.suite.step(t, p, q, v, w, self._accel(t, v))
        for m in out.poses:
            self.ekf.update_pose(m)
        est = self.ekf.state()
        if out.imu is not None:
            self.ekf.predict(out.imu)
            est[10:13] = self.ekf.omega  # ω at t: this sample, bias-corrected
        self._est = est
        return est

    def state(self) -> np.ndarray:
        """The latest estimate (13,) = p (m, world), q (w, x, y, z), v (m/s, world), ω (rad/s, body)."""
        return self._est.copy()
