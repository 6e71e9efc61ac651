"""The MPC's QP without its input bounds, solved by a Riccati recursion (generated C).

In a lap flown as planned no input bound binds, and the box-constrained QP's solution is the
unconstrained minimiser of the same cost. :func:`riccati_function` computes that minimiser in
O(N) blocks (a backward recursion over the interval models and a forward pass) instead of
condensing the Hessian over all N inputs (O(N²) blocks) and handing it to DAQP;
:class:`~bulletrace.control.mpc.qp.CondensedQP` uses it when its inputs lie inside the bounds
and solves the condensed QP otherwise. Model, cost and array layouts as in
:mod:`bulletrace.control.mpc.qp`.

The recursion (value function V_k(x) = xᵀP_k x + 2p_kᵀx + const, P_N = Q_N, p_N = -Q_N x_ref,N)::

    H_uu = R + BᵀPB,  H_ux = BᵀPA,  h_u = -R u_ref + Bᵀ(Pb + p)
    K = -H_uu⁻¹ H_ux,  k = -H_uu⁻¹ h_u,  u_k = K x_k + k
    P_k = Q + AᵀPA + H_uxᵀK,  p_k = -Q x_ref,k + Aᵀ(Pb + p) + H_uxᵀk

with P, p those of step k+1. Each step is a scalar (SX) function: CasADi's code for it is
straight-line arithmetic, several times faster than its generic dense matrix products.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from bulletrace.control.mpc.config import NU, NX, MPCConfig


def _backward_step(q: np.ndarray, r: np.ndarray) -> tuple[ca.Function, ca.Function]:
    """(P, p, A, B, b, x_ref, u_ref) of step k+1 -> (P_k, p_k, K_k, k_k), and the same inputs
    -> (K_k, k_k) alone (step 0: its P_0, p_0 are never used).
    """
    P, p = ca.SX.sym("P", NX, NX), ca.SX.sym("p", NX)
    A, B, b = ca.SX.sym("A", NX, NX), ca.SX.sym("B", NX, NU), ca.SX.sym("b", NX)
    xr, ur = ca.SX.sym("xr", NX), ca.SX.sym("ur", NU)
    Q, R = ca.diag(ca.DM(q)), ca.diag(ca.DM(r))
    PA, PB, w = P @ A, P @ B, P @ b + p
    h_uu = R + B.T @ PB
    h_ux = B.T @ PA
    h_u = -R @ ur + B.T @ w
    gains = -ca.solve(h_uu, ca.horzcat(h_ux, h_u))  # H_uu is 4×4 and positive definite (R > 0)
    K, k = gains[:, :NX], gains[:, NX]
    P_new = Q + A.T @ PA + h_ux.T @ K
    P_new = 0.5 * (P_new + P_new.T)  # keep P exactly symmetric against rounding
    p_new = -Q @ xr + A.T @ w + h_ux.T @ k
    inputs = [P, p, A, B, b, xr, ur]
    return (ca.Function("mpc_riccati_step", inputs, [P_new, p_new, K, k]),
            ca.Function("mpc_riccati_gains", inputs, [K, k]))


def _forward_step() -> ca.Function:
    """(x_k, K_k, k_k, A, B, b) -> (u_k, x_{k+1})."""
    x, K, k = ca.SX.sym("x", NX), ca.SX.sym("K", NU, NX), ca.SX.sym("k", NU)
    A, B, b = ca.SX.sym("A", NX, NX), ca.SX.sym("B", NX, NU), ca.SX.sym("b", NX)
    u = K @ x + k
    return ca.Function("mpc_riccati_forward", [x, K, k, A, B, b], [u, A @ x + B @ u + b])


def riccati_function(config: MPCConfig) -> dict[str, ca.Function]:
    """``mpc_riccati``: (A (10, 10N), B (10, 4N), b (10, N), x0 (10,), Xr (10, N+1), Ur (4, N))
    -> U (4, N), X (10, N+1): the minimiser of the MPC's cost over the affine interval models
    from x0, the input bounds ignored (inputs as :func:`~bulletrace.control.mpc.qp.condensing_functions`'s).
    """
    N = config.steps
    q = np.asarray(config.q_diag, dtype=float)
    qn = config.terminal_scale * q
    back, gains_only = _backward_step(q, np.asarray(config.r_diag, dtype=float))
    fwd = _forward_step()
    A, B = ca.MX.sym("A", NX, NX * N), ca.MX.sym("B", NX, NU * N)
    b, x0 = ca.MX.sym("b", NX, N), ca.MX.sym("x0", NX)
    Xr, Ur = ca.MX.sym("Xr", NX, N + 1), ca.MX.sym("Ur", NU, N)
    blocks = [(A[:, k * NX:(k + 1) * NX], B[:, k * NU:(k + 1) * NU], b[:, k]) for k in range(N)]
    P: ca.MX = ca.MX(ca.DM(np.diag(qn)))
    p: ca.MX = -ca.mtimes(ca.MX(ca.DM(np.diag(qn))), Xr[:, N])
    gains: list[tuple[ca.MX, ca.MX]] = []  # K_k, k_k from k = N-1 down to 0
    for k in range(N - 1, 0, -1):
        Ak, Bk, bk = blocks[k]
        P, p, K, kk = back(P, p, Ak, Bk, bk, Xr[:, k], Ur[:, k])
        gains.append((K, kk))
    K0, k0 = gains_only(P, p, *blocks[0], Xr[:, 0], Ur[:, 0])
    gains.append((K0, k0))
    gains.reverse()
    x, X, U = x0, [x0], []
    for k, (Ak, Bk, bk) in enumerate(blocks):
        u, x = fwd(x, gains[k][0], gains[k][1], Ak, Bk, bk)
        U.append(u)
        X.append(x)
    return {"mpc_riccati": ca.Function("mpc_riccati", [A, B, b, x0, Xr, Ur],
                                       [ca.horzcat(*U), ca.horzcat(*X)],
                                       ["A", "B", "b", "x0", "Xr", "Ur"], ["U", "X"])}
