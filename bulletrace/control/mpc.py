"""MPC expert: real-time-iteration SQP on the simplified quadrotor model (Mueller 2013).

Model (world frame z up, body z along thrust)::

    ṗ = v,   q̇ = ½ q ⊗ (0, ω),   v̇ = R(q) e3 c + g,   g = (0, 0, -9.81) m/s²

state x = (p [m, world], q [wxyz, body->world], v [m/s, world]) ∈ R¹⁰ and input
u = (c [m/s², mass-normalised collective thrust], ω [rad/s, body]) ∈ R⁴. Body rates are
an input, not a state: the low-level rate controller is assumed to track them. The
dynamics are discretised with RK4 (``substeps`` per shooting interval).

Optimal control problem over ``steps`` intervals of dt = ``horizon_s / steps`` seconds::

    min  Σ_k (x_k - x_ref,k)ᵀ Q (x_k - x_ref,k) + (u_k - u_ref,k)ᵀ R (u_k - u_ref,k)
         + (x_N - x_ref,N)ᵀ Q_N (x_N - x_ref,N)
    s.t. x_0 = x̂,  x_{k+1} = F(x_k, u_k),  c_min ≤ c ≤ c_max,  |ω_i| ≤ ω_max

Choices (see :class:`MPCConfig` for the numbers):

* **Input reference.** ``u_ref`` is the reference's own feed-forward (c_ref, ω_ref),
  sampled at the middle of each interval, not hover (g, 0): penalising the distance to
  hover makes the controller lag on aggressive laps (18 m/s² lateral needs c ≈ 20
  m/s²). The R diagonal therefore weighs (c - c_ref, ω - ω_ref).
* **Quaternion error.** The cost uses the plain difference q - q_ref, which is linear,
  so the Gauss-Newton Hessian is constant. The sign ambiguity is removed before every
  solve: the sampled reference quaternions are made sign-continuous along the horizon
  and then flipped as a whole into the hemisphere of the current estimate.
* **Solver.** One Gauss-Newton SQP iteration per call (real-time iteration),
  linearised around the previous solution shifted by the elapsed time. The QP is by
  default condensed onto the inputs (80 variables, box bounds only) and solved by the
  dual active-set solver DAQP; ``solver="hpipm"`` instead solves the sparse OCP with
  HPIPM (structure N, nx, nu, ng), which is slower here. The first call after
  :meth:`MPCExpert.reset` iterates up to ``init_iterations`` times from the reference.
* **Code generation.** The per-interval linearisation (RK4 and its Jacobians) is
  generated as C by CasADi and compiled once with the system C compiler (``$CC``, gcc,
  cc or clang) into ``<dir>/<hash of the C source and flags>/bulletrace_mpc.so``, where
  ``<dir>`` is ``MPCConfig.cache_dir`` if set, else ``$BULLETRACE_CACHE/mpc``, else
  ``~/.cache/bulletrace/mpc`` (compilation takes about a second). Without a compiler, or if compiling fails, the
  same CasADi function runs interpreted, with a warning. All calls into CasADi go
  through preallocated :class:`casadi.FunctionBuffer` arrays: converting numpy arrays
  to CasADi matrices costs ~60 ns per element, more than the solve itself.
"""

from __future__ import annotations

import hashlib
import math
import os
import shutil
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Protocol

import casadi as ca
import numpy as np

from bulletrace.config import ConfigError
from bulletrace.geometry import GRAVITY

NX = 10  # (p, q, v)
NU = 4  # (c, ωx, ωy, ωz)


@dataclass
class MPCConfig:
    """Weights, limits and solver settings of the MPC expert.

    Weights: ``q_diag`` on (p [m], q [-], v [m/s]) and ``r_diag`` on (c - c_ref [m/s²],
    ω - ω_ref [rad/s]); the terminal weight is ``terminal_scale`` · Q. Q is the
    authors' diag(200, 200, 500, 50, 50, 50, 50, 10, 10, 10). R is diag(1, 1, 1, 1)
    rather than their diag(1, 1, 0.01, 1): with a 60 ms body-rate lag and a 5 % thrust
    error in the plant, the nearly free pitch rate made the 20 Hz pitch-rate commands
    chatter by ~2 rad/s from one call to the next on a 10 m/s circle, for no better
    tracking (6 cm either way); R = I keeps them smooth (< 0.1 rad/s). R = 0.1·I (their
    other copy) tracks about twice as tightly but chatters more under model mismatch.

    Limits: collective thrust in [``thrust_min``, ``thrust_max``] m/s², every body rate
    within ±``body_rate_max`` rad/s.

    Solver: ``solver`` "daqp" (condensed, default) or "hpipm" (sparse OCP);
    ``sqp_iterations`` Gauss-Newton iterations per call (1 = real-time iteration) and
    ``init_iterations`` on the first call after a reset, stopping early once the largest
    input change is below ``sqp_tol``; ``qp_max_iter`` caps the QP solver's iterations.
    ``codegen`` compiles the model functions with ``cc_flags`` (cached, see module doc).
    ``rate_hz`` is the rate the caller is expected to solve at; the warm start shifts
    by the actual elapsed time, so other rates work too.
    """

    horizon_s: float = 2.0
    steps: int = 20
    substeps: int = 4
    rate_hz: float = 20.0
    q_diag: tuple[float, ...] = (200.0, 200.0, 500.0, 50.0, 50.0, 50.0, 50.0, 10.0, 10.0, 10.0)
    r_diag: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    terminal_scale: float = 1.0
    thrust_min: float = 0.5
    thrust_max: float = 21.7
    body_rate_max: float = 6.0
    solver: Literal["daqp", "hpipm"] = "daqp"
    sqp_iterations: int = 1
    init_iterations: int = 10
    sqp_tol: float = 1e-4
    qp_max_iter: int = 200
    codegen: bool = True
    cc_flags: tuple[str, ...] = ("-O2",)
    cache_dir: str | None = None

    def validate(self, source: str = "<MPCConfig>", prefix: str = "") -> None:
        """Raise :class:`ConfigError` on values outside their ranges."""
        checks: list[tuple[str, bool, str]] = [
            ("horizon_s", self.horizon_s > 0, "a positive horizon in seconds"),
            ("steps", self.steps >= 2, "at least 2 shooting intervals"),
            ("substeps", self.substeps >= 1, "at least 1 RK4 substep"),
            ("rate_hz", self.rate_hz > 0, "a positive rate in Hz"),
            ("q_diag", len(self.q_diag) == NX and all(w >= 0 for w in self.q_diag),
             f"{NX} non-negative weights on (p, q, v)"),
            ("r_diag", len(self.r_diag) == NU and all(w > 0 for w in self.r_diag),
             f"{NU} positive weights on (c, ωx, ωy, ωz)"),
            ("terminal_scale", self.terminal_scale >= 0, "a non-negative factor"),
            ("thrust_max", self.thrust_min < self.thrust_max, "thrust_max > thrust_min"),
            ("body_rate_max", self.body_rate_max > 0, "a positive rate limit in rad/s"),
            ("solver", self.solver in ("daqp", "hpipm"), "'daqp' or 'hpipm'"),
            ("sqp_iterations", self.sqp_iterations >= 1, "at least 1"),
            ("init_iterations", self.init_iterations >= 1, "at least 1"),
            ("qp_max_iter", self.qp_max_iter >= 1, "at least 1"),
        ]
        for name, ok, expected in checks:
            if not ok:
                raise ConfigError(source, prefix + name, expected, getattr(self, name))

    @property
    def dt(self) -> float:
        """Shooting interval (s)."""
        return self.horizon_s / self.steps

    @property
    def u_min(self) -> np.ndarray:
        """Lower input bounds (c m/s², ω rad/s)."""
        return np.array([self.thrust_min] + [-self.body_rate_max] * 3)

    @property
    def u_max(self) -> np.ndarray:
        """Upper input bounds (c m/s², ω rad/s)."""
        return np.array([self.thrust_max] + [self.body_rate_max] * 3)


@dataclass
class MPCResult:
    """Outcome of one MPC call.

    ``command`` (4,) = (c m/s², ωx, ωy, ωz rad/s body) to apply from ``t``, always
    within the limits; ``predicted_states`` (N+1, 10) = (p, q wxyz, v) at t + k·dt;
    ``inputs`` (N, 4) the planned input per interval; ``solve_time_s`` wall time of the
    call (reference sampling included); ``success`` False when the solve failed and the
    previous plan was used instead; ``status`` is "ok" or why it failed ("invalid_state",
    "invalid_reference", "<solver>:<its return code>", "error: ..."); ``failures`` is the cumulative
    failure count since the last reset; ``qp_iterations`` is 0 where the QP solver does
    not report it (DAQP).
    """

    command: np.ndarray
    predicted_states: np.ndarray
    inputs: np.ndarray
    solve_time_s: float
    success: bool
    status: str
    failures: int
    sqp_iterations: int = 0
    qp_iterations: int = 0


class Reference(Protocol):
    """Anything with ``sample(t) -> obj`` with arrays ``p, q, v, omega, thrust``."""

    def sample(self, t: np.ndarray) -> Any: ...


# ----------------------------------------------------------------------------- model


def _dynamics(x: ca.SX, u: ca.SX) -> ca.SX:
    q, v = x[3:7], x[7:10]
    c, w = u[0], u[1:4]
    qw, qx, qy, qz = q[0], q[1], q[2], q[3]
    q_dot = 0.5 * ca.vertcat(
        -qx * w[0] - qy * w[1] - qz * w[2],
        qw * w[0] + qy * w[2] - qz * w[1],
        qw * w[1] - qx * w[2] + qz * w[0],
        qw * w[2] + qx * w[1] - qy * w[0],
    )
    v_dot = ca.vertcat(
        2 * (qx * qz + qw * qy) * c,
        2 * (qy * qz - qw * qx) * c,
        (1 - 2 * (qx * qx + qy * qy)) * c - GRAVITY,
    )
    return ca.vertcat(v, q_dot, v_dot)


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


# ------------------------------------------------------------------ code generation


def _cache_root(config: MPCConfig) -> Path:
    if config.cache_dir:
        return Path(config.cache_dir)
    env = os.environ.get("BULLETRACE_CACHE")
    return (Path(env) if env else Path.home() / ".cache" / "bulletrace") / "mpc"


def _find_compiler() -> str | None:
    for name in (os.environ.get("CC"), "gcc", "cc", "clang"):
        path = shutil.which(name) if name else None
        if path:
            return path
    return None


def _compile(fns: dict[str, ca.Function], config: MPCConfig) -> dict[str, ca.Function] | None:
    """Compiled copies of ``fns`` (cached by source hash), or None if that fails."""
    cc = _find_compiler()
    if cc is None:
        warnings.warn("no C compiler found: the MPC runs its model functions interpreted "
                      "(slower)", RuntimeWarning, stacklevel=3)
        return None
    gen = ca.CodeGenerator("bulletrace_mpc.c", {"with_header": False})
    for f in fns.values():
        gen.add(f)
    with tempfile.TemporaryDirectory() as tmp:
        gen.generate(tmp + os.sep)
        source = Path(tmp, "bulletrace_mpc.c").read_text()
    flags = list(config.cc_flags)
    key = hashlib.sha256((source + "\0" + " ".join(flags)).encode()).hexdigest()[:20]
    out_dir = _cache_root(config) / key
    lib = out_dir / "bulletrace_mpc.so"
    try:
        if not lib.exists():
            out_dir.mkdir(parents=True, exist_ok=True)
            # Unique temporary names, then an atomic rename: parallel workers may build
            # the same library at the same time.
            fd, tmp_c = tempfile.mkstemp(suffix=".c", dir=out_dir)
            with os.fdopen(fd, "w") as fh:
                fh.write(source)
            tmp_so = tmp_c[:-2] + ".so"
            try:
                subprocess.run([cc, *flags, "-fPIC", "-shared", tmp_c, "-o", tmp_so, "-lm"],
                               check=True, capture_output=True, timeout=300)
                os.chmod(tmp_so, 0o755)
                os.replace(tmp_so, lib)
                os.chmod(tmp_c, 0o644)
                os.replace(tmp_c, out_dir / "bulletrace_mpc.c")
            finally:
                for p in (tmp_c, tmp_so):
                    if os.path.exists(p):
                        os.remove(p)
        return {name: ca.external(name, str(lib)) for name in fns}
    except (OSError, subprocess.SubprocessError, RuntimeError) as e:
        detail = getattr(e, "stderr", b"") or b""
        warnings.warn(f"MPC code generation failed, running interpreted: {e} "
                      f"{detail.decode(errors='replace')[:500]}", RuntimeWarning, stacklevel=3)
        return None


# ------------------------------------------------------------------------ the expert


def _sign_continuous(q: np.ndarray, q_anchor: np.ndarray) -> np.ndarray:
    """Quaternion rows with signs made continuous and row 0 in ``q_anchor``'s hemisphere."""
    dots = np.einsum("ij,ij->i", q[1:], q[:-1])
    signs = np.concatenate([[1.0], np.cumprod(np.where(dots < 0, -1.0, 1.0))])
    if float(q[0] @ q_anchor) < 0:
        signs = -signs
    return q * signs[:, None]


class _Buffered:
    """A CasADi function evaluated on preallocated numpy arrays (no conversions).

    ``fresh`` rebuilds the FunctionBuffer for every call: CasADi 3.8's HPIPM interface
    returns the first solution again on a reused buffer.
    """

    def __init__(self, f: ca.Function, args: dict[str, np.ndarray], res: dict[str, np.ndarray],
                 fresh: bool = False):
        self.f, self.fresh = f, fresh
        self.args = [(f.index_in(name), a) for name, a in args.items()]
        self.res = [(f.index_out(name), a) for name, a in res.items()]
        for i, a in self.args:
            assert a.size == f.nnz_in(i) and a.flags.c_contiguous, f.name_in(i)
        for i, a in self.res:
            assert a.size == f.nnz_out(i) and a.flags.c_contiguous, f.name_out(i)
        self._bind()

    def _bind(self) -> None:
        self.fb, self.evaluate = self.f.buffer()
        for i, a in self.args:
            self.fb.set_arg(i, memoryview(a))
        for i, a in self.res:
            self.fb.set_res(i, memoryview(a))

    def __call__(self) -> int:
        if self.fresh:
            self._bind()
        self.evaluate()
        return self.fb.ret()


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
    times up to ``t + horizon_s``. Failures never raise: the previous plan's input
    scheduled for ``t`` is returned (hover thrust before any plan exists) and counted.
    Not thread-safe; use one expert per worker.
    """

    def __init__(self, config: MPCConfig | None = None):
        self.config = config or MPCConfig()
        self.config.validate()
        cfg, N = self.config, self.config.steps
        fns = _build_functions(cfg)
        compiled = _compile(fns, cfg) if cfg.codegen else None
        self.compiled = compiled is not None
        self._u_min, self._u_max = cfg.u_min, cfg.u_max
        self._q = np.asarray(cfg.q_diag, dtype=float)
        self._qn = cfg.terminal_scale * self._q
        self._r = np.tile(np.asarray(cfg.r_diag, dtype=float), N)
        self._tau = np.arange(2 * N + 1) * (0.5 * cfg.dt)

        # Linearisation buffers. CasADi is column-major: the (10, N) input X̄ is the
        # C-ordered (N, 10) array, and output A (10, 10N) arrives as A_kᵀ blocks.
        self._xb, self._ub = np.zeros((N, NX)), np.zeros((N, NU))
        self._At, self._Bt = np.zeros((N, NX, NX)), np.zeros((N, NU, NX))
        self._b, self._F = np.zeros((N, NX)), np.zeros((N, NX))
        self._lin = _Buffered((compiled or fns)["mpc_lin"], {"Xb": self._xb, "Ub": self._ub},
                              {"A": self._At, "B": self._Bt, "b": self._b, "F": self._F})
        if cfg.solver == "hpipm":
            self._init_hpipm()
        else:
            self._init_daqp()
        self.reset()

    def _init_daqp(self) -> None:
        N, n = self.config.steps, self.config.steps * NU
        qp = ca.conic("mpc_qp", "daqp", {"h": ca.Sparsity.dense(n, n)},
                      dict(error_on_fail=False, daqp=dict(iter_limit=self.config.qp_max_iter)))
        self._H, self._g, self._u = np.zeros((n, n)), np.zeros(n), np.zeros(n)
        self._G = np.zeros((N + 1, NX, n + 1))
        self._rows = np.zeros((N, NU, n + 1))
        # H is symmetric, so its C order equals CasADi's column-major order.
        self._qp = _Buffered(qp, {"h": self._H, "g": self._g, "lbx": np.tile(self._u_min, N),
                                  "ubx": np.tile(self._u_max, N), "x0": np.zeros(n),
                                  "lam_x0": np.zeros(n)},
                             {"x": self._u, "cost": np.zeros(1), "lam_x": np.zeros(n)})

    def _init_hpipm(self) -> None:
        N = self.config.steps
        # z = (x0, u0, x1, u1, ..., xN); constraint rows [A_k B_k -I] per interval.
        nz, nc = N * (NX + NU) + NX, N * NX
        n_a, n_b = N * NX * NX, N * NX * NU
        rows, cols, src = [], [], []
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
        rows, cols, src = map(np.concatenate, (rows, cols, src))
        order = np.lexsort((rows, cols))  # CasADi stores nonzeros column by column
        a_sp = ca.Sparsity.triplet(nc, nz, rows[order].tolist(), cols[order].tolist())
        self._a_src = src[order]
        self._a_pool = np.zeros(n_a + n_b + 1)
        self._a_pool[-1] = -1.0
        self._w = np.concatenate([np.tile(np.concatenate([self._q, self.config.r_diag]), N),
                                  self._qn])
        opts = dict(error_on_fail=False, N=N, nx=[NX] * (N + 1), nu=[NU] * N + [0],
                    ng=[0] * (N + 1), inf=1e4,  # the interface bounds every state; ±1e4 never binds
                    hpipm=dict(mode="speed", iter_max=self.config.qp_max_iter))
        qp = ca.conic("mpc_qp", "hpipm", {"h": ca.Sparsity.diag(nz), "a": a_sp}, opts)
        inf = np.full(NX, np.inf)
        self._lbz = np.concatenate([np.tile(np.concatenate([-inf, self._u_min]), N), -inf])
        self._ubz = np.concatenate([np.tile(np.concatenate([inf, self._u_max]), N), inf])
        self._a, self._lba, self._gz, self._z0, self._z = (
            np.zeros(len(src)), np.zeros(nc), np.zeros(nz), np.zeros(nz), np.zeros(nz))
        self._qp = _Buffered(qp, {"h": 2 * self._w, "a": self._a, "g": self._gz,
                                  "lba": self._lba, "uba": self._lba, "lbx": self._lbz,
                                  "ubx": self._ubz, "x0": self._z0, "lam_x0": np.zeros(nz),
                                  "lam_a0": np.zeros(nc)},
                             # HPIPM writes every output: bind them all
                             {"x": self._z, "cost": np.zeros(1), "lam_a": np.zeros(nc),
                              "lam_x": np.zeros(nz)}, fresh=True)

    def reset(self) -> None:
        """Forget the previous plan (the next call starts cold) and zero the failure count."""
        self._plan: _Plan | None = None
        self.failures = 0
        self.last_result: MPCResult | None = None

    def __call__(self, t: float, state: np.ndarray, reference: Reference) -> MPCResult:
        return self.solve(t, state, reference)

    # --- the rollout Policy interface (bulletrace.types.Policy) -------------------------
    @property
    def rate_hz(self) -> float:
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
        self.__init__(state["config"])
        self._plan, self.failures = state["plan"], state["failures"]

    # -- pieces ------------------------------------------------------------------

    def _sample_reference(self, t: float, reference: Reference, q_now: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray]:
        """Xr (N+1, 10) at the nodes and Ur (N, 4) at the interval midpoints."""
        s = reference.sample(t + self._tau)
        q = _sign_continuous(np.asarray(s.q, dtype=float)[0::2], q_now)
        Xr = np.hstack([np.asarray(s.p, dtype=float)[0::2], q, np.asarray(s.v, dtype=float)[0::2]])
        Ur = np.column_stack([np.asarray(s.thrust, dtype=float)[1::2],
                              np.asarray(s.omega, dtype=float)[1::2]])
        return Xr, Ur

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
        if self.config.solver == "hpipm":
            X, U, ret = self._hpipm_step(x0, Xg, Ug, Xr, Ur)
        else:
            X, U, ret = self._condensed_step(x0, Xr, Ur)
        st = self._qp.fb.stats()
        iters = max(int(st.get("iter_count", 0)), 0)
        status = f"{self.config.solver}:{st.get('return_status')}"
        ok = (ret == 0 and bool(st.get("success", False)) and bool(np.isfinite(U).all())
              and bool(np.isfinite(X).all()))
        return X, U, ok, status, iters

    def _hpipm_step(self, x0, Xg, Ug, Xr, Ur) -> tuple[np.ndarray, np.ndarray, int]:
        N = self.config.steps
        na = N * NX * NX
        self._a_pool[:na] = self._At.ravel()
        self._a_pool[na:-1] = self._Bt.ravel()
        np.take(self._a_pool, self._a_src, out=self._a)
        np.negative(self._b.ravel(), out=self._lba)
        zr = np.concatenate([np.hstack([Xr[:N], Ur]).ravel(), Xr[N]])
        np.multiply(-2 * self._w, zr, out=self._gz)
        self._lbz[:NX] = self._ubz[:NX] = x0
        self._z0[:] = np.concatenate([np.hstack([Xg[:N], Ug]).ravel(), Xg[N]])
        ret = self._qp()
        Z = np.concatenate([self._z, np.zeros(NU)]).reshape(N + 1, NX + NU)
        return Z[:, :NX].copy(), Z[:N, NX:].copy(), ret

    def _condensed_step(self, x0, Xr, Ur) -> tuple[np.ndarray, np.ndarray, int]:
        """Eliminate the states (X = Γ U + x_free) and solve the box-constrained QP in U."""
        N, n = self.config.steps, self.config.steps * NU
        At, Bt, b = self._At, self._Bt, self._b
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


# ------------------------------------------------------------- flat test reference


@dataclass
class _FlatSample:
    t: np.ndarray
    p: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    omega: np.ndarray
    thrust: np.ndarray


def _rot_to_quat_batch(R: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotation matrices -> (n, 4) wxyz quaternions (w ≥ 0)."""
    d0, d1, d2 = R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]
    q = 0.5 * np.sqrt(np.maximum(0.0, np.stack(
        [1 + d0 + d1 + d2, 1 + d0 - d1 - d2, 1 - d0 + d1 - d2, 1 - d0 - d1 + d2], axis=1)))
    q[:, 1] = np.copysign(q[:, 1], R[:, 2, 1] - R[:, 1, 2])
    q[:, 2] = np.copysign(q[:, 2], R[:, 0, 2] - R[:, 2, 0])
    q[:, 3] = np.copysign(q[:, 3], R[:, 1, 0] - R[:, 0, 1])
    return q / np.linalg.norm(q, axis=1, keepdims=True)


class _SinusoidReference:
    """Flat reference p_i(t) = c_i + a_i sin(w_i t + φ_i), heading along the velocity.

    Attitude, thrust and body rates by differential flatness: c = |p̈ - g|, body z along
    p̈ - g, heading ψ along the horizontal velocity, ω from the jerk and ψ̇ (Faessler
    et al. 2018). Used by :func:`benchmark_mpc` and the tests; the real laps live in
    :mod:`bulletrace.trajectory`. Units: m, s, rad; world frame z up.
    """

    def __init__(self, center, amplitude, freq, phase, yaw_fixed: float | None = None):
        self.c = np.asarray(center, dtype=float)
        self.a = np.asarray(amplitude, dtype=float)
        self.w = np.asarray(freq, dtype=float)
        self.phi = np.asarray(phase, dtype=float)
        self.yaw_fixed = yaw_fixed

    @classmethod
    def circle(cls, radius: float, speed: float, height: float = 2.0) -> _SinusoidReference:
        w = speed / radius
        return cls((0, 0, height), (radius, radius, 0), (w, w, 0), (math.pi / 2, 0, 0))

    @classmethod
    def figure_eight(cls, size: float, w: float, height: float = 2.0) -> _SinusoidReference:
        return cls((0, 0, height), (size, size / 2, 0), (w, 2 * w, 0), (0, 0, 0))

    @classmethod
    def hover(cls, position, yaw: float = 0.0) -> _SinusoidReference:
        return cls(position, (0, 0, 0), (0, 0, 0), (0, 0, 0), yaw_fixed=yaw)

    def sample(self, t) -> _FlatSample:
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
        zero = np.zeros(len(t))
        xc = np.stack([np.cos(yaw), np.sin(yaw), zero], axis=1)
        yc = np.stack([-np.sin(yaw), np.cos(yaw), zero], axis=1)
        # Faessler et al. 2018: x_B ∝ y_C × z_B, y_B = z_B × x_B, and the matching rates.
        xb = np.cross(yc, zb)
        n_ycz = np.linalg.norm(xb, axis=1)
        xb /= n_ycz[:, None]
        yb = np.cross(zb, xb)
        wx = -np.einsum("ij,ij->i", yb, jerk) / c
        wy = np.einsum("ij,ij->i", xb, jerk) / c
        wz = (yaw_rate * np.einsum("ij,ij->i", xc, xb) + wy * np.einsum("ij,ij->i", yc, zb)) / n_ycz
        q = _rot_to_quat_batch(np.stack([xb, yb, zb], axis=2))
        return _FlatSample(t=t, p=p, q=q, v=v, a=acc, omega=np.stack([wx, wy, wz], axis=1),
                           thrust=c)


def _simulate(state: np.ndarray, command: np.ndarray, duration: float, dt: float = 0.002,
              tau: float = 0.03) -> np.ndarray:
    """RK4 of the MPC model with a first-order body-rate lag (τ s); state (13,)."""
    def f(x):
        q, v, w = x[3:7], x[7:10], x[10:13]
        qw, qx, qy, qz = q
        q_dot = 0.5 * np.array([-qx * w[0] - qy * w[1] - qz * w[2],
                                qw * w[0] + qy * w[2] - qz * w[1],
                                qw * w[1] - qx * w[2] + qz * w[0],
                                qw * w[2] + qx * w[1] - qy * w[0]])
        zb = np.array([2 * (qx * qz + qw * qy), 2 * (qy * qz - qw * qx), 1 - 2 * (qx * qx + qy * qy)])
        w_dot = (command[1:] - w) / tau if tau > 0 else np.zeros(3)
        return np.concatenate([v, q_dot, zb * command[0] - [0, 0, GRAVITY], w_dot])

    x = np.array(state, dtype=float)
    if tau <= 0:
        x[10:13] = command[1:]
    for _ in range(int(round(duration / dt))):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[3:7] /= np.linalg.norm(x[3:7])
    return x


def benchmark_mpc(n: int = 500, config: MPCConfig | None = None, warmup: int = 5) -> dict[str, Any]:
    """Time ``n`` closed-loop solves along an aggressive figure-eight.

    The reference is a figure-eight 20 m × 10 m flown at up to 13 m/s with up to
    ~18 m/s² horizontal acceleration (c up to ~20.5 m/s²). Between solves the model is
    simulated for 1/rate_hz s with a 30 ms body-rate lag. Only ``solve`` is timed
    (wall clock, this process, one thread). Returns median/p99/mean/max in ms, the
    failure count and the mean/max position error (m).
    """
    expert = MPCExpert(config)
    cfg = expert.config
    ref = _SinusoidReference.figure_eight(10.0, 0.92)
    s0 = ref.sample(0.0)
    x = np.concatenate([s0.p[0], s0.q[0], s0.v[0], s0.omega[0]])
    period = 1.0 / cfg.rate_hz
    times, errors = [], []
    t = 0.0
    for i in range(n + warmup):
        res = expert.solve(t, x, ref)
        if i >= warmup:
            times.append(res.solve_time_s)
            errors.append(float(np.linalg.norm(x[:3] - ref.sample(t).p[0])))
        x = _simulate(x, res.command, period, dt=0.005)
        t += period
    ms = np.asarray(times) * 1e3
    return dict(median_ms=float(np.median(ms)), p99_ms=float(np.percentile(ms, 99)),
                mean_ms=float(ms.mean()), max_ms=float(ms.max()), n=int(n),
                failures=int(expert.failures), solver=cfg.solver, compiled=expert.compiled,
                mean_position_error_m=float(np.mean(errors)),
                max_position_error_m=float(np.max(errors)))
