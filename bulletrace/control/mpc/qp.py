"""The MPC's QP back ends, one Gauss-Newton step each: condensed (DAQP) and sparse (HPIPM).

Both take the affine interval models x_{k+1} = A_k x_k + B_k u_k + b_k as the arrays
``At`` (N, 10, 10) = A_kᵀ, ``Bt`` (N, 4, 10) = B_kᵀ and ``b`` (N, 10), the current
state ``x0`` (10,), the guess ``Xg`` (N+1, 10), ``Ug`` (N, 4) and the reference ``Xr``
(N+1, 10), ``Ur`` (N, 4), and return the new plan (X, U) and CasADi's return code;
:meth:`stats` is the QP solver's report of that solve. Cost and bounds: see
:class:`bulletrace.control.mpc.MPCConfig`.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from bulletrace.control.mpc.codegen import _Buffered
from bulletrace.control.mpc.config import NU, NX, MPCConfig
from bulletrace.control.mpc.riccati import riccati_function


def condensing_functions(config: MPCConfig) -> dict[str, ca.Function]:
    """CasADi functions of the condensed QP, for C code generation beside the model's.

    ``mpc_condense``: (A (10, 10N), B (10, 4N), b (10, N), x0 (10,), Xr (10, N+1), Ur (4, N))
    -> the QP's Hessian H (4N, 4N) and gradient g (4N,) in U, with the states eliminated
    (X = Γ U + x_free); ``mpc_expand``: (A, B, b, x0, U (4, N)) -> X (10, N+1), the states
    the affine models give for U. State k depends on the inputs before k only; the
    generated code skips the zero blocks.
    """
    N, n = config.steps, config.steps * NU
    q = ca.DM(np.asarray(config.q_diag, dtype=float))
    qn = config.terminal_scale * q
    r = ca.DM(np.tile(np.asarray(config.r_diag, dtype=float), N))
    A, B = ca.MX.sym("A", NX, NX * N), ca.MX.sym("B", NX, NU * N)
    b, x0 = ca.MX.sym("b", NX, N), ca.MX.sym("x0", NX)
    Xr, Ur = ca.MX.sym("Xr", NX, N + 1), ca.MX.sym("Ur", NU, N)
    blocks = [(A[:, k * NX:(k + 1) * NX], B[:, k * NU:(k + 1) * NU]) for k in range(N)]
    Q = [ca.diag(q)] * N + [ca.diag(qn)]
    # H_ij (i ≥ j) = B_iᵀ P_{i+1} Γ_{i+1,j}, with P_m = Q_m + A_mᵀ P_{m+1} A_m (P_N = Q_N) and
    # Γ_{k,j} = ∂x_k/∂u_j; the gradient's B_iᵀ w_{i+1}, w_m = Q_m e_m + A_mᵀ w_{m+1}, where e is
    # the free response's deviation from the reference. About half the work of condensing Γ.
    P: dict[int, Any] = {N: Q[N]}
    for m in range(N - 1, 0, -1):
        Am = blocks[m][0]
        P[m] = Q[m] + ca.mtimes(Am.T, ca.mtimes(P[m + 1], Am))
    xf = [x0]
    for k, (Ak, _) in enumerate(blocks):
        xf.append(ca.mtimes(Ak, xf[k]) + b[:, k])
    w = ca.mtimes(Q[N], xf[N] - Xr[:, N])
    grad = [ca.mtimes(blocks[N - 1][1].T, w)]
    for m in range(N - 1, 0, -1):
        w = ca.mtimes(Q[m], xf[m] - Xr[:, m]) + ca.mtimes(blocks[m][0].T, w)
        grad.append(ca.mtimes(blocks[m - 1][1].T, w))
    rows, gamma = [], blocks[0][1]  # gamma: [Γ_{i+1,0} … Γ_{i+1,i}] (10, 4(i+1))
    for i in range(N):
        if i:
            gamma = ca.horzcat(ca.mtimes(blocks[i][0], gamma), blocks[i][1])
        bp = ca.mtimes(blocks[i][1].T, P[i + 1])
        diag = ca.mtimes(bp, blocks[i][1])
        rows.append(ca.horzcat(ca.mtimes(bp, gamma[:, :i * NU]), 0.5 * diag,
                               ca.MX(NU, n - (i + 1) * NU)))
    L = ca.vertcat(*rows)  # Γᵀ Q̄ Γ's lower triangle, half its diagonal blocks
    H = ca.densify(2 * (L + L.T) + 2 * ca.diag(r))  # exactly symmetric
    g = ca.densify(2 * (ca.vertcat(*reversed(grad)) - r * ca.vec(Ur)))
    condense = ca.Function("mpc_condense", [A, B, b, x0, Xr, Ur], [H, g],
                           ["A", "B", "b", "x0", "Xr", "Ur"], ["H", "g"])
    U = ca.MX.sym("U", NU, N)
    X = [x0]
    for k, (Ak, Bk) in enumerate(blocks):
        X.append(ca.mtimes(Ak, X[k]) + ca.mtimes(Bk, U[:, k]) + b[:, k])
    expand = ca.Function("mpc_expand", [A, B, b, x0, U], [ca.horzcat(*X)],
                         ["A", "B", "b", "x0", "U"], ["X"])
    return {"mpc_condense": condense, "mpc_expand": expand}


class CondensedQP:
    """Eliminate the states (X = Γ U + x_free) and solve the box-constrained QP in U with DAQP.

    First the cost's minimiser without the bounds (:mod:`~bulletrace.control.mpc.riccati`): when
    it lies inside them it is the QP's solution and DAQP is not needed (``unbounded_first``,
    on by default; :meth:`stats` then reports ``return_status`` "riccati", 0 iterations).
    ``fns``: :func:`condensing_functions` and :func:`~bulletrace.control.mpc.riccati.riccati_function`
    (compiled, or CasADi's interpreted ones; without ``mpc_riccati``, DAQP solves every QP).
    """

    def __init__(self, config: MPCConfig, fns: dict[str, ca.Function] | None = None,
                 unbounded_first: bool = True):
        N, n = config.steps, config.steps * NU
        self.N = N
        fns = fns or {**condensing_functions(config), **riccati_function(config)}
        u_min, u_max = config.u_min, config.u_max
        qp = ca.conic("mpc_qp", "daqp", {"h": ca.Sparsity.dense(n, n)},
                      dict(error_on_fail=False, daqp=dict(iter_limit=config.qp_max_iter)))
        self._H, self._g, self._u = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        self._At, self._Bt, self._b = np.zeros((N, NX, NX)), np.zeros((N, NU, NX)), np.zeros((N, NX))
        self._x0, self._Xr, self._Ur = np.zeros(NX), np.zeros((N + 1, NX)), np.zeros((N, NU))
        self._X = np.zeros((N + 1, NX))
        # CasADi is column-major: (N, 10, 10) A_kᵀ blocks are the (10, 10N) [A_0 … A_{N-1}],
        # an (N+1, 10) C array the (10, N+1) matrix of columns; H is symmetric.
        model = {"A": self._At, "B": self._Bt, "b": self._b, "x0": self._x0}
        self._condense = _Buffered(fns["mpc_condense"], {**model, "Xr": self._Xr, "Ur": self._Ur},
                                   {"H": self._H, "g": self._g})
        self._expand = _Buffered(fns["mpc_expand"], {**model, "U": self._u}, {"X": self._X})
        self._qp = _Buffered(qp, {"h": self._H, "g": self._g, "lbx": np.tile(u_min, N),
                                  "ubx": np.tile(u_max, N), "x0": np.zeros(n),
                                  "lam_x0": np.zeros(n)},
                             {"x": self._u, "cost": np.zeros(1), "lam_x": np.zeros(n)})
        self._lo, self._hi = np.tile(u_min, (N, 1)), np.tile(u_max, (N, 1))
        self._U_lq, self._X_lq = np.zeros((N, NU)), np.zeros((N + 1, NX))
        riccati = fns.get("mpc_riccati") if unbounded_first else None  # without it: DAQP every time
        self._riccati = (_Buffered(riccati, {**model, "Xr": self._Xr, "Ur": self._Ur},
                                   {"U": self._U_lq, "X": self._X_lq}) if riccati is not None else None)
        self._unbounded = False  # whether the latest solve took the Riccati solution

    def stats(self) -> dict:
        """The latest solve's statistics: DAQP's (iterations, failures since construction), or the
        Riccati solution's when no bound binds.
        """
        if self._unbounded:
            return {"iter_count": 0, "return_status": "riccati", "success": True}
        return self._qp.fb.stats()

    def solve(self, x0, Xg, Ug, Xr, Ur, At, Bt, b) -> tuple[np.ndarray, np.ndarray, int]:
        """One SQP step's QP about the guess (Xg, Ug): the new (X, U) and the solver's return code."""
        self._At[:], self._Bt[:], self._b[:] = At, Bt, b
        self._x0[:], self._Xr[:], self._Ur[:] = x0, Xr, Ur
        self._unbounded = False
        if self._riccati is not None and self._riccati() == 0:
            U = self._U_lq
            # Inside the bounds (NaN fails both tests): the box-constrained QP's solution.
            if bool((U >= self._lo).all() and (U <= self._hi).all() and np.isfinite(self._X_lq).all()):
                self._unbounded = True
                return self._X_lq.copy(), U.copy(), 0
        if self._condense() != 0:
            return Xg, Ug, 1
        ret = self._qp()
        self._expand()
        return self._X.copy(), self._u.reshape(self.N, NU).copy(), ret


class SparseQP:
    """The sparse OCP (structure N, nx, nu, ng) solved by HPIPM; z = (x0, u0, x1, u1, ..., xN)."""

    def __init__(self, config: MPCConfig):
        N = config.steps
        self.N = N
        q = np.asarray(config.q_diag, dtype=float)
        qn = config.terminal_scale * q
        u_min, u_max = config.u_min, config.u_max
        # Constraint rows [A_k B_k -I] per interval.
        nz, nc = N * (NX + NU) + NX, N * NX
        n_a, n_b = N * NX * NX, N * NX * NU
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        src: list[np.ndarray] = []
        for k in range(N):
            r0, c0 = k * NX, k * (NX + NU)
            i, j = (a.ravel() for a in np.meshgrid(np.arange(NX), np.arange(NX), indexing="ij"))
            rows.append(r0 + i)
            cols.append(c0 + j)
            src.append(k * NX * NX + j * NX + i)  # A_k[i, j] = At[k, j, i]
            i, j = (a.ravel() for a in np.meshgrid(np.arange(NX), np.arange(NU), indexing="ij"))
            rows.append(r0 + i)
            cols.append(c0 + NX + j)
            src.append(n_a + k * NX * NU + j * NX + i)
            rows.append(r0 + np.arange(NX))
            cols.append(c0 + NX + NU + np.arange(NX))
            src.append(np.full(NX, n_a + n_b))  # the -1 of -I
        rows_a, cols_a, src_a = (np.concatenate(x) for x in (rows, cols, src))
        order = np.lexsort((rows_a, cols_a))  # CasADi stores nonzeros column by column
        a_sp = ca.Sparsity.triplet(nc, nz, rows_a[order].tolist(), cols_a[order].tolist())
        self._a_src = src_a[order]
        self._a_pool = np.zeros(n_a + n_b + 1)
        self._a_pool[-1] = -1.0
        self._w = np.concatenate([np.tile(np.concatenate([q, config.r_diag]), N), qn])
        opts: dict[str, Any] = dict(error_on_fail=False, N=N, nx=[NX] * (N + 1), nu=[NU] * N + [0],
                                    ng=[0] * (N + 1), inf=1e4,  # the interface bounds every state; ±1e4 never binds
                                    hpipm=dict(mode="speed", iter_max=config.qp_max_iter))
        qp = ca.conic("mpc_qp", "hpipm", {"h": ca.Sparsity.diag(nz), "a": a_sp}, opts)
        inf = np.full(NX, np.inf)
        self._lbz = np.concatenate([np.tile(np.concatenate([-inf, u_min]), N), -inf])
        self._ubz = np.concatenate([np.tile(np.concatenate([inf, u_max]), N), inf])
        self._a, self._lba, self._gz, self._z0, self._z = (
            np.zeros(len(src_a)), np.zeros(nc), np.zeros(nz), np.zeros(nz), np.zeros(nz))
        self._qp = _Buffered(qp, {"h": 2 * self._w, "a": self._a, "g": self._gz,
                                  "lba": self._lba, "uba": self._lba, "lbx": self._lbz,
                                  "ubx": self._ubz, "x0": self._z0, "lam_x0": np.zeros(nz),
                                  "lam_a0": np.zeros(nc)},
                             # HPIPM writes every output: bind them all
                             {"x": self._z, "cost": np.zeros(1), "lam_a": np.zeros(nc),
                              "lam_x": np.zeros(nz)}, fresh=True)

    def stats(self) -> dict:
        """Solver statistics (iterations, failures) since construction."""
        return self._qp.fb.stats()

    def solve(self, x0, Xg, Ug, Xr, Ur, At, Bt, b) -> tuple[np.ndarray, np.ndarray, int]:
        """One SQP step's QP about the guess (Xg, Ug): the new (X, U) and the solver's iteration count."""
        N = self.N
        na = N * NX * NX
        self._a_pool[:na] = At.ravel()
        self._a_pool[na:-1] = Bt.ravel()
        np.take(self._a_pool, self._a_src, out=self._a)
        np.negative(b.ravel(), out=self._lba)
        zr = np.concatenate([np.hstack([Xr[:N], Ur]).ravel(), Xr[N]])
        np.multiply(-2 * self._w, zr, out=self._gz)
        self._lbz[:NX] = self._ubz[:NX] = x0
        self._z0[:] = np.concatenate([np.hstack([Xg[:N], Ug]).ravel(), Xg[N]])
        ret = self._qp()
        Z = np.concatenate([self._z, np.zeros(NU)]).reshape(N + 1, NX + NU)
        return Z[:, :NX].copy(), Z[:N, NX:].copy(), ret
