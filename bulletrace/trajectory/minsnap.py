"""Piecewise degree-7 polynomials: evaluation of p, v, a, j and minimum-snap fitting.

Coefficients are in local time: segment k is p(t) = Σ_i c[k, i] (t - breaks[k])^i (world frame, m).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

_DEG = 7
_NC = _DEG + 1


def _derivative_pack(coeffs: np.ndarray) -> np.ndarray:
    """Coefficients of p, v, a, j side by side, (m, 8, 12), from position coefficients (m, 8, 3)."""
    packs = [coeffs]
    c = coeffs
    for _ in range(3):
        d = np.zeros_like(c)
        d[:, :-1] = c[:, 1:] * np.arange(1, _NC)[None, :, None]
        packs.append(d)
        c = d
    return np.concatenate(packs, axis=2)


def _eval_pack(breaks: np.ndarray, pack: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(N, 12): p, v, a, j at times t of a piecewise polynomial (coefficients in local time)."""
    k = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, len(pack) - 1)
    tau = t - breaks[k]
    powers = tau[:, None] ** np.arange(_NC)
    return np.einsum("ni,nid->nd", powers, pack[k])


# ---------------------------------------------------------------------------------------
# Minimum snap (Hermite form: the unknowns are end derivatives)


def _hermite_matrices() -> tuple[np.ndarray, np.ndarray]:
    """B⁻¹ (coefficients from unit-interval end derivatives p, p', p'', p''' at s=0, 1) and
    the unit-interval snap cost M = B⁻ᵀ Q B⁻¹.
    """
    b = np.zeros((_NC, _NC))
    for r in range(4):
        b[r, r] = math.factorial(r)
        for i in range(r, _NC):
            b[4 + r, i] = math.perm(i, r)
    q = np.zeros((_NC, _NC))
    for i in range(4, _NC):
        for k in range(4, _NC):
            q[i, k] = math.perm(i, 4) * math.perm(k, 4) / (i + k - 7)
    binv = np.linalg.inv(b)
    return binv, binv.T @ q @ binv


_BINV, _MSNAP = _hermite_matrices()


@dataclass
class _Junction:
    position: np.ndarray  # (3,) m
    direction: np.ndarray | None  # unit (3,): v = σ·direction with the speed σ free; None: v free
    steady: bool = False  # a = j = 0 (unaccelerated, non-rotating flight)


def _min_snap(junctions: Sequence[_Junction], durations: np.ndarray) -> np.ndarray:
    """Coefficients (m, 8, 3) in local time of the C³ path through the junctions minimising
    ∫|snap|² dt (durations in s).
    """
    durations = np.asarray(durations, dtype=float)
    maps = []
    start = 0
    for jn in junctions:
        vb = jn.direction[:, None] if jn.direction is not None else np.eye(3)
        nv, na = vb.shape[1], 0 if jn.steady else 3
        lin = np.zeros((4, 3, nv + 2 * na))
        lin[1, :, :nv] = vb
        if na:
            lin[2, :, nv:nv + 3] = np.eye(3)
            lin[3, :, nv + 3:] = np.eye(3)
        const = np.zeros((4, 3))
        const[0] = jn.position
        maps.append((lin, const, start))
        start += lin.shape[2]
    # The Hessian is block tridiagonal (a segment couples its two junctions): assemble
    # the blocks and solve by block elimination. Small dense solves only, which keeps
    # the result independent of BLAS threading (other CPUs' kernels still differ in the last bits).
    m = len(durations)
    diag = [np.zeros((lin.shape[2], lin.shape[2])) for lin, _, _ in maps]
    upper = [np.zeros((maps[k][0].shape[2], maps[k + 1][0].shape[2])) for k in range(m)]
    rhs = [np.zeros(lin.shape[2]) for lin, _, _ in maps]
    segs = []
    for k, tk in enumerate(durations):
        (l0, c0, _), (l1, c1, _) = maps[k], maps[k + 1]
        n0, n1 = l0.shape[2], l1.shape[2]
        sc = np.tile(tk ** np.arange(4), 2)
        lin = np.zeros((8, 3, n0 + n1))
        lin[:4, :, :n0], lin[4:, :, n0:] = l0, l1
        lin *= sc[:, None, None]
        const = np.concatenate([c0, c1]) * sc[:, None]
        ml = np.einsum("rs,sdj->rdj", _MSNAP, lin)
        w = tk**-7.0
        h = w * np.einsum("rdi,rdj->ij", lin, ml)
        g = w * np.einsum("rdj,rd->j", ml, const)
        diag[k] += h[:n0, :n0]
        diag[k + 1] += h[n0:, n0:]
        upper[k] += h[:n0, n0:]
        rhs[k] -= g[:n0]
        rhs[k + 1] -= g[n0:]
        segs.append((lin, const))
    nz = sum(len(r) for r in rhs)
    reg = 1e-12 * sum(float(np.trace(d)) for d in diag) / nz
    for d in diag:
        d += reg * np.eye(len(d))
    # Forward elimination: S_k = D_k - U_{k-1}ᵀ S_{k-1}⁻¹ U_{k-1}.
    solved = []  # S_k⁻¹ [U_k | y_k]
    s_prev = None
    for k in range(m + 1):
        s, y = diag[k], rhs[k]
        if s_prev is not None:
            wu, wy = s_prev
            s = s - upper[k - 1].T @ wu
            y = y - upper[k - 1].T @ wy
        u = upper[k] if k < m else np.zeros((len(y), 0))
        sol = np.linalg.solve(s, np.column_stack([u, y]))
        s_prev = (sol[:, :-1], sol[:, -1])
        solved.append(s_prev)
    z = [np.zeros(0)] * (m + 1)
    z[m] = solved[m][1]
    for k in range(m - 1, -1, -1):
        wu, wy = solved[k]
        z[k] = wy - wu @ z[k + 1]
    coeffs = np.empty((m, _NC, 3))
    for k, (lin, const) in enumerate(segs):
        zk = np.concatenate([z[k], z[k + 1]])
        ends = np.einsum("rdj,j->rd", lin, zk) + const
        unit = np.einsum("is,sd->id", _BINV, ends)  # coefficients in s = τ / T
        coeffs[k] = unit / (durations[k] ** np.arange(_NC))[:, None]
    return coeffs
