"""MPC benchmark scaffolding: a smooth test reference, the model simulated in numpy, solve times.

Used by ``bulletrace bench`` (``bench_mpc``) and the MPC tests; not part of the flying code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from bulletrace.control.mpc import MPCExpert
from bulletrace.control.mpc.model import model_rates  # CasADi loads only when this runs
from bulletrace.geometry import GRAVITY, rot_to_quat
from bulletrace.sim.track import load_track
from bulletrace.trajectory import lap_dir, load_lap
from bulletrace.trajectory.lap import SampledLap

if TYPE_CHECKING:
    from bulletrace.control.mpc import MPCConfig


# ------------------------------------------------------------------ MPC solve times


@dataclass
class FlatSample:
    """States of a :class:`SinusoidReference` at times t (N,): the fields of :class:`bulletrace.trajectory.FlatState`
    but the jerk (units and frames as there).
    """

    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    omega: np.ndarray
    thrust: np.ndarray


class SinusoidReference:
    """Flat reference p_i(t) = c_i + a_i sin(w_i t + φ_i), heading along the velocity.

    Attitude, thrust and body rates by differential flatness: c = |p̈ - g|, body z along
    p̈ - g, heading ψ along the horizontal velocity, ω from the jerk and ψ̇ (Faessler
    et al. 2018). Used by :func:`benchmark_mpc` and the MPC tests; the real laps live in
    :mod:`bulletrace.trajectory`. Units: m, s, rad; world frame z up.
    """

    def __init__(self, center, amplitude, freq, phase, yaw_fixed: float | None = None):
        self.c = np.asarray(center, dtype=float)
        self.a = np.asarray(amplitude, dtype=float)
        self.w = np.asarray(freq, dtype=float)
        self.phi = np.asarray(phase, dtype=float)
        self.yaw_fixed = yaw_fixed
        self.t0, self.t_end = 0.0, math.inf  # the Reference protocol: defined at every time

    @classmethod
    def circle(cls, radius: float, speed: float, height: float = 2.0) -> SinusoidReference:
        """A horizontal circle of ``radius`` m flown at ``speed`` m/s, ``height`` m up."""
        w = speed / radius
        return cls((0, 0, height), (radius, radius, 0), (w, w, 0), (math.pi / 2, 0, 0))

    @classmethod
    def figure_eight(cls, size: float, w: float, height: float = 2.0) -> SinusoidReference:
        """A figure-eight (x = size sin wt, y = size/2 sin 2wt; m, rad/s), ``height`` m up."""
        return cls((0, 0, height), (size, size / 2, 0), (w, 2 * w, 0), (0, 0, 0))

    @classmethod
    def hover(cls, position, yaw: float = 0.0) -> SinusoidReference:
        """Hovering at ``position`` (world m) with heading ``yaw`` (rad)."""
        return cls(position, (0, 0, 0), (0, 0, 0), (0, 0, 0), yaw_fixed=yaw)

    def sample(self, t) -> FlatSample:
        """Position and its derivatives at times ``t`` (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        arg = self.w * t[:, None] + self.phi
        sn, cs = np.sin(arg), np.cos(arg)
        p = self.c + self.a * sn
        v = self.a * self.w * cs
        acc = -self.a * self.w**2 * sn
        jerk = -self.a * self.w**3 * cs
        thrust_vec = acc + np.array([0.0, 0.0, GRAVITY])
        c = np.linalg.norm(thrust_vec, axis=1)
        zb = thrust_vec / c[:, None]
        if self.yaw_fixed is not None:
            yaw, yaw_rate = np.full(len(t), self.yaw_fixed), np.zeros(len(t))
        else:
            yaw = np.arctan2(v[:, 1], v[:, 0])
            yaw_rate = (v[:, 0] * acc[:, 1] - v[:, 1] * acc[:, 0]) / np.maximum(
                v[:, 0] ** 2 + v[:, 1] ** 2, 1e-9)
        # Faessler et al. 2018: x_B ∝ y_C × z_B, y_B = z_B × x_B, and the matching rates; written out
        # per component (numpy's cross and stack cost more than the arithmetic on 21 nodes).
        cy, sy = np.cos(yaw), np.sin(yaw)
        zx, zy, zz = zb[:, 0], zb[:, 1], zb[:, 2]
        xb = np.empty_like(zb)  # y_C × z_B with y_C = (-sin ψ, cos ψ, 0)
        xb[:, 0], xb[:, 1], xb[:, 2] = cy * zz, sy * zz, -sy * zy - cy * zx
        n_ycz = np.sqrt((xb * xb).sum(axis=1))
        xb /= n_ycz[:, None]
        yb = np.empty_like(zb)  # z_B × x_B
        yb[:, 0] = zy * xb[:, 2] - zz * xb[:, 1]
        yb[:, 1] = zz * xb[:, 0] - zx * xb[:, 2]
        yb[:, 2] = zx * xb[:, 1] - zy * xb[:, 0]
        wx = -(yb * jerk).sum(axis=1) / c
        wy = (xb * jerk).sum(axis=1) / c
        xc_xb = cy * xb[:, 0] + sy * xb[:, 1]  # x_C · x_B, x_C = (cos ψ, sin ψ, 0)
        yc_zb = -sy * zx + cy * zy  # y_C · z_B
        wz = (yaw_rate * xc_xb + wy * yc_zb) / n_ycz
        q = rot_to_quat(np.stack([xb, yb, zb], axis=2))
        return FlatSample(t=t, p=p, q=q, v=v, a=acc, omega=np.stack([wx, wy, wz], axis=1),
                           thrust=c)


def simulate_model(state: np.ndarray, command: np.ndarray, duration: float, dt: float = 0.002,
                   rate_tau: float = 0.03, thrust_gain: float = 1.0) -> np.ndarray:
    """Hold ``command`` for ``duration`` s: RK4 steps of ``dt`` s of the MPC's model
    (:func:`bulletrace.control.mpc.model.model_rates`) as a plant.

    ``state`` (13,) = (p m world, q wxyz, v m/s world, ω rad/s body), returned advanced;
    ``command`` (4,) = (c m/s², ω_cmd rad/s body). The body rates follow the command with
    a first-order lag of ``rate_tau`` s (0: ω = ω_cmd at once, the MPC's own model); the
    thrust produced is ``thrust_gain`` · c (a model error). q is renormalised every step.
    """
    command = np.asarray(command, dtype=float)
    c = thrust_gain * command[0]

    def f(x: np.ndarray) -> np.ndarray:
        w = x[10:13]
        q_dot, v_dot = model_rates(x[3:7], c, w)
        w_dot = (command[1:] - w) / rate_tau if rate_tau > 0 else np.zeros(3)
        return np.concatenate([x[7:10], q_dot, v_dot, w_dot])

    x = np.array(state, dtype=float)
    if rate_tau <= 0:
        x[10:13] = command[1:]
    for _ in range(int(round(duration / dt))):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[3:7] /= math.sqrt(float(x[3:7] @ x[3:7]))
    return x


def benchmark_mpc(n: int = 500, config: MPCConfig | None = None, warmup: int = 5,
                  reference: Any = None) -> dict[str, Any]:
    """Time ``n`` closed-loop solves along an aggressive figure-eight.

    The reference is a figure-eight 20 m × 10 m flown at up to 13 m/s with up to
    ~18 m/s² horizontal acceleration (c up to ~20.5 m/s²). Between solves the model is
    simulated for 1/rate_hz s with a 30 ms body-rate lag. Only ``solve`` is timed
    (wall clock, this process, one thread). Returns median/p99/mean/max in ms, the
    failure count and the mean/max position error (m).

    ``reference``: another reference to track instead (e.g. a :class:`bulletrace.trajectory.SampledLap`,
    as in flights), from its ``t0``; at most ``n`` solves, none past its ``t_end``.
    """
    expert = MPCExpert(config)
    cfg = expert.config
    ref = reference if reference is not None else SinusoidReference.figure_eight(10.0, 0.92)
    t0 = t = float(ref.t0)
    period = 1.0 / cfg.rate_hz
    if math.isfinite(ref.t_end):
        n = min(n, int((ref.t_end - t) / period) - warmup)
    s0 = ref.sample(t)
    x = np.concatenate([s0.p[0], s0.q[0], s0.v[0], s0.omega[0]])
    times, errors = [], []
    for i in range(n + warmup):
        res = expert.solve(t, x, ref)
        if i >= warmup:
            times.append(res.solve_time_s)
            errors.append(float(np.linalg.norm(x[:3] - ref.sample(t).p[0])))
        x = simulate_model(x, res.command, period, dt=0.005)
        t = t0 + (i + 1) * period  # as flights time their ticks (t0 + step / rate), not accumulated
    ms = np.asarray(times) * 1e3
    return dict(median_ms=float(np.median(ms)), p99_ms=float(np.percentile(ms, 99)),
                mean_ms=float(ms.mean()), max_ms=float(ms.max()), n=int(n),
                failures=int(expert.failures), solver=cfg.solver, compiled=expert.compiled,
                mean_position_error_m=float(np.mean(errors)),
                max_position_error_m=float(np.max(errors)))


def sampled_figure_eight(duration_s: float = 30.0, hz: float = 500.0) -> Any:
    """:func:`benchmark_mpc`'s figure-eight tabulated at ``hz`` for ``duration_s`` s, a
    :class:`bulletrace.trajectory.SampledLap` as flights' stored laps are (the analytic reference
    computes the flatness of every horizon node at every solve, which flights never do).
    """
    s = SinusoidReference.figure_eight(10.0, 0.92).sample(np.arange(0.0, duration_s, 1.0 / hz))
    return SampledLap(s.t, s.p, s.q, s.v, s.a, s.omega, s.thrust)


def bench_mpc(n: int = 500) -> dict:
    """MPC expert solve times along an aggressive figure-eight (its analytic reference, ``mpc_*``, and
    tabulated as flights sample a lap, ``mpc_sampled_*``) and along the flat track's lap ``train_00``
    as flights sample it (a stored lap; see :func:`benchmark_mpc`).
    """
    r = {f"mpc_{k}": v for k, v in benchmark_mpc(n).items()}
    r.update({f"mpc_sampled_{k}": v for k, v in benchmark_mpc(n, reference=sampled_figure_eight()).items()})
    lap = load_lap(lap_dir("flat") / "train_00.csv", load_track("flat"))
    r.update({f"mpc_lap_{k}": v for k, v in benchmark_mpc(n, reference=lap).items()})
    return r


