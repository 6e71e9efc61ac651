"""Simulated on-board sensors: an IMU and a low-rate pose measurement standing in for visual odometry.

Interface (what a rollout calls; nothing here reads PyBullet or any global state)::

    suite = SensorSuite(SensorConfig(), rng)        # rng: np.random.Generator from the episode seed
    suite.reset(rng, t0)                            # new flight: fresh biases, clocks start at t0
    out = suite.step(t, p, q, v, omega, a_world)    # once per physics step, true state at time t
    out.imu     # ImuSample | None: (t, accel (3,) m/s² body, gyro (3,) rad/s body) when one is due
    out.poses   # list[PoseMeasurement]: measurements *delivered* at t (stamped with their capture time)

True-state inputs: ``p`` (3,) m world, ``q`` (4,) (w, x, y, z) body -> world, ``v`` (3,) m/s
world, ``omega`` (3,) rad/s body, ``a_world`` (3,) m/s² world acceleration *without*
gravity (e.g. the finite difference of v between physics steps, or a reference lap's
``a``). :func:`imu_inputs_from_states` makes ``a_world`` from successive states.

IMU model (per axis, sample interval Δt = 1 / ``rate_hz``):

- accelerometer: specific force f_b = Rᵀ (a_world − g_world), g_world = (0, 0, −9.81) m/s²,
  so a drone at rest reads (0, 0, +9.81); measurement f_b + b_a + n_a;
- gyroscope: ω_b + b_g + n_g;
- white noise n ~ N(0, σ²) with σ = N_d / √Δt (N_d the noise density; the discrete std of
  a white process of one-sided density N_d sampled at 1/Δt with bandwidth 1/(2Δt));
- bias random walk b_{k+1} = b_k + K √Δt · N(0, 1) (K the random-walk density), started
  from b_0 ~ N(0, σ_b0²) per axis at every :meth:`Imu.reset` (the turn-on offset).

Defaults from the TDK InvenSense ICM-42688-P data sheet (DS-000347; the IMU of many
current racing flight controllers), low-noise mode, typical values (as quoted in the data
sheet's feature list and tables; check them against the revision you rely on):

================================  =====================  ==========================================
data sheet                        value                  here (SI)
================================  =====================  ==========================================
accelerometer noise density       70 µg/√Hz              70e-6 × 9.80665 = 6.865e-4 m/s²/√Hz
gyroscope noise density           2.8 mdps/√Hz           2.8e-3 × π/180 = 4.887e-5 rad/s/√Hz
accelerometer zero-g offset       ±20 mg (initial)       σ_b0 = 20e-3 × 9.80665 = 0.196 m/s²
gyroscope zero-rate offset        ±0.5 °/s (initial)     σ_b0 = 0.5 × π/180 = 8.727e-3 rad/s
================================  =====================  ==========================================

The offset tolerances are taken as 1σ of the turn-on bias (an uncalibrated sensor; a flight
controller's gyro calibration at boot leaves less). At 500 Hz the noise densities give
discrete stds of 0.0153 m/s² and 1.09e-3 rad/s (0.063 °/s). The data
sheet gives no bias instability / random walk; the defaults are typical consumer-MEMS
values (assumed, not from the data sheet): gyro 1e-5 rad/s/√s (the bias wanders by
6e-4 rad/s ≈ 0.034 °/s in an hour), accelerometer 1e-4 m/s²/√s (6e-3 m/s² in an hour).
Over a 15 s lap they move the biases by ≈ 4e-5 rad/s and 4e-4 m/s², far below the
turn-on offsets, which are what an estimator has to find.

Pose measurement (visual-odometry stand-in): captured at ``rate_hz`` (default 30 Hz) from
the true pose, p_m = p + N(0, σ_p² I), q_m = q ⊗ Exp(δθ) with δθ ~ N(0, σ_θ² I) a body-
frame rotation vector, and delivered ``latency_s`` (default 20 ms) after capture, stamped
with the capture time so an estimator can fuse it where it belongs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bulletrace.config import ConfigError, from_mapping, load_yaml
from bulletrace.geometry import GRAVITY, quat_exp, quat_mul, quat_normalize, quat_to_rot

G0 = 9.80665  # m/s² per g (standard gravity, the data sheets' unit)
GRAVITY_WORLD = np.array([0.0, 0.0, -GRAVITY])  # m/s², world frame

# TDK InvenSense ICM-42688-P data sheet, typical values (see the module docstring).
ICM42688P_ACCEL_NOISE_UG = 70.0  # µg/√Hz
ICM42688P_GYRO_NOISE_MDPS = 2.8  # mdps/√Hz
ICM42688P_ACCEL_OFFSET_MG = 20.0  # mg, initial zero-g offset tolerance
ICM42688P_GYRO_OFFSET_DPS = 0.5  # °/s, initial zero-rate offset tolerance

ACCEL_NOISE_DENSITY = ICM42688P_ACCEL_NOISE_UG * 1e-6 * G0  # m/s²/√Hz
GYRO_NOISE_DENSITY = math.radians(ICM42688P_GYRO_NOISE_MDPS * 1e-3)  # rad/s/√Hz
ACCEL_BIAS_INIT_STD = ICM42688P_ACCEL_OFFSET_MG * 1e-3 * G0  # m/s²
GYRO_BIAS_INIT_STD = math.radians(ICM42688P_GYRO_OFFSET_DPS)  # rad/s
ACCEL_BIAS_RANDOM_WALK = 1e-4  # m/s²/√s (= m/s³/√Hz), assumed
GYRO_BIAS_RANDOM_WALK = 1e-5  # rad/s/√s (= rad/s²/√Hz), assumed

MAX_RATE_HZ = 1e5
MAX_LATENCY_S = 1.0
_EPS_T = 1e-9  # s, clock tolerance


def _check(source: str, field: str, ok: bool, expected: str, got) -> None:
    if not ok:
        raise ConfigError(source, field, expected, got)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclass
class ImuConfig:
    """IMU noise model (units in the field comments; defaults: ICM-42688-P, see the module doc)."""

    rate_hz: float = 500.0  # samples per second (at most one per physics step)
    accel_noise_density: float = ACCEL_NOISE_DENSITY  # m/s²/√Hz
    gyro_noise_density: float = GYRO_NOISE_DENSITY  # rad/s/√Hz
    accel_bias_random_walk: float = ACCEL_BIAS_RANDOM_WALK  # m/s²/√s
    gyro_bias_random_walk: float = GYRO_BIAS_RANDOM_WALK  # rad/s/√s
    accel_bias_init_std: float = ACCEL_BIAS_INIT_STD  # m/s², per axis, drawn at reset
    gyro_bias_init_std: float = GYRO_BIAS_INIT_STD  # rad/s, per axis, drawn at reset

    def validate(self, source: str = "<ImuConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        _check(source, prefix + "rate_hz", _finite(self.rate_hz) and 0 < self.rate_hz <= MAX_RATE_HZ,
               f"a sample rate in (0, {MAX_RATE_HZ:g}] Hz", self.rate_hz)
        for name in ("accel_noise_density", "gyro_noise_density", "accel_bias_random_walk",
                     "gyro_bias_random_walk", "accel_bias_init_std", "gyro_bias_init_std"):
            v = getattr(self, name)
            _check(source, prefix + name, _finite(v) and v >= 0, "a finite number >= 0", v)


@dataclass
class PoseSensorConfig:
    """Low-rate pose measurement (visual-odometry stand-in)."""

    rate_hz: float = 30.0  # captures per second
    position_std: float = 0.02  # m, per axis, world frame
    attitude_std_deg: float = 0.5  # deg, per axis of a body-frame rotation vector
    latency_s: float = 0.02  # s from capture to delivery

    def validate(self, source: str = "<PoseSensorConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        _check(source, prefix + "rate_hz", _finite(self.rate_hz) and 0 < self.rate_hz <= MAX_RATE_HZ,
               f"a measurement rate in (0, {MAX_RATE_HZ:g}] Hz", self.rate_hz)
        _check(source, prefix + "position_std", _finite(self.position_std) and self.position_std >= 0,
               "a standard deviation >= 0 in metres", self.position_std)
        _check(source, prefix + "attitude_std_deg",
               _finite(self.attitude_std_deg) and 0 <= self.attitude_std_deg <= 90,
               "a standard deviation in [0, 90] degrees", self.attitude_std_deg)
        _check(source, prefix + "latency_s", _finite(self.latency_s) and 0 <= self.latency_s <= MAX_LATENCY_S,
               f"a latency in [0, {MAX_LATENCY_S:g}] s", self.latency_s)

    @property
    def attitude_std(self) -> float:
        """Rad."""
        return math.radians(self.attitude_std_deg)


@dataclass
class SensorConfig:
    """Both sensors; YAML: ``{imu: {...}, pose: {...}}`` (every field optional)."""

    imu: ImuConfig = field(default_factory=ImuConfig)
    pose: PoseSensorConfig = field(default_factory=PoseSensorConfig)

    def validate(self, source: str = "<SensorConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        self.imu.validate(source, prefix + "imu.")
        self.pose.validate(source, prefix + "pose.")


def load_sensor_config(path: str | Path) -> SensorConfig:
    """Read a :class:`SensorConfig` from YAML; a bad value is a ConfigError naming file and field."""
    return from_mapping(SensorConfig, load_yaml(path), str(path))


@dataclass
class ImuSample:
    """One IMU reading at time ``t`` (s): specific force ``accel`` (3,) m/s² and rate ``gyro`` (3,)
    rad/s, both body frame, biases and noise included; ``dt`` (s) since the previous sample.
    """

    t: float
    accel: np.ndarray
    gyro: np.ndarray
    dt: float


@dataclass
class PoseMeasurement:
    """A pose captured at ``t`` (s) and delivered at ``t_arrival`` (s): ``p`` (3,) m world,
    ``q`` (4,) (w, x, y, z) body -> world.
    """

    t: float
    t_arrival: float
    p: np.ndarray
    q: np.ndarray


def specific_force(q, a_world) -> np.ndarray:
    """Body-frame specific force (3,) m/s² = Rᵀ (a_world − g_world) of attitude ``q`` (w, x, y, z)."""
    return quat_to_rot(q).T @ (np.asarray(a_world, dtype=float) - GRAVITY_WORLD)


class Imu:
    """Accelerometer + gyroscope with white noise and bias random walk (see the module doc)."""

    def __init__(self, config: ImuConfig, rng: np.random.Generator):
        config.validate()
        self.config = config
        self.period = 1.0 / config.rate_hz
        self.reset(rng)

    def reset(self, rng: np.random.Generator, t0: float = 0.0) -> None:
        """Start a flight at ``t0`` (s): draw the turn-on biases; the first sample is due at t0."""
        c = self.config
        self.rng = rng
        self.bias_accel = c.accel_bias_init_std * rng.standard_normal(3)  # m/s², body
        self.bias_gyro = c.gyro_bias_init_std * rng.standard_normal(3)  # rad/s, body
        self._next_t = float(t0)
        self._last_t: float | None = None

    def due(self, t: float) -> bool:
        """Whether a sample is due at time ``t`` (s)."""
        return t + _EPS_T >= self._next_t

    def sample(self, t: float, q, a_world, omega, dt: float | None = None) -> ImuSample:
        """Draw one reading of the true state at ``t`` unconditionally; ``dt`` (s, default the
        sample period) scales the white noise and the bias walk step that follows it.
        """
        c = self.config
        dt = self.period if dt is None else float(dt)
        rng = self.rng
        sd = 1.0 / math.sqrt(dt)
        accel = specific_force(q, a_world) + self.bias_accel + c.accel_noise_density * sd * rng.standard_normal(3)
        gyro = np.asarray(omega, dtype=float) + self.bias_gyro + c.gyro_noise_density * sd * rng.standard_normal(3)
        out = ImuSample(float(t), accel, gyro, dt)
        rt = math.sqrt(dt)
        self.bias_accel = self.bias_accel + c.accel_bias_random_walk * rt * rng.standard_normal(3)
        self.bias_gyro = self.bias_gyro + c.gyro_bias_random_walk * rt * rng.standard_normal(3)
        return out

    def update(self, t: float, q, a_world, omega) -> ImuSample | None:
        """A reading when one is due at ``t`` (s; called once per physics step), else None.

        Samples fall on the clock t0 + k / rate_hz; when the physics step is longer than the
        sample period the IMU samples at every step and ``dt`` is the actual interval.
        """
        if not self.due(t):
            return None
        dt = self.period if self._last_t is None else max(t - self._last_t, 1e-6)
        while self._next_t <= t + _EPS_T:
            self._next_t += self.period
        self._last_t = float(t)
        return self.sample(t, q, a_world, omega, dt)


class PoseSensor:
    """Noisy, delayed pose measurements at a fixed rate (see the module doc)."""

    def __init__(self, config: PoseSensorConfig, rng: np.random.Generator):
        config.validate()
        self.config = config
        self.period = 1.0 / config.rate_hz
        self.reset(rng)

    def reset(self, rng: np.random.Generator, t0: float = 0.0) -> None:
        """Start a flight at ``t0`` (s); the first capture is at t0, nothing is in flight."""
        self.rng = rng
        self._next_t = float(t0)
        self._pending: list[PoseMeasurement] = []

    def capture(self, t: float, p, q) -> PoseMeasurement:
        """A noisy measurement of the true pose at ``t`` (s), to arrive ``latency_s`` later."""
        c = self.config
        pm = np.asarray(p, dtype=float) + c.position_std * self.rng.standard_normal(3)
        dtheta = c.attitude_std * self.rng.standard_normal(3)
        qm = quat_normalize(quat_mul(np.asarray(q, dtype=float), quat_exp(dtheta)))
        return PoseMeasurement(float(t), float(t) + c.latency_s, pm, qm)

    def update(self, t: float, p, q) -> list[PoseMeasurement]:
        """Capture when due at ``t`` (s); return the measurements whose arrival time has come."""
        if t + _EPS_T >= self._next_t:
            self._pending.append(self.capture(t, p, q))
            while self._next_t <= t + _EPS_T:
                self._next_t += self.period
        out = [m for m in self._pending if m.t_arrival <= t + _EPS_T]
        if out:
            self._pending = [m for m in self._pending if m.t_arrival > t + _EPS_T]
        return out


@dataclass
class SensorReadings:
    """What the sensors deliver at one physics step: an IMU sample (or None) and arrived poses."""

    imu: ImuSample | None
    poses: list[PoseMeasurement]


class SensorSuite:
    """IMU + pose sensor sharing the episode's generator; call :meth:`step` every physics step."""

    def __init__(self, config: SensorConfig, rng: np.random.Generator):
        config.validate()
        self.config = config
        self.imu = Imu(config.imu, rng)
        self.pose = PoseSensor(config.pose, rng)

    def reset(self, rng: np.random.Generator, t0: float = 0.0) -> None:
        """New flight from time ``t0`` (s) with draws from ``rng``."""
        self.imu.reset(rng, t0)
        self.pose.reset(rng, t0)

    def step(self, t: float, p, q, v, omega, a_world) -> SensorReadings:
        """Sense the true state at ``t`` (s): p m world, q (w, x, y, z), v m/s world (unused by
        these sensors, accepted so the call carries the whole state), ω rad/s body, a_world m/s²
        world without gravity.
        """
        del v
        return SensorReadings(self.imu.update(t, q, a_world, omega), self.pose.update(t, p, q))


class StepAcceleration:
    """The world acceleration (m/s², gravity excluded) over each physics step, the finite difference of
    the true velocity between successive calls: what an IMU senses of the motion. Zero for the first
    call when no earlier time is known (``t_prev`` None) or for a step of no length.
    """

    def __init__(self, v_prev: np.ndarray, t_prev: float | None = None):
        self.v_prev, self.t_prev = np.asarray(v_prev, dtype=float).copy(), t_prev

    def __call__(self, t: float, v: np.ndarray) -> np.ndarray:
        """The acceleration of the step that ended at ``t`` (s) with velocity ``v`` (3,) m/s, world."""
        dt = t - self.t_prev if self.t_prev is not None else 0.0
        a_world = (v - self.v_prev) / dt if dt > 0 else np.zeros(3)
        self.t_prev, self.v_prev = t, np.asarray(v, dtype=float).copy()
        return a_world


def imu_inputs_from_states(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    """World accelerations (N, 3) m/s² (gravity excluded) from velocities (N, 3) m/s at times
    (N,) s by central differences, for callers that only have successive states.
    """
    return np.gradient(np.asarray(v, dtype=float), np.asarray(t, dtype=float), axis=0)
