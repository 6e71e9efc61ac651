"""Simulated IMU and pose sensor: readings at rest, noise and bias statistics, clocks, latency, config."""

import dataclasses
import math

import numpy as np
import pytest
import yaml

from bulletrace.config import ConfigError, from_mapping
from bulletrace.geometry import GRAVITY, quat_conj, quat_from_axis_angle, quat_log, quat_mul, quat_to_rot
from bulletrace.sim.sensors import (
    ACCEL_NOISE_DENSITY,
    GYRO_NOISE_DENSITY,
    Imu,
    ImuConfig,
    PoseSensor,
    PoseSensorConfig,
    SensorConfig,
    SensorSuite,
    load_sensor_config,
    specific_force,
)

pytestmark = pytest.mark.unit  # make test-fast

LEVEL = np.array([1.0, 0.0, 0.0, 0.0])
ZERO = np.zeros(3)


def quiet_biases(**kw) -> ImuConfig:
    """An IMU with white noise only (no turn-on offset, no bias walk) unless overridden."""
    base = dict(accel_bias_init_std=0.0, gyro_bias_init_std=0.0, accel_bias_random_walk=0.0,
                gyro_bias_random_walk=0.0)
    base.update(kw)
    return ImuConfig(**base)


def readings(imu: Imu, n: int, q=LEVEL, a=ZERO, w=ZERO) -> tuple[np.ndarray, np.ndarray]:
    s = [imu.sample(k * imu.period, q, a, w) for k in range(n)]
    return np.array([x.accel for x in s]), np.array([x.gyro for x in s])


def test_datasheet_conversions():
    # ICM-42688-P: 70 µg/√Hz and 2.8 mdps/√Hz in SI units.
    assert ACCEL_NOISE_DENSITY == pytest.approx(70e-6 * 9.80665, rel=1e-12)
    assert GYRO_NOISE_DENSITY == pytest.approx(2.8e-3 * math.pi / 180, rel=1e-12)


def test_level_imu_at_rest_reads_plus_g_on_body_z():
    imu = Imu(quiet_biases(), np.random.default_rng(0))
    acc, gyr = readings(imu, 5000)
    sigma_a = ACCEL_NOISE_DENSITY * math.sqrt(500.0)  # m/s², per sample at 500 Hz
    sigma_g = GYRO_NOISE_DENSITY * math.sqrt(500.0)
    # Every sample within 5σ of (0, 0, 9.81); the mean within 4σ/√N.
    assert np.all(np.abs(acc - [0, 0, GRAVITY]) < 5 * sigma_a)
    np.testing.assert_allclose(acc.mean(axis=0), [0, 0, GRAVITY], atol=4 * sigma_a / math.sqrt(5000))
    np.testing.assert_allclose(gyr.mean(axis=0), 0.0, atol=4 * sigma_g / math.sqrt(5000))


def test_tilted_and_accelerating_specific_force():
    # Rolled 90° about body x: body +y points up, so the reaction to gravity reads on +y.
    q = quat_from_axis_angle([1, 0, 0], math.pi / 2)
    np.testing.assert_allclose(specific_force(q, ZERO), [0.0, GRAVITY, 0.0], atol=1e-12)
    # Free fall reads zero; level acceleration of 3 m/s² forward reads (3, 0, g).
    np.testing.assert_allclose(specific_force(LEVEL, [0, 0, -GRAVITY]), 0.0, atol=1e-12)
    np.testing.assert_allclose(specific_force(LEVEL, [3.0, 0, 0]), [3.0, 0, GRAVITY], atol=1e-12)


@pytest.mark.parametrize("rate", [200.0, 500.0, 1000.0])
def test_white_noise_std_matches_density(rate):
    imu = Imu(quiet_biases(rate_hz=rate), np.random.default_rng(1))
    n = 20000
    acc, gyr = readings(imu, n)
    # Sample std of N Gaussian draws has relative spread 1/√(2N) = 0.5 % per axis: 3 % is 6σ.
    np.testing.assert_allclose(acc.std(axis=0), ACCEL_NOISE_DENSITY * math.sqrt(rate), rtol=0.03)
    np.testing.assert_allclose(gyr.std(axis=0), GYRO_NOISE_DENSITY * math.sqrt(rate), rtol=0.03)


def test_bias_random_walk_increments_and_growth():
    k_a, k_g = 0.02, 0.003  # m/s²/√s, rad/s/√s (exaggerated so the walk dominates)
    cfg = quiet_biases(accel_noise_density=0.0, gyro_noise_density=0.0, accel_bias_random_walk=k_a,
                       gyro_bias_random_walk=k_g)
    imu = Imu(cfg, np.random.default_rng(2))
    acc, gyr = readings(imu, 20000)
    dt = imu.period
    # Noise-free readings are truth + bias: the increments are the walk's steps, std K √dt (3 % = 6σ).
    np.testing.assert_allclose(np.diff(acc, axis=0).std(axis=0), k_a * math.sqrt(dt), rtol=0.03)
    np.testing.assert_allclose(np.diff(gyr, axis=0).std(axis=0), k_g * math.sqrt(dt), rtol=0.03)
    # Growth: over T = 1 s, Var(b(T) - b(0)) = K² T across 400 independent walks × 3 axes
    # (sampled at 50 Hz to keep the test short; the step variance scales with dt).
    slow = dataclasses.replace(cfg, rate_hz=50.0)
    ends = []
    for seed in range(400):
        imu = Imu(slow, np.random.default_rng(100 + seed))
        a0 = imu.sample(0.0, LEVEL, ZERO, ZERO).accel
        for k in range(1, 50):
            imu.sample(k * imu.period, LEVEL, ZERO, ZERO)
        ends.append(imu.sample(1.0, LEVEL, ZERO, ZERO).accel - a0)
    var = np.var(np.array(ends)) * 1200 / 1199
    # 1200 draws: relative spread of a sample variance √(2/1200) = 4 %; 15 % is ≈ 3.7σ.
    assert var == pytest.approx(k_a**2 * 1.0, rel=0.15)


def test_turn_on_biases_have_the_configured_spread():
    cfg = ImuConfig()
    draws_a, draws_g = [], []
    imu = Imu(cfg, np.random.default_rng(3))
    for seed in range(1000):
        imu.reset(np.random.default_rng(seed))
        draws_a.append(imu.bias_accel)
        draws_g.append(imu.bias_gyro)
    # 3000 draws: sample std relative spread 1.3 %; 6 % ≈ 4.6σ.
    assert np.std(draws_a) == pytest.approx(cfg.accel_bias_init_std, rel=0.06)
    assert np.std(draws_g) == pytest.approx(cfg.gyro_bias_init_std, rel=0.06)


def test_imu_clock_follows_its_rate_on_any_physics_step():
    imu = Imu(ImuConfig(rate_hz=500.0), np.random.default_rng(0))
    got = [imu.update(k / 1000.0, LEVEL, ZERO, ZERO) for k in range(1000)]  # 1 kHz physics
    samples = [s for s in got if s is not None]
    assert len(samples) == 500
    np.testing.assert_allclose([s.dt for s in samples[1:]], 0.002, atol=1e-9)
    imu = Imu(ImuConfig(rate_hz=500.0), np.random.default_rng(0))
    got = [imu.update(k / 240.0, LEVEL, ZERO, ZERO) for k in range(240)]  # slower physics: every step
    assert all(s is not None for s in got)
    np.testing.assert_allclose([s.dt for s in got[1:]], 1 / 240.0, atol=1e-9)


def test_pose_sensor_rate_latency_and_noise():
    cfg = PoseSensorConfig(rate_hz=30.0, position_std=0.02, attitude_std_deg=0.5, latency_s=0.02)
    sensor = PoseSensor(cfg, np.random.default_rng(4))
    p = np.array([1.0, 2.0, 3.0])
    q = quat_from_axis_angle([0, 1, 1], 0.7)
    delivered = []
    for k in range(1001):  # 2 s at 500 Hz
        t = k / 500.0
        for m in sensor.update(t, p, q):
            delivered.append((t, m))
    assert len(delivered) == 60  # captures at 0, 1/30, ..., 59/30 s; the last one arrives at 1.987 s
    for t, m in delivered:
        assert m.t_arrival == pytest.approx(m.t + 0.02)
        assert m.t_arrival <= t + 1e-9 < m.t_arrival + 0.002  # delivered at the first step after arrival
    np.testing.assert_allclose(np.diff([m.t for _, m in delivered]), 1 / 30.0, atol=0.002)
    # Noise statistics from many captures (relative spread of each std ≈ 0.6 %; 4 % tolerance).
    caps = [sensor.capture(0.0, p, q) for _ in range(10000)]
    dp = np.array([c.p - p for c in caps])
    dth = np.array([quat_log(quat_mul(quat_conj(q), c.q)) for c in caps])
    np.testing.assert_allclose(dp.std(axis=0), 0.02, rtol=0.04)
    np.testing.assert_allclose(np.degrees(dth.std(axis=0)), 0.5, rtol=0.04)
    np.testing.assert_allclose(dp.mean(axis=0), 0.0, atol=4 * 0.02 / 100)


def test_suite_is_reproducible_from_the_seed():
    def run(seed):
        rng = np.random.default_rng(seed)
        suite = SensorSuite(SensorConfig(), rng)
        suite.reset(rng)
        out = []
        for k in range(200):
            r = suite.step(k / 500.0, ZERO, LEVEL, ZERO, ZERO, ZERO)
            out.append(r.imu.accel)
            out += [m.p for m in r.poses]
        return np.concatenate(out)

    np.testing.assert_array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))


def test_rotating_gyro_reads_the_body_rate():
    imu = Imu(quiet_biases(gyro_noise_density=0.0), np.random.default_rng(0))
    w = np.array([1.0, -2.0, 0.5])
    q = quat_from_axis_angle([0, 0, 1], 1.0)
    s = imu.sample(0.0, q, ZERO, w)
    np.testing.assert_allclose(s.gyro, w, atol=1e-12)
    np.testing.assert_allclose(s.accel, quat_to_rot(q).T @ [0, 0, GRAVITY], atol=5 * ACCEL_NOISE_DENSITY * 23)


@pytest.mark.parametrize("data,field,expected", [
    ({"imu": {"rate_hz": 0}}, "imu.rate_hz", "a sample rate in (0"),
    ({"imu": {"accel_noise_density": -1.0}}, "imu.accel_noise_density", ">= 0"),
    ({"imu": {"gyro_bias_random_walk": "big"}}, "imu.gyro_bias_random_walk", "a finite number"),
    ({"pose": {"latency_s": 2.0}}, "pose.latency_s", "a latency in [0, 1"),
    ({"pose": {"attitude_std_deg": 120}}, "pose.attitude_std_deg", "[0, 90] degrees"),
    ({"pose": {"rate": 30}}, "pose.rate", "known fields"),
])
def test_bad_sensor_config_names_file_and_field(tmp_path, data, field, expected):
    path = tmp_path / "sensors.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as e:
        load_sensor_config(path)
    assert e.value.field == field
    assert expected in e.value.expected
    assert str(path) in str(e.value)


def test_sensor_config_yaml_round_trip(tmp_path):
    path = tmp_path / "sensors.yaml"
    path.write_text(yaml.safe_dump({"imu": {"rate_hz": 1000}, "pose": {"latency_s": 0.05}}))
    cfg = load_sensor_config(path)
    assert cfg.imu.rate_hz == 1000.0 and cfg.pose.latency_s == 0.05 and cfg.pose.rate_hz == 30.0
    assert from_mapping(SensorConfig, {}) == SensorConfig()


def test_direct_construction_is_validated_on_use():
    with pytest.raises(ConfigError, match="rate_hz"):
        Imu(ImuConfig(rate_hz=-5.0), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="position_std"):
        PoseSensor(PoseSensorConfig(position_std=float("nan")), np.random.default_rng(0))
