"""The simplified quadrotor model of the MPC and its RK4 discretisation (CasADi).

State x = (p m world, q wxyz body->world, v m/s world), input u = (c m/s² mass-normalised
collective thrust, ω rad/s body)::

    ṗ = v,   q̇ = ½ q ⊗ (0, ω),   v̇ = R(q) e3 c - g e3

:func:`model_rates` is the model's one definition, on CasADi symbols and on floats alike;
:func:`_build_functions` gives the MPC's per-interval linearisation (CasADi). A numpy
plant of the same model (with a body-rate lag and a thrust error) for benchmarks and
tests is :func:`bulletrace.bench.mpc.simulate_model`.
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from bulletrace.control.mpc.config import NU, NX, MPCConfig
from bulletrace.geometry import GRAVITY


def model_rates(q, c, w) -> tuple[tuple, tuple]:
    """(q̇, v̇) of the model as 4- and 3-tuples, from q (w, x, y, z), c (m/s²) and ω (rad/s body).

    The model's one definition: the arithmetic works on CasADi symbols (the MPC) and on
    floats (:func:`bulletrace.bench.mpc.simulate_model`) alike.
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
    xk = x
    A: Any = None  # the chained Jacobians (CasADi MX) after the first substep
    B: Any = None
    for _ in range(config.substeps):
        xk, As, Bs = sub(xk, u, h)
        A, B = (As, Bs) if A is None else (As @ A, As @ B + Bs)
    # Expanded to scalar operations: its C code is straight-line and skips the Jacobians'
    # structural zeros, ~3× faster than the chained dense products (and ~4× more code).
    interval = ca.Function("mpc_interval", [x, u], [A, B, xk - A @ x - B @ u, xk]).expand()
    Xb, Ub = ca.MX.sym("Xb", NX, config.steps), ca.MX.sym("Ub", NU, config.steps)
    outs = interval.map(config.steps)(Xb, Ub)
    return {"mpc_lin": ca.Function("mpc_lin", [Xb, Ub], list(outs),
                                   ["Xb", "Ub"], ["A", "B", "b", "F"])}
