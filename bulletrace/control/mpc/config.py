"""MPC settings (:class:`MPCConfig`), the result of one call (:class:`MPCResult`) and the reference protocol."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from bulletrace.config import ConfigError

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
