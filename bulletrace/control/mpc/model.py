"""The simplified quadrotor model of the MPC, discretised with RK4: symbolic (CasADi) and numeric (numpy).

State x = (p m world, q wxyz body->world, v m/s world), input u = (c m/s² mass-normalised
collective thrust, ω rad/s body)::

    ṗ = v,   q̇ = ½ q ⊗ (0, ω),   v̇ = R(q) e3 c - g e3

:func:`_build_functions` gives the MPC's per-interval linearisation (CasADi);
:func:`simulate` integrates the same model in numpy, optionally with a first-order
body-rate lag and a thrust error, as a plant for benchmarks and tests.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from bulletrace.control.mpc.config import NU, NX, MPCConfig
from bulletrace.geometry import GRAVITY


def model_rates(q, c, w) -> tuple[tuple, tuple]:
    """(q̇, v̇) of the model as 4- and 3-tuples, from q (w, x, y, z), c (m/s²) and ω (rad/s body).

    The model's one definition: the arithmetic works on CasADi symbols (the MPC) and on
    floats (:func:`simulate`) alike.
    """
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    q_dot = (0.5 * (-qx * w[0] - qy * w[1] - qz * w[2]),
             0.5 * (qw * w[0] + qy * w[2] - qz * w[1]),
             0.5 * (qw * w[1] - qx * w[2] + qz * w[0]),
             0.5 * (qw * w[2] + qx * w[1] - qy * w[0]))
    v_dot = (2 * (qx * qz + qw * qy) * c,
             2 * (qy * qz - qw * qx) * c,
             (1 - 2 * (qx * qx + qy * qy)) * c - GRAVITY)
    return q_dot, v_dot


def _dynamics(x: ca.SX, u: ca.SX) -> ca.SX:
    """ẋ = f(x, u) of the 10-state model, symbolic."""
    q_dot, v_dot = model_rates(x[3:7], u[0], u[1:4])
    return ca.vertcat(x[7:10], *q_dot, *v_dot)


def _rk4_substep() -> ca.Function:
    """One RK4 substep with its Jacobians: (x, u, h) -> (x+, ∂x+/∂x, ∂x+/∂u)."""
    x, u, h = ca.SX.sym("x", NX), ca.SX.sym("u", NU), ca.SX.sym("h")
    k1 = _dynamics(x, u)
    k2 = _dynamics(x + 0.5 * h * k1, u)
    k3 = _dynamics(x + 0.5 * h * k2, u)
    k4 = _dynamics(x + h * k3, u)
    xn = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("mpc_rk4", [x, u, h],
                       [xn, ca.densify(ca.jacobian(xn, x)), ca.densify(ca.jacobian(xn, u))])


def _build_functions(config: MPCConfig) -> dict[str, ca.Function]:
    """``mpc_lin``: (X̄ (10, N), Ū (4, N)) -> affine models x+ = A x + B u + b.

    Outputs A (10, 10N), B (10, 4N), b (10, N) and F(x̄, ū) (10, N), one block per
    interval. The Jacobians are chained substep by substep, which keeps the C code
    about four times smaller than differentiating the whole interval symbolically.
    """
    sub = _rk4_substep()
    h = config.dt / config.substeps
    x, u = ca.MX.sym("x", NX), ca.MX.sym("u", NU)
    xk, A, B = x, None, None
    for _ in range(config.substeps):
        xk, As, Bs = sub(xk, u, h)
        A, B = (As, Bs) if A is None else (As @ A, As @ B + Bs)
    interval = ca.Function("mpc_interval", [x, u], [A, B, xk - A @ x - B @ u, xk])
    Xb, Ub = ca.MX.sym("Xb", NX, config.steps), ca.MX.sym("Ub", NU, config.steps)
    outs = interval.map(config.steps)(Xb, Ub)
    return {"mpc_lin": ca.Function("mpc_lin", [Xb, Ub], list(outs),
                                   ["Xb", "Ub"], ["A", "B", "b", "F"])}


def _derivative(x: np.ndarray, command: np.ndarray, rate_tau: float, thrust_gain: float) -> np.ndarray:
    """d/dt of the 13-state (p, q, v, ω) under ``command`` = (c, ω_cmd); ω̇ = (ω_cmd - ω) / τ."""
    w = x[10:13]
    q_dot, v_dot = model_rates(x[3:7], thrust_gain * command[0], w)
    w_dot = (command[1:] - w) / rate_tau if rate_tau > 0 else np.zeros(3)
    return np.concatenate([x[7:10], q_dot, v_dot, w_dot])


def simulate(state: np.ndarray, command: np.ndarray, duration: float, dt: float = 0.002,
             rate_tau: float = 0.03, thrust_gain: float = 1.0) -> np.ndarray:
    """Hold ``command`` for ``duration`` s: RK4 steps of ``dt`` s of the model above.

    ``state`` (13,) = (p m world, q wxyz, v m/s world, ω rad/s body), returned advanced;
    ``command`` (4,) = (c m/s², ω_cmd rad/s body). The body rates follow the command with
    a first-order lag of ``rate_tau`` s (0: ω = ω_cmd at once, the MPC's own model); the
    thrust produced is ``thrust_gain`` · c (a model error). q is renormalised every step.
    """
    command = np.asarray(command, dtype=float)
    x = np.array(state, dtype=float)
    if rate_tau <= 0:
        x[10:13] = command[1:]
    for _ in range(int(round(duration / dt))):
        k1 = _derivative(x, command, rate_tau, thrust_gain)
        k2 = _derivative(x + 0.5 * dt * k1, command, rate_tau, thrust_gain)
        k3 = _derivative(x + 0.5 * dt * k2, command, rate_tau, thrust_gain)
        k4 = _derivative(x + dt * k3, command, rate_tau, thrust_gain)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[3:7] /= math.sqrt(float(x[3:7] @ x[3:7]))
    return x
