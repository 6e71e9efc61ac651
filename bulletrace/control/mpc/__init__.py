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
  dual active-set solver DAQP. Before that, a Riccati recursion gives the cost's minimiser
  without the bounds in O(N) (:mod:`~.riccati`); where it keeps every bound, as in a lap
  flown as planned, it is the QP's solution and neither condensing nor DAQP runs.
  ``solver="hpipm"`` instead solves the sparse OCP with HPIPM (structure N, nx, nu, ng),
  which is slower here. The reference is sampled once ahead on a time grid when solves
  fall on one (:mod:`~.reference_grid`). The first call after
  :meth:`MPCExpert.reset` iterates up to ``init_iterations`` times from the reference.
* **Code generation.** The per-interval linearisation (RK4 and its Jacobians) is
  generated as C by CasADi and compiled once with the system C compiler (``$CC``, gcc,
  cc or clang) into ``<dir>/<hash of the C source and flags>/bulletrace_mpc.so``, where
  ``<dir>`` is ``MPCConfig.cache_dir`` if set, else ``$BULLETRACE_CACHE/mpc``, else
  ``~/.cache/bulletrace/mpc`` (compilation takes about a second). Without a compiler, or if compiling fails, the
  same CasADi function runs interpreted, with a warning. All calls into CasADi go
  through preallocated :class:`casadi.FunctionBuffer` arrays: converting numpy arrays
  to CasADi matrices costs ~60 ns per element, more than the solve itself.

Modules: :mod:`~bulletrace.control.mpc.config` (settings, result), :mod:`~.model` (the
model and its RK4 discretisation, symbolic and numeric), :mod:`~.codegen` (C code
generation and its cache), :mod:`~.qp` (the two QP back ends), :mod:`~.riccati` (the QP
without bounds), :mod:`~.reference_grid` (the reference windows), :mod:`~.expert` (the SQP loop).
"""

from __future__ import annotations

from bulletrace.control.mpc.config import NU, NX, MPCConfig, MPCResult
from bulletrace.control.mpc.expert import MPCExpert
from bulletrace.types import Reference

__all__ = ["NU", "NX", "MPCConfig", "MPCExpert", "MPCResult", "Reference"]
