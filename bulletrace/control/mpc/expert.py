"""The MPC expert: real-time-iteration SQP tracking a reference (see :mod:`bulletrace.control.mpc`)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from bulletrace.control.mpc.codegen import _Buffered, _compile
from bulletrace.control.mpc.config import NU, NX, MPCConfig, MPCResult
from bulletrace.control.mpc.model import _build_functions
from bulletrace.control.mpc.qp import CondensedQP, SparseQP, condensing_functions
from bulletrace.control.mpc.reference_grid import ReferenceGrid
from bulletrace.control.mpc.riccati import riccati_function
from bulletrace.geometry import GRAVITY, sign_continuous_quats
from bulletrace.types import Reference


@dataclass
class _Plan:
    t: float
    X: np.ndarray  # (N+1, 10)
    U: np.ndarray  # (N, 4)


class MPCExpert:
    """MPC expert tracking a reference with the simplified quadrotor model.

    Call ``expert(t, state, reference)`` (or :meth:`solve`) at ``config.rate_hz`` with
    the reference time ``t`` (s), the true state (13,) = (p m world, q wxyz, v m/s
    world, ω rad/s body; ω is not used) and a reference whose ``sample(times)`` accepts
    times up to ``max(t, t_end) + horizon_s`` and returns the same samples for the same times
    (solves at a steady rate read it from one table sampled ahead, :class:`ReferenceGrid`).
    Failures never raise: the previous plan's input scheduled for ``t`` is returned (hover
    thrust before any plan exists) and counted.
    Not thread-safe; use one expert per worker.
    """

    def __init__(self, config: MPCConfig | None = None):
        self.config = config or MPCConfig()
        self.config.validate()
        cfg, N = self.config, self.config.steps
        fns = _build_functions(cfg)
        if cfg.solver == "daqp":
            fns.update(condensing_functions(cfg))
            fns.update(riccati_function(cfg))
        compiled = _compile(fns, cfg) if cfg.codegen else None
        self.compiled = compiled is not None
        self._u_min, self._u_max = cfg.u_min, cfg.u_max
        self._grid = ReferenceGrid(N, 0.5 * cfg.dt)

        # Linearisation buffers. CasADi is column-major: the (10, N) input X̄ is the
        # C-ordered (N, 10) array, and output A (10, 10N) arrives as A_kᵀ blocks.
        self._xb, self._ub = np.zeros((N, NX)), np.zeros((N, NU))
        self._At, self._Bt = np.zeros((N, NX, NX)), np.zeros((N, NU, NX))
        self._b, self._F = np.zeros((N, NX)), np.zeros((N, NX))
        self._lin = _Buffered((compiled or fns)["mpc_lin"], {"Xb": self._xb, "Ub": self._ub},
                              {"A": self._At, "B": self._Bt, "b": self._b, "F": self._F})
        self._qp = (SparseQP(cfg) if cfg.solver == "hpipm" else
                    CondensedQP(cfg, {k: (compiled or fns)[k] for k in ("mpc_condense", "mpc_expand", "mpc_riccati")}))
        self.reset()

    def reset(self) -> None:
        """Forget the previous plan (the next call starts cold) and zero the failure count."""
        self._plan: _Plan | None = None
        self._grid.reset()
        self.failures = 0
        self.last_result: MPCResult | None = None

    def __call__(self, t: float, state: np.ndarray, reference: Reference) -> MPCResult:
        """Solve for the state (13,) at reference time ``t`` (s) along ``reference``: the :class:`MPCResult`."""
        return self.solve(t, state, reference)

    # --- the rollout Policy interface (bulletrace.types.Policy) -------------------------
    @property
    def rate_hz(self) -> float:
        """Hz: how often the rollout asks the expert for a command (its config's rate)."""
        return self.config.rate_hz

    def act(self, obs) -> np.ndarray:
        """Command (c, ω) for a :class:`bulletrace.types.Observation` (needs ``obs.reference``)."""
        self.last_result = self.solve(obs.t, obs.state, obs.reference)
        return self.last_result.command

    @property
    def last_success(self) -> bool:
        """Whether the latest :meth:`act` solved (False: it returned the fallback command)."""
        last = getattr(self, "last_result", None)
        return bool(last is not None and last.success)

    # CasADi buffers do not pickle: ship the config and plan, rebuild on arrival.
    def __getstate__(self) -> dict[str, Any]:
        return {"config": self.config, "plan": self._plan, "failures": self.failures}

    def __setstate__(self, state: dict[str, Any]) -> None:
        MPCExpert.__init__(self, state["config"])
        self._plan, self.failures = state["plan"], state["failures"]

    # -- pieces ------------------------------------------------------------------

    def _sample_reference(self, t: float, reference: Reference, q_now: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Xr (N+1, 10) at the nodes and Ur (N, 4) at the interval midpoints (see :class:`ReferenceGrid`)."""
        Xr, Ur = self._grid.window(t, reference)
        Xr = Xr.copy()
        Xr[:, 3:7] = sign_continuous_quats(Xr[:, 3:7], q_now)
        return Xr, Ur.copy()

    def _shifted(self, t: float, Xr: np.ndarray | None, Ur: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray] | None:
        """The previous plan resampled on the grid t + k·dt; the reference past its end."""
        plan, N, dt = self._plan, self.config.steps, self.config.dt
        if plan is None:
            return None
        sigma = (t - plan.t) / dt
        if not (0.0 <= sigma < N):
            return None
        k = np.arange(N + 1) + sigma
        i0 = np.minimum(np.floor(k).astype(int), N - 1)
        fr = (k - i0)[:, None]
        X = (1 - fr) * plan.X[i0] + fr * plan.X[i0 + 1]
        beyond = k > N + 1e-9
        X[beyond] = Xr[beyond] if Xr is not None else plan.X[-1]
        X[:, 3:7] /= np.linalg.norm(X[:, 3:7], axis=1, keepdims=True)
        # The input over [k+σ, k+σ+1) mixes the two old intervals it overlaps.
        tail = Ur if Ur is not None else np.repeat(plan.U[-1:], N, axis=0)
        U_ext = np.vstack([plan.U, tail[-1:]])
        ku = np.arange(N) + sigma
        j0 = np.floor(ku).astype(int)
        fu = (ku - j0)[:, None]
        U = (1 - fu) * U_ext[np.minimum(j0, N)] + fu * U_ext[np.minimum(j0 + 1, N)]
        U[j0 >= N] = tail[j0 >= N]
        return X, U

    def _linearise(self, x0: np.ndarray, Xg: np.ndarray, Ug: np.ndarray) -> int:
        """Fill A_kᵀ, B_kᵀ, b_k of x+ = A x + B u + b about the guess; CasADi's status."""
        self._xb[:] = Xg[:-1]
        self._xb[0] = x0
        self._ub[:] = Ug
        return self._lin()

    def _qp_step(self, x0: np.ndarray, Xg: np.ndarray, Ug: np.ndarray, Xr: np.ndarray,
                 Ur: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool, str, int]:
        """One Gauss-Newton SQP step: (X, U, ok, status, QP iterations)."""
        if self._linearise(x0, Xg, Ug) != 0:
            return Xg, Ug, False, "linearisation_failed", 0
        X, U, ret = self._qp.solve(x0, Xg, Ug, Xr, Ur, self._At, self._Bt, self._b)
        st = self._qp.stats()
        iters = max(int(st.get("iter_count", 0)), 0)
        status = f"{self.config.solver}:{st.get('return_status')}"
        ok = (ret == 0 and bool(st.get("success", False)) and bool(np.isfinite(U).all())
              and bool(np.isfinite(X).all()))
        return X, U, ok, status, iters

    def _fallback(self, t: float, x0: np.ndarray, status: str, t_start: float,
                  Xr: np.ndarray | None, Ur: np.ndarray | None) -> MPCResult:
        self.failures += 1
        N, plan = self.config.steps, self._plan
        if plan is not None:
            j = int(np.clip(math.floor((t - plan.t) / self.config.dt + 1e-9), 0, N - 1))
            command = plan.U[j].copy()
            X, U = self._shifted(t, Xr, Ur) or (plan.X.copy(), plan.U.copy())
        else:
            command = np.array([GRAVITY, 0.0, 0.0, 0.0])
            U = np.repeat(command[None], N, axis=0)
            X = np.repeat(np.nan_to_num(x0)[None], N + 1, axis=0)
        return MPCResult(command=np.clip(command, self._u_min, self._u_max),
                         predicted_states=X, inputs=U,
                         solve_time_s=time.perf_counter() - t_start, success=False,
                         status=status, failures=self.failures)

    # -- main entry ----------------------------------------------------------------

    def solve(self, t: float, state: np.ndarray, reference: Reference) -> MPCResult:
        """Plan from ``state`` (13,) at reference time ``t`` (s); see :class:`MPCResult`."""
        t_start = time.perf_counter()
        cfg = self.config
        x0 = np.asarray(state, dtype=float).ravel()[:NX].copy()
        if x0.shape != (NX,) or not np.isfinite(x0).all() or np.linalg.norm(x0[3:7]) < 1e-6:
            return self._fallback(t, x0 if x0.shape == (NX,) else np.zeros(NX),
                                  "invalid_state", t_start, None, None)
        x0[3:7] /= np.linalg.norm(x0[3:7])
        Xr, Ur = self._sample_reference(t, reference, x0[3:7])
        if not (np.isfinite(Xr).all() and np.isfinite(Ur).all()):
            return self._fallback(t, x0, "invalid_reference", t_start, None, None)

        guess = self._shifted(t, Xr, Ur)
        if guess is None:
            Xg, Ug, n_iter = Xr.copy(), Ur.copy(), cfg.init_iterations
        else:
            (Xg, Ug), n_iter = guess, cfg.sqp_iterations
            if float(Xg[0, 3:7] @ x0[3:7]) < 0:  # the estimate switched quaternion sign
                Xg[:, 3:7] *= -1
        Ug = np.clip(Ug, self._u_min, self._u_max)
        Xg[0] = x0

        qp_iters, done, status = 0, 0, ""
        try:
            with np.errstate(all="ignore"):  # overflow surfaces as a non-finite plan: checked
                for _ in range(n_iter):
                    X, U, ok, status, it = self._qp_step(x0, Xg, Ug, Xr, Ur)
                    qp_iters += it
                    done += 1
                    if not ok:
                        return self._fallback(t, x0, status, t_start, Xr, Ur)
                    status = "ok"
                    step = float(np.max(np.abs(U - Ug)))
                    Xg, Ug = X, U
                    if step < cfg.sqp_tol:
                        break
        except RuntimeError as e:  # CasADi raises on ill-posed data
            return self._fallback(t, x0, f"error: {e}"[:200], t_start, Xr, Ur)

        Ug = np.clip(Ug, self._u_min, self._u_max)
        self._plan = _Plan(t=float(t), X=Xg, U=Ug)
        return MPCResult(command=Ug[0].copy(), predicted_states=Xg.copy(), inputs=Ug.copy(),
                         solve_time_s=time.perf_counter() - t_start, success=True,
                         status=status, failures=self.failures, sqp_iterations=done,
                         qp_iterations=qp_iters)
