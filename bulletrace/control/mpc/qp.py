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


class CondensedQP:
    """Eliminate the states (X = Γ U + x_free) and solve the box-constrained QP in U with DAQP."""

    def __init__(self, config: MPCConfig):
        N, n = config.steps, config.steps * NU
        self.N = N
        self._q = np.asarray(config.q_diag, dtype=float)
        self._qn = config.terminal_scale * self._q
        self._r = np.tile(np.asarray(config.r_diag, dtype=float), N)
        u_min, u_max = config.u_min, config.u_max
        qp = ca.conic("mpc_qp", "daqp", {"h": ca.Sparsity.dense(n, n)},
                      dict(error_on_fail=False, daqp=dict(iter_limit=config.qp_max_iter)))
        self._H, self._g, self._u = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        self._G = np.zeros((N + 1, NX, n + 1))
        self._rows = np.zeros((N, NU, n + 1))
        # H is symmetric, so its C order equals CasADi's column-major order.
        self._qp = _Buffered(qp, {"h": self._H, "g": self._g, "lbx": np.tile(u_min, N),
                                  "ubx": np.tile(u_max, N), "x0": np.zeros(n),
                                  "lam_x0": np.zeros(n)},
                             {"x": self._u, "cost": np.zeros(1), "lam_x": np.zeros(n)})

    def stats(self) -> dict:
        """Solver statistics (iterations, failures) since construction."""
        return self._qp.fb.stats()

    def solve(self, x0, Xg, Ug, Xr, Ur, At, Bt, b) -> tuple[np.ndarray, np.ndarray, int]:
        """One SQP step's QP about the guess (Xg, Ug): the new (X, U) and the solver's iteration count."""
        N, n = self.N, self.N * NU
        # G[k] = [Γ_k | x_free,k]: state k as an affine function of U (last column: offset).
        G = self._G
        G.fill(0.0)
        G[0, :, n] = x0
        for k in range(N):
            np.matmul(At[k].T, G[k], out=G[k + 1])
            G[k + 1, :, k * NU:(k + 1) * NU] = Bt[k].T
            G[k + 1, :, n] += b[k]
        # Backward sweep W_m = Q_m (G_m - [0 | x_ref,m]) + A_mᵀ W_{m+1}: the row block
        # B_{m-1}ᵀ W_m of [Γᵀ Q̄ Γ | Γᵀ Q̄ (x_free - x_ref)] belongs to input m-1.
        D = G.copy()
        D[:, :, n] -= Xr
        rows = self._rows
        W = self._qn[:, None] * D[N]
        np.matmul(Bt[N - 1], W, out=rows[N - 1])
        for m in range(N - 1, 0, -1):
            W = self._q[:, None] * D[m] + At[m] @ W
            np.matmul(Bt[m - 1], W, out=rows[m - 1])
        M = rows.reshape(n, n + 1)
        np.add(M[:, :n], M[:, :n].T, out=self._H)  # 2 Γᵀ Q̄ Γ, exactly symmetric
        self._H[np.diag_indices(n)] += 2 * self._r
        np.multiply(2.0, M[:, n] - self._r * Ur.ravel(), out=self._g)
        ret = self._qp()
        u = self._u.copy()
        X = G[:, :, :n] @ u + G[:, :, n]
        return X, u.reshape(N, NU), ret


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
