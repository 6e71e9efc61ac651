"""Error-state EKF on analytic trajectories: bias convergence at rest, constant-velocity flight,
a coordinated turn, a spinning body, delayed measurements, configuration errors."""

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from bulletrace.config import ConfigError, from_mapping
from bulletrace.estimation.ekf import ErrorStateEkf, EstimatorConfig
from bulletrace.evaluation.estimator_check import run_on_reference
from bulletrace.geometry import GRAVITY, attitude_error_deg, quat_exp, quat_mul, quat_to_rot, rot_to_quat
from bulletrace.sim.sensors import PoseSensorConfig, SensorConfig, SensorSuite


class Analytic:
    """A trajectory given by a function t -> dict(p, q, v, a, omega), with the lap sampling interface."""

    def __init__(self, f, duration: float):
        self.f, self.t0, self.t_end = f, 0.0, duration

    def sample_times(self, rate_hz: float) -> np.ndarray:
        return np.arange(int(round(self.t_end * rate_hz)) + 1) / rate_hz

    def sample(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        rows = [self.f(float(x)) for x in t]
        return SimpleNamespace(t=t, **{k: np.array([r[k] for r in rows]) for k in ("p", "q", "v", "a", "omega")})


LEVEL = np.array([1.0, 0.0, 0.0, 0.0])


def static(t):
    return dict(p=np.array([0.0, 0.0, 1.0]), q=LEVEL, v=np.zeros(3), a=np.zeros(3), omega=np.zeros(3))


VEL = np.array([5.0, 2.0, 0.5])  # m/s


def constant_velocity(t):
    yaw = math.atan2(VEL[1], VEL[0])
    return dict(p=np.array([0.0, 0.0, 2.0]) + VEL * t, q=np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]),
                v=VEL.copy(), a=np.zeros(3), omega=np.zeros(3))


RADIUS, SPEED = 5.0, 5.0  # m, m/s: 1 rad/s turn rate, 5 m/s² centripetal, 27° bank


def circle(t):
    """A coordinated turn: thrust along body z, heading along the velocity, constant body rates."""
    w = SPEED / RADIUS
    th = w * t
    p = np.array([RADIUS * math.cos(th), RADIUS * math.sin(th), 2.0])
    v = SPEED * np.array([-math.sin(th), math.cos(th), 0.0])
    a = -w * w * RADIUS * np.array([math.cos(th), math.sin(th), 0.0])
    zb = (a + [0, 0, GRAVITY]) / np.linalg.norm(a + [0, 0, GRAVITY])
    xc = np.array([-math.sin(th), math.cos(th), 0.0])
    yb = np.cross(zb, xc)
    yb /= np.linalg.norm(yb)
    r = np.stack([np.cross(yb, zb), yb, zb], axis=1)
    return dict(p=p, q=rot_to_quat(r), v=v, a=a, omega=r.T @ np.array([0.0, 0.0, w]))


SPIN = np.array([2.0, -1.5, 3.0])  # rad/s body, |ω| = 3.9 rad/s


def spin(t):
    return dict(p=np.array([0.0, 0.0, 1.0]), q=quat_exp(SPIN * t), v=np.zeros(3), a=np.zeros(3), omega=SPIN.copy())


def test_circle_is_a_consistent_trajectory():
    # The analytic turn's q, ω and a agree: q(t + h) ≈ q(t) ⊗ Exp(ω h), and thrust lies on body z.
    h = 1e-4
    s0, s1 = circle(1.0), circle(1.0 + h)
    assert float(attitude_error_deg(quat_mul(s0["q"], quat_exp(s0["omega"] * h)), s1["q"])) < 1e-6
    f_body = quat_to_rot(s0["q"]).T @ (s0["a"] + [0.0, 0.0, GRAVITY])
    np.testing.assert_allclose(f_body[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(s0["omega"]), SPEED / RADIUS, rtol=1e-12)


def test_static_biases_converge_to_the_true_biases():
    # 20 s at rest with a pose every 1/30 s: the turn-on offsets (σ 0.196 m/s², 8.7e-3 rad/s) are found.
    r = run_on_reference(Analytic(static, 20.0), SensorConfig(), None, seed=0)
    err_a = np.abs(np.subtract(r["bias_accel_est"], r["bias_accel_true"]))
    err_g = np.abs(np.subtract(r["bias_gyro_est"], r["bias_gyro_true"]))
    assert np.abs(r["bias_accel_true"]).max() > 0.05  # there was something to find
    assert err_a.max() < 0.01, err_a  # m/s², per axis
    assert err_g.max() < 5e-4, err_g  # rad/s (0.03 °/s), per axis
    assert r["rms_position_m"] < 0.02


def test_constant_velocity_flight_keeps_velocity_error_small():
    r = run_on_reference(Analytic(constant_velocity, 6.0), SensorConfig(), None, seed=1, settle_s=1.0)
    assert r["rms_velocity_mps"] < 0.05
    assert r["vel_err"][r["t"] >= 1.0].max() < 0.25
    assert r["rms_position_m"] < 0.03


@pytest.mark.parametrize("trajectory", [circle, spin])
def test_rotating_body_keeps_attitude_error_small(trajectory):
    r = run_on_reference(Analytic(trajectory, 6.0), SensorConfig(), None, seed=2, settle_s=1.0)
    assert r["rms_attitude_deg"] < 0.4
    assert r["max_attitude_deg"] < 1.0
    assert r["rms_position_m"] < 0.03
    assert r["rms_velocity_mps"] < 0.06
    assert r["rms_rate_radps"] < 0.01  # bias-corrected gyro against the true body rate


def _fly(trajectory, duration: float, sensors: SensorConfig, estimator: EstimatorConfig, seed: int,
         use_capture_time: bool = True, offset=None):
    """Sensors + filter along ``trajectory``; the filter starts ``offset`` = (δp m, δθ rad body, δv m/s)
    off the truth. Returns times (N,) and position (m), attitude (deg), velocity (m/s) errors (N,)."""
    rng = np.random.default_rng(seed)
    suite = SensorSuite(sensors, rng)
    suite.reset(rng)
    traj = Analytic(trajectory, duration)
    t = traj.sample_times(sensors.imu.rate_hz)
    ref = traj.sample(t)
    ekf = ErrorStateEkf(estimator)
    dp, dth, dv = offset if offset is not None else (np.zeros(3), np.zeros(3), np.zeros(3))
    ekf.reset(0.0, ref.p[0] + dp, quat_mul(ref.q[0], quat_exp(dth)), ref.v[0] + dv)
    err = np.empty((len(t), 3))
    for k in range(len(t)):
        out = suite.step(t[k], ref.p[k], ref.q[k], ref.v[k], ref.omega[k], ref.a[k])
        for m in out.poses:
            ekf.update_pose(m if use_capture_time else dataclasses.replace(m, t=m.t_arrival))
        err[k] = (np.linalg.norm(ekf.p - ref.p[k]), float(attitude_error_deg(ekf.q, ref.q[k])),
                  np.linalg.norm(ekf.v - ref.v[k]))
        ekf.predict(out.imu)
    return t, err


def _turn_position_rms(latency: float, use_capture_time: bool, seed: int = 3) -> float:
    sensors = SensorConfig(pose=PoseSensorConfig(latency_s=latency))
    t, err = _fly(circle, 6.0, sensors, EstimatorConfig.matching(sensors), seed, use_capture_time)
    return float(np.sqrt(np.mean(err[t >= 1.0, 0] ** 2)))


def test_filter_recovers_from_a_wrong_initial_guess():
    # Start 0.5 m, 10° and 1 m/s off (the initial covariance says so): within 2 s of the turn the
    # errors are back to the level of a filter started at the truth.
    sensors = SensorConfig()
    est = EstimatorConfig.matching(sensors, init_position_std=0.5, init_attitude_std_deg=10.0, init_velocity_std=1.0)
    offset = (np.array([0.3, -0.3, 0.25]), np.radians([6.0, -6.0, 5.0]), np.array([0.6, 0.5, -0.5]))
    t, err = _fly(circle, 4.0, sensors, est, 4, offset=offset)
    assert err[0, 0] > 0.45 and err[0, 1] > 9.0 and err[0, 2] > 0.9
    late = t >= 2.0
    assert np.sqrt(np.mean(err[late, 0] ** 2)) < 0.03
    assert np.sqrt(np.mean(err[late, 1] ** 2)) < 0.5
    assert np.sqrt(np.mean(err[late, 2] ** 2)) < 0.08


def test_delayed_poses_are_fused_at_their_capture_time():
    # 50 ms latency at 5 m/s: treating a pose as current misplaces it by ~0.25 m along the track.
    fused = _turn_position_rms(0.05, True)
    naive = _turn_position_rms(0.05, False)
    assert fused < 0.03
    assert fused < 0.5 * naive, (fused, naive)


def test_estimates_are_reproducible_from_the_seed():
    a = run_on_reference(Analytic(circle, 1.0), SensorConfig(), None, seed=5)["est"]
    b = run_on_reference(Analytic(circle, 1.0), SensorConfig(), None, seed=5)["est"]
    np.testing.assert_array_equal(a, b)


def test_matching_config_copies_the_sensor_noise():
    sensors = SensorConfig(pose=PoseSensorConfig(position_std=0.05, attitude_std_deg=1.0, latency_s=0.2))
    cfg = EstimatorConfig.matching(sensors)
    assert cfg.pose_position_std == 0.05 and cfg.pose_attitude_std_deg == 1.0
    assert cfg.history_s >= 0.4  # long enough to reach back past the latency
    assert cfg.accel_noise_density == sensors.imu.accel_noise_density


@pytest.mark.parametrize("field,value,expected", [
    ("pose_position_std", 0.0, "> 0"),
    ("pose_attitude_std_deg", -1.0, "> 0"),
    ("init_velocity_std", float("nan"), ">= 0"),
    ("history_s", -0.1, ">= 0"),
])
def test_bad_estimator_config_names_the_field(field, value, expected):
    with pytest.raises(ConfigError) as e:
        ErrorStateEkf(EstimatorConfig(**{field: value}))
    assert e.value.field == field and expected in e.value.expected
    with pytest.raises(ConfigError) as e:
        from_mapping(EstimatorConfig, {field: value} if math.isfinite(value) else {field: "x"}, "est.yaml")
    assert e.value.field == field and "est.yaml" in str(e.value)


def test_estimator_check_tool_prints_and_writes_json(tmp_path, capsys):
    import importlib.util
    import json

    from bulletrace.commands import cli
    from bulletrace.trajectory import LAPS_DIR

    tool = importlib.import_module("bulletrace.commands.estimator_check")
    lines = (LAPS_DIR / "flat" / "test_00.csv").read_text().splitlines()
    short = tmp_path / "short.csv"  # the first 1.5 s of a flat lap
    short.write_text("\n".join(lines[:152]) + "\n")
    out = tmp_path / "r.json"
    assert cli.run(tool.main, tool.build_parser(), ["--laps", str(short), "--out", str(out)]) == 0
    row = json.loads(out.read_text())["rows"][0]
    assert row["lap"] == "short" and row["rms_position_m"] < 0.1 and row["rms_attitude_deg"] < 2.0
    assert "pos m" in capsys.readouterr().out
