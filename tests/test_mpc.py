"""MPC expert: closed-loop tracking, limits, failure handling and warm start.

The plant is an RK4 simulation (500 Hz) of the same simplified quadrotor model with a
first-order lag on the body rates (τ = 30 ms, a stand-in for the rate controller);
each 20 Hz command is held for 50 ms.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

from bulletrace.bench.mpc import SinusoidReference, benchmark_mpc, simulate_model
from bulletrace.config import ConfigError, from_mapping
from bulletrace.control.mpc import MPCConfig, MPCExpert, MPCResult, codegen
from bulletrace.geometry import quat_to_rot

SIM_DT = 0.002  # s, 500 Hz
RATE_TAU = 0.03  # s


def _plant_step(x: np.ndarray, cmd: np.ndarray, duration: float, tau: float = RATE_TAU,
                gain: float = 1.0) -> np.ndarray:
    """Advance the plant; ``gain`` scales the thrust actually produced (model error)."""
    return simulate_model(x, cmd, duration, SIM_DT, rate_tau=tau, thrust_gain=gain)


def _ref_state(ref, t: float) -> np.ndarray:
    s = ref.sample(np.array([t]))
    return np.concatenate([s.p[0], s.q[0], s.v[0], s.omega[0]])


def _closed_loop(expert: MPCExpert, ref, x0: np.ndarray, duration: float, tau: float = RATE_TAU,
                 gain: float = 1.0):
    """Fly ``duration`` s; returns times, position errors (m), commands, results."""
    period = 1.0 / expert.config.rate_hz
    x, t = x0.copy(), 0.0
    times, errors, commands, results = [], [], [], []
    for _ in range(int(round(duration / period))):
        res = expert(t, x, ref)
        times.append(t)
        errors.append(float(np.linalg.norm(x[:3] - ref.sample(np.array([t])).p[0])))
        commands.append(res.command)
        results.append(res)
        x = _plant_step(x, res.command, period, tau, gain)
        t += period
    return np.array(times), np.array(errors), np.array(commands), results, x


@pytest.fixture(scope="module")
def expert() -> MPCExpert:
    return MPCExpert()


def _assert_within_limits(commands: np.ndarray, cfg: MPCConfig) -> None:
    assert np.all(np.isfinite(commands))
    assert np.all(commands[:, 0] >= cfg.thrust_min - 1e-9)
    assert np.all(commands[:, 0] <= cfg.thrust_max + 1e-9)
    assert np.all(np.abs(commands[:, 1:]) <= cfg.body_rate_max + 1e-9)


def test_reference_helper_is_flat():
    """The test reference's attitude, thrust and rates agree with its own kinematics."""
    ref = SinusoidReference.figure_eight(10.0, 0.92)
    t, h = np.linspace(0.0, 7.0, 50), 1e-5
    s = ref.sample(t)
    R = quat_to_rot(s.q)
    np.testing.assert_allclose(R[:, :, 2] * s.thrust[:, None], s.a + [0, 0, 9.81], atol=1e-9)
    dR = (quat_to_rot(ref.sample(t + h).q) - quat_to_rot(ref.sample(t - h).q)) / (2 * h)
    W = np.einsum("nji,njk->nik", R, dR)
    np.testing.assert_allclose(s.omega, np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], 1), atol=1e-5)


def test_hover_converges_from_1m_offset(expert):
    expert.reset()
    ref = SinusoidReference.hover((0.0, 0.0, 2.0))
    x0 = _ref_state(ref, 0.0)
    x0[:3] += np.array([0.6, -0.6, 0.53])  # 1.0 m away
    t, err, cmds, results, x = _closed_loop(expert, ref, x0, 5.0)
    assert err[0] == pytest.approx(1.0, abs=0.01)
    assert np.all(err[t >= 3.0] < 0.02), err[t >= 3.0].max()
    assert np.linalg.norm(x[7:10]) < 0.02
    assert all(r.success for r in results)
    _assert_within_limits(cmds, expert.config)


def test_tracks_aggressive_circle(expert):
    """Radius 8 m at 10 m/s: 12.5 m/s² centripetal, c ≈ 15.9 m/s²; start 0.3 m off."""
    expert.reset()
    ref = SinusoidReference.circle(8.0, 10.0)
    x0 = _ref_state(ref, 0.0)
    x0[:3] += np.array([0.0, 0.3, 0.0])
    t, err, cmds, results, _ = _closed_loop(expert, ref, x0, 7.0)
    late = err[t >= 1.0]
    assert late.mean() <= 0.3, f"mean {late.mean():.3f} m after 1 s"
    assert late.max() <= 1.0, f"max {late.max():.3f} m after 1 s"
    assert all(r.success for r in results)
    _assert_within_limits(cmds, expert.config)


def test_tracks_figure_eight_with_model_error(expert):
    """Up to 13 m/s, 18 m/s², ωz 5.4 rad/s; the plant lags 60 ms and makes 5 % less thrust."""
    expert.reset()
    ref = SinusoidReference.figure_eight(10.0, 0.92)
    t, err, cmds, results, _ = _closed_loop(expert, ref, _ref_state(ref, 0.0), 8.0, tau=0.06,
                                            gain=0.95)
    late = err[t >= 1.0]
    assert late.mean() <= 0.3 and late.max() <= 1.0, f"mean {late.mean():.3f} m, max {late.max():.3f} m"
    # No command chatter: consecutive body-rate commands stay close.
    assert np.abs(np.diff(cmds[:, 1:], axis=0)).mean() < 0.5
    _assert_within_limits(cmds, expert.config)


def test_commands_respect_limits_when_reference_is_infeasible(expert):
    """Radius 4 m at 10 m/s needs c ≈ 27 m/s² > 21.7: commands saturate, never exceed."""
    expert.reset()
    ref = SinusoidReference.circle(4.0, 10.0)
    t, err, cmds, results, _ = _closed_loop(expert, ref, _ref_state(ref, 0.0), 3.0)
    cfg = expert.config
    _assert_within_limits(cmds, cfg)
    assert np.any(cmds[:, 0] >= cfg.thrust_max - 1e-6)  # the thrust limit was active
    for r in results:
        _assert_within_limits(r.inputs, cfg)
    assert all(r.success for r in results)


@pytest.mark.parametrize("bad", ["nan_state", "overflow_state", "nan_reference"])
def test_failure_returns_shifted_previous_input(expert, bad):
    expert.reset()
    ref = SinusoidReference.circle(8.0, 10.0)
    x = _ref_state(ref, 0.0)
    first = expert(0.0, x, ref)
    assert first.success and first.failures == 0

    class NanRef:
        def sample(self, t):
            s = ref.sample(t)
            s.p = np.full_like(s.p, np.nan)
            return s

    def broken(state):
        state = state.copy()
        if bad == "nan_state":
            state[0] = np.nan
        elif bad == "overflow_state":
            state[7:10] = 1e300  # finite, but the QP data overflow
        return state

    use_ref = NanRef() if bad == "nan_reference" else ref
    r1 = expert(0.05, broken(x), use_ref)  # still inside interval 0 of the plan
    r2 = expert(0.10, broken(x), use_ref)  # interval 1
    for r, k, n in ((r1, 0, 1), (r2, 1, 2)):
        assert isinstance(r, MPCResult)
        assert not r.success and r.status != "ok"
        assert r.failures == n
        np.testing.assert_allclose(r.command, first.inputs[k])
        assert r.predicted_states.shape == (21, 10) and r.inputs.shape == (20, 4)
    # The expert recovers once the state is sane again; the count is kept until reset.
    r3 = expert(0.15, x, ref)
    assert r3.success and r3.failures == 2
    expert.reset()
    assert expert(0.0, x, ref).failures == 0


def test_failure_before_any_plan_commands_hover(expert):
    expert.reset()
    ref = SinusoidReference.hover((0.0, 0.0, 2.0))
    r = expert(0.0, np.full(13, np.nan), ref)
    assert not r.success and r.failures == 1
    np.testing.assert_allclose(r.command, [9.81, 0.0, 0.0, 0.0])


def test_warm_start(expert):
    """The cold call iterates; a repeat from the same state needs one step and agrees."""
    expert.reset()
    ref = SinusoidReference.circle(8.0, 10.0)
    x = _ref_state(ref, 0.0)
    x[:3] += 0.2
    cold = expert(0.0, x, ref)
    warm = expert(0.0, x, ref)
    assert cold.sqp_iterations > 1
    assert warm.sqp_iterations == 1
    np.testing.assert_allclose(warm.command, cold.command, atol=1e-3)
    np.testing.assert_allclose(warm.predicted_states, cold.predicted_states, atol=1e-3)
    # One step later the shifted plan is a good guess: the new plan is close to it.
    x_next = _plant_step(x, cold.command, 0.05)
    nxt = expert(0.05, x_next, ref)
    assert nxt.sqp_iterations == 1
    assert np.linalg.norm(nxt.predicted_states[10, :3] - cold.predicted_states[10, :3] - 0.5 * (
        cold.predicted_states[11, :3] - cold.predicted_states[10, :3])) < 0.2


def test_quaternion_sign_does_not_matter(expert):
    ref = SinusoidReference.circle(8.0, 10.0)
    x = _ref_state(ref, 0.3)
    x[:3] += 0.1
    expert.reset()
    a = expert(0.3, x, ref)
    x_flipped = x.copy()
    x_flipped[3:7] *= -1
    expert.reset()
    b = expert(0.3, x_flipped, ref)
    np.testing.assert_allclose(a.command, b.command, atol=1e-6)


def test_hpipm_and_daqp_agree(expert):
    ref = SinusoidReference.figure_eight(10.0, 0.92)
    x = _ref_state(ref, 1.0)
    x[:3] += np.array([0.3, -0.2, 0.1])
    expert.reset()
    a = expert(1.0, x, ref)
    b = MPCExpert(dataclasses.replace(expert.config, solver="hpipm"))(1.0, x, ref)
    assert a.success and b.success
    np.testing.assert_allclose(a.command, b.command, atol=1e-4)
    np.testing.assert_allclose(a.predicted_states, b.predicted_states, atol=1e-4)


def test_condensed_qp_equals_the_explicit_elimination_of_the_states():
    """The recursion-based Hessian and gradient equal H = 2(ΓᵀQ̄Γ + R̄), g = 2(ΓᵀQ̄(x_free - x_ref) - R̄ u_ref)
    built from the explicit Γ, on random affine models (relative 1e-10), and the expansion the states."""
    from bulletrace.control.mpc.qp import condensing_functions
    cfg = MPCConfig()
    N, nx, nu = cfg.steps, 10, 4
    rng = np.random.default_rng(3)
    A = np.eye(nx) + 0.1 * rng.standard_normal((N, nx, nx))
    B = 0.1 * rng.standard_normal((N, nx, nu))
    b, x0 = rng.standard_normal((N, nx)), rng.standard_normal(nx)
    Xr, Ur = rng.standard_normal((N + 1, nx)), rng.standard_normal((N, nu))
    Gamma = np.zeros((N + 1, nx, N * nu))
    xfree = np.zeros((N + 1, nx))
    xfree[0] = x0
    for k in range(N):
        Gamma[k + 1] = A[k] @ Gamma[k]
        Gamma[k + 1][:, k * nu:(k + 1) * nu] = B[k]
        xfree[k + 1] = A[k] @ xfree[k] + b[k]
    q = np.asarray(cfg.q_diag, dtype=float)
    weights = [q] * N + [cfg.terminal_scale * q]
    r = np.tile(np.asarray(cfg.r_diag, dtype=float), N)
    H = 2 * sum(Gamma[k].T @ (weights[k][:, None] * Gamma[k]) for k in range(1, N + 1)) + 2 * np.diag(r)
    g = 2 * sum(Gamma[k].T @ (weights[k] * (xfree[k] - Xr[k])) for k in range(1, N + 1)) - 2 * r * Ur.ravel()
    fns = condensing_functions(cfg)
    # CasADi is column-major: the (10, 10N) [A_0 … A_{N-1}] is the C array of A_kᵀ.
    args = [A.transpose(0, 2, 1).reshape(N * nx, nx).T, B.transpose(0, 2, 1).reshape(N * nu, nx).T,
            b.T, x0, Xr.T, Ur.T]
    H_c, g_c = (np.asarray(v) for v in fns["mpc_condense"](*args))
    scale = np.abs(H).max()
    np.testing.assert_allclose(H_c, H, rtol=0, atol=1e-10 * scale)
    np.testing.assert_allclose(g_c.ravel(), g, rtol=0, atol=1e-10 * np.abs(g).max())
    u = rng.standard_normal((N, nu))
    X = np.asarray(fns["mpc_expand"](*args[:4], u.T)).T
    np.testing.assert_allclose(X, xfree + Gamma @ u.ravel(), atol=1e-9)


HAVE_COMPILER = codegen._find_compiler() is not None


def test_compiled_exactly_when_a_compiler_exists(expert):
    """Code generation is the default; without a C compiler the expert runs interpreted (by design)."""
    assert expert.config.codegen
    assert expert.compiled == HAVE_COMPILER
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # codegen off: interpreted, and no warning about it
        assert not MPCExpert(dataclasses.replace(expert.config, codegen=False)).compiled


def test_interpreted_fallback_matches_default(expert, monkeypatch):
    """Without a compiler the expert warns, runs interpreted and commands what the default
    expert (compiled where this machine has a compiler) commands."""
    ref = SinusoidReference.circle(8.0, 10.0)
    x = _ref_state(ref, 0.0)
    x[:3] += 0.2
    expert.reset()
    a = expert(0.0, x, ref)
    monkeypatch.setattr(codegen, "_find_compiler", lambda: None)
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        slow = MPCExpert(expert.config)
    assert not slow.compiled
    b = slow(0.0, x, ref)
    assert a.success and b.success
    np.testing.assert_allclose(a.command, b.command, atol=1e-8)
    np.testing.assert_allclose(a.predicted_states, b.predicted_states, atol=1e-8)


@pytest.mark.skipif(not HAVE_COMPILER, reason="no C compiler ($CC, gcc, cc, clang): nothing is compiled, so "
                    "there is no cache to test (the interpreted fallback is tested everywhere)")
def test_codegen_cache(tmp_path):
    cfg = MPCConfig(cache_dir=str(tmp_path))
    first = MPCExpert(cfg)
    libs = list(tmp_path.glob("*/bulletrace_mpc.so"))
    assert first.compiled and len(libs) == 1
    mtime = libs[0].stat().st_mtime_ns
    assert MPCExpert(cfg).compiled
    assert libs[0].stat().st_mtime_ns == mtime  # reused, not rebuilt
    other = dataclasses.replace(cfg, steps=10)
    assert MPCExpert(other).compiled
    assert len(list(tmp_path.glob("*/bulletrace_mpc.so"))) == 2
    assert not list(tmp_path.glob("*/tmp*"))  # no temporaries left behind


def test_config_from_mapping_validates():
    cfg = from_mapping(MPCConfig, {"r_diag": [1, 1, 1, 1], "solver": "hpipm"}, "test.yaml")
    assert cfg.r_diag == (1.0, 1.0, 1.0, 1.0) and cfg.dt == pytest.approx(0.1)
    with pytest.raises(ConfigError, match="q_diag"):
        from_mapping(MPCConfig, {"q_diag": [1, 2, 3]}, "test.yaml")
    with pytest.raises(ConfigError, match="thrust_max"):
        from_mapping(MPCConfig, {"thrust_min": 5.0, "thrust_max": 4.0}, "test.yaml")
    with pytest.raises(ConfigError, match="solver"):
        from_mapping(MPCConfig, {"solver": "ipopt"}, "test.yaml")


def test_benchmark_runs():
    out = benchmark_mpc(n=20, warmup=2)
    assert out["n"] == 20 and out["failures"] == 0
    assert out["compiled"] == HAVE_COMPILER
    assert out["max_position_error_m"] < 0.5


def test_pickles_for_worker_processes(expert):
    import pickle

    ref = SinusoidReference.circle(8.0, 10.0)
    x = _ref_state(ref, 0.0)
    expert.reset()
    a = expert(0.0, x, ref)
    clone = pickle.loads(pickle.dumps(expert))
    np.testing.assert_allclose(clone(0.05, x, ref).command, expert(0.05, x, ref).command)
    assert a.success
