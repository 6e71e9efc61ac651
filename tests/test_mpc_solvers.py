"""The MPC's fast paths: the Riccati solution of the unbounded QP and the reference table.

Both must give what the slower path gives (the condensed QP solved by DAQP; the reference
sampled at every solve) within rounding, and step aside where they do not apply (a bound
binds; solves off the grid; another reference).
"""

from __future__ import annotations

import numpy as np
import pytest

from bulletrace.bench.mpc import SinusoidReference, simulate_model
from bulletrace.control.mpc import MPCConfig, MPCExpert
from bulletrace.control.mpc.qp import CondensedQP, condensing_functions
from bulletrace.control.mpc.reference_grid import ReferenceGrid, _rows
from bulletrace.control.mpc.riccati import riccati_function
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap

N, NX, NU = MPCConfig().steps, 10, 4


def _random_models(seed: int, thrust_ref: float = 9.81):
    """Affine interval models near the identity, a state and a reference (C layouts of qp.py)."""
    rng = np.random.default_rng(seed)
    At = (np.eye(NX) + 0.05 * rng.standard_normal((N, NX, NX))).transpose(0, 2, 1).copy()  # A_kᵀ
    Bt = 0.05 * rng.standard_normal((N, NU, NX))
    b, x0 = 0.1 * rng.standard_normal((N, NX)), rng.standard_normal(NX)
    Xr = x0 + 0.1 * rng.standard_normal((N + 1, NX))
    Ur = np.column_stack([np.full(N, thrust_ref), 0.3 * rng.standard_normal((N, 3))])
    return At, Bt, b, x0, Xr, Ur


def _casadi_args(At, Bt, b, x0, Xr, Ur):
    """The same arrays as CasADi's column-major matrices: (10, 10N), (10, 4N), (10, N), …"""
    return [At.reshape(N * NX, NX).T, Bt.reshape(N * NU, NX).T, b.T, x0, Xr.T, Ur.T]


# The default weights and others: a terminal weight and unequal input weights catch a recursion
# that drops or permutes them.
CONFIGS = [MPCConfig(), MPCConfig(terminal_scale=5.0, r_diag=(0.5, 2.0, 1.0, 3.0))]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("cfg", CONFIGS, ids=["default", "weighted"])
def test_the_riccati_solution_is_the_minimiser_of_the_condensed_qp_without_bounds(seed, cfg):
    """U = -H⁻¹g of the condensed QP (relative 1e-9), and X the states those inputs give."""
    args = _casadi_args(*_random_models(seed))
    fns = condensing_functions(cfg)
    H, g = (np.asarray(v) for v in fns["mpc_condense"](*args))
    u_star = np.linalg.solve(H, -g.ravel())
    U, X = (np.asarray(v) for v in riccati_function(cfg)["mpc_riccati"](*args))
    np.testing.assert_allclose(U.T.ravel(), u_star, rtol=0, atol=1e-9 * np.abs(u_star).max())
    X_expected = np.asarray(fns["mpc_expand"](*args[:4], U))
    np.testing.assert_allclose(X, X_expected, rtol=0, atol=1e-9 * np.abs(X_expected).max())


@pytest.mark.parametrize("cfg", CONFIGS, ids=["default", "weighted"])
def test_the_qp_takes_the_riccati_solution_only_where_no_bound_binds(cfg):
    """Inside the bounds: DAQP's solution within 1e-9, DAQP not called. A thrust reference of
    60 m/s² (above the 21.7 limit): DAQP solves it, a bound binds, the inputs keep them."""
    fast, daqp = CondensedQP(cfg), CondensedQP(cfg, unbounded_first=False)
    for thrust_ref, expect in ((9.81, "riccati"), (60.0, "daqp")):
        At, Bt, b, x0, Xr, Ur = _random_models(6, thrust_ref)  # seed 6: inside at 9.81
        Xg, Ug = Xr.copy(), Ur.copy()
        X1, U1, ret1 = fast.solve(x0, Xg, Ug, Xr, Ur, At, Bt, b)
        took = "riccati" if fast.stats()["return_status"] == "riccati" else "daqp"
        X2, U2, ret2 = daqp.solve(x0, Xg, Ug, Xr, Ur, At, Bt, b)
        assert took == expect and ret1 == ret2 == 0
        assert daqp.stats()["return_status"] != "riccati" and daqp.stats()["success"]
        np.testing.assert_allclose(U1, U2, rtol=0, atol=1e-9 * np.abs(U2).max())
        np.testing.assert_allclose(X1, X2, rtol=0, atol=1e-9 * np.abs(X2).max())
        assert (U1[:, 0] <= cfg.thrust_max + 1e-9).all() and (U1[:, 0] >= cfg.thrust_min - 1e-9).all()
    at_bound = (np.abs(U1 - cfg.u_min) < 1e-6) | (np.abs(U1 - cfg.u_max) < 1e-6)
    assert at_bound.any()  # a bound did bind in the second case


# ------------------------------------------------------------------ the reference table


@pytest.fixture(scope="module")
def lap():
    return load_lap(lap_dir("flat") / "train_00.csv", load_track("flat"))


def _direct(reference, t: float, h: float):
    s = reference.sample(t + np.arange(2 * N + 1) * h)
    rows = np.column_stack([s.p, s.q, s.v, s.thrust, s.omega])
    return rows[0::2, :10], rows[1::2, 10:]


@pytest.mark.parametrize("rate_hz", [20.0, 25.0, 50.0])
def test_windows_along_a_lap_equal_direct_samples_and_one_table_serves_them(lap, rate_hz):
    """Solves at a fixed rate (timed t0 + i / rate, as a flight's ticks): every window equals the
    lap sampled at its own times within 1e-9, and 150 solves need at most two tables."""
    h = MPCConfig().dt / 2
    grid = ReferenceGrid(N, h)
    for i in range(150):
        t = lap.t0 + i / rate_hz
        Xr, Ur = grid.window(t, lap)
        Xd, Ud = _direct(lap, t, h)
        np.testing.assert_allclose(Xr, Xd, rtol=0, atol=1e-9)
        np.testing.assert_allclose(Ur, Ud, rtol=0, atol=1e-9)
    assert 1 <= grid.tables_built <= 2
    grid.reset()
    assert grid.tables_built == 0
    np.testing.assert_allclose(grid.window(lap.t0 + 1.0, lap)[0], _direct(lap, lap.t0 + 1.0, h)[0], atol=1e-12)


def test_windows_off_the_grid_another_reference_and_past_the_table(lap):
    """Random times are sampled directly (no table); alternating references each get their
    own samples; a short table is rebuilt when the solves run past it."""
    h = MPCConfig().dt / 2
    rng = np.random.default_rng(0)
    grid = ReferenceGrid(N, h)
    for t in np.sort(rng.uniform(lap.t0, lap.t_end, 40)):
        np.testing.assert_allclose(grid.window(float(t), lap)[0], _direct(lap, float(t), h)[0], atol=1e-12)
    assert grid.tables_built == 0
    circle = SinusoidReference.circle(5.0, 8.0)
    grid = ReferenceGrid(N, h)
    for k in range(30):
        t = lap.t0 + 0.05 * (k // 2)
        ref = lap if k % 2 == 0 else circle
        np.testing.assert_allclose(grid.window(t, ref)[0], _direct(ref, t, h)[0], atol=1e-9)
    assert grid.tables_built == 0
    grid = ReferenceGrid(N, h, ahead=10)
    t = lap.t0
    for _ in range(80):
        np.testing.assert_allclose(grid.window(t, lap)[1], _direct(lap, t, h)[1], atol=1e-9)
        t += 0.05
    assert grid.tables_built >= 7


def test_a_time_just_off_the_grid_and_uneven_intervals_are_sampled_directly(lap):
    """1e-7 s off a table's grid (a table read would be ~1e-6 m off), and intervals alternating
    between 14 and 15 physics steps of 500 Hz (35 Hz solves), which fit no grid steadily."""
    h = MPCConfig().dt / 2
    grid = ReferenceGrid(N, h)
    for i in range(5):
        grid.window(lap.t0 + 0.05 * i, lap)
    assert grid.tables_built == 1
    t = lap.t0 + 0.25 + 1e-7
    np.testing.assert_allclose(grid.window(t, lap)[0], _direct(lap, t, h)[0], rtol=0, atol=1e-12)
    grid = ReferenceGrid(N, h)
    steps = np.cumsum([0] + [14, 15] * 40)
    for s in steps:
        t = lap.t0 + s / 500.0
        np.testing.assert_allclose(grid.window(t, lap)[1], _direct(lap, t, h)[1], rtol=0, atol=1e-12)
    assert grid.tables_built == 0


def test_the_expert_with_both_fast_paths_flies_as_without_them(lap):
    """Closed loop along the flat lap (60 solves at 20 Hz): the commands and plans of the
    expert equal those of one that samples every window and always calls DAQP (1e-8)."""
    fast, slow = MPCExpert(), MPCExpert()
    slow._qp._riccati = None  # the slow paths, switched in place (internal attributes)
    tau = np.arange(2 * N + 1) * (slow.config.dt / 2)
    slow._grid.window = lambda t, ref: ReferenceGrid._split(_rows(ref.sample(t + tau)))
    s0 = lap.sample(lap.t0)
    x = np.concatenate([s0.p[0], s0.q[0], s0.v[0], s0.omega[0]])
    x[:3] += [0.2, -0.1, 0.1]
    for i in range(60):
        t = lap.t0 + i / 20.0
        a, b = fast.solve(t, x, lap), slow.solve(t, x, lap)
        assert a.success and b.success
        np.testing.assert_allclose(a.command, b.command, rtol=0, atol=1e-8)
        np.testing.assert_allclose(a.predicted_states, b.predicted_states, rtol=0, atol=1e-8)
        x = simulate_model(x, a.command, 0.05, dt=0.005)
    assert fast._grid.tables_built >= 1
