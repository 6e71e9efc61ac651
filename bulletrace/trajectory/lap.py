"""Reference-lap representation: sampled states, polynomial laps (flatness) and sampled laps.

The CSV layout written by :meth:`ReferenceLap.to_csv` is described in :mod:`bulletrace.trajectory`.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.geometry import GRAVITY, quat_normalize, sign_continuous_quats
from bulletrace.trajectory.flatness import flat_to_attitude
from bulletrace.trajectory.minsnap import _derivative_pack, _eval_pack

CSV_COLUMNS = ("t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
               "ax", "ay", "az", "wx", "wy", "wz", "c")
CSV_FLOAT_FORMAT = "%.9g"
DEFAULT_RATE_HZ = 100.0


@dataclass
class FlatState:
    """Reference states at sample times; every array has the time axis first.

    t (N,) s; p (N,3) m world; v (N,3) m/s world; a (N,3) m/s² world (without gravity);
    j (N,3) m/s³ world; q (N,4) body->world (w, x, y, z); omega (N,3) rad/s body frame;
    thrust (N,) mass-normalised collective thrust along body z, m/s².
    """

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray
    q: np.ndarray
    omega: np.ndarray
    thrust: np.ndarray


class ReferenceLap:
    """A reference lap sampled by :meth:`sample`; outside [t0, t_end] it continues in a straight line.

    Attributes: ``t0``, ``t_end`` (s), ``gate_times`` (N_gates,) crossing time of each
    gate (s; empty when unknown), ``meta`` (generator record, free form).
    """

    def __init__(self, t0: float, t_end: float, gate_times: np.ndarray, meta: dict | None = None):
        self.t0 = float(t0)
        self.t_end = float(t_end)
        self.gate_times = np.asarray(gate_times, dtype=float)
        self.meta = dict(meta or {})

    @property
    def duration(self) -> float:
        """Length of the whole reference, lead-in and lead-out included (s)."""
        return self.t_end - self.t0

    @property
    def lap_time(self) -> float:
        """Time from crossing gate 0 to crossing the last gate (s); NaN when gates are unknown."""
        if len(self.gate_times) < 2:
            return float("nan")
        return float(self.gate_times[-1] - self.gate_times[0])

    def sample(self, t: float | np.ndarray) -> FlatState:
        """States at time(s) ``t`` (s).

        Outside [t0, t_end] the lap continues at the end's velocity in a straight line
        (attitude and thrust held, a = j = ω = 0): the laps start and end in steady
        flight, so this is the lap flown on, and an MPC horizon that reaches past the
        end keeps a sensible target instead of a reference that stops dead.
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tc = np.clip(t, self.t0, self.t_end)
        s = self._sample_clamped(tc)
        outside = t != tc
        if outside.any():
            dt = (t - tc)[outside][:, None]
            s.p[outside] += s.v[outside] * dt
            s.a[outside] = 0.0
            s.j[outside] = 0.0
            s.omega[outside] = 0.0
            s.t = t
        return s

    def _sample_clamped(self, t: np.ndarray) -> FlatState:
        """States at times inside [t0, t_end] (subclasses implement this)."""
        raise NotImplementedError

    def sample_times(self, rate_hz: float = DEFAULT_RATE_HZ) -> np.ndarray:
        """Uniform times from t0 at ``rate_hz`` plus the exact end time (s)."""
        n = int(math.floor(self.duration * rate_hz + 1e-9))
        t = self.t0 + np.arange(n + 1) / rate_hz
        if self.t_end - t[-1] > 1e-9:
            t = np.append(t, self.t_end)
        return t

    def to_csv(self, path: str | Path | None = None, rate_hz: float = DEFAULT_RATE_HZ) -> str:
        """The lap in the documented CSV layout (returned; also written when ``path`` is given)."""
        s = self.sample(self.sample_times(rate_hz))
        table = np.column_stack([s.t - self.t0, s.p, s.q, s.v, s.a, s.omega, s.thrust])
        buf = io.StringIO()
        np.savetxt(buf, table, fmt=CSV_FLOAT_FORMAT, delimiter=",", header=",".join(CSV_COLUMNS), comments="")
        text = buf.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text


class PolynomialLap(ReferenceLap):
    """A lap from a piecewise polynomial position; attitude, rates and thrust by flatness.

    ``breaks`` (m+1,) s; ``coeffs`` (m, 8, 3): segment k is
    p(t) = Σ_i coeffs[k, i] (t - breaks[k])^i, world frame, m.
    """

    def __init__(self, breaks: np.ndarray, coeffs: np.ndarray, gate_times: np.ndarray,
                 meta: dict | None = None):
        breaks = np.asarray(breaks, dtype=float)
        coeffs = np.asarray(coeffs, dtype=float)
        super().__init__(breaks[0], breaks[-1], gate_times, meta)
        self.breaks = breaks
        self.coeffs = coeffs
        self._pack = _derivative_pack(coeffs)
        self._yaw_t: np.ndarray | None = None
        self._yaw_grid: np.ndarray | None = None

    def _unwrapped_yaw(self, t: np.ndarray, v: np.ndarray) -> np.ndarray:
        # atan2 wraps at ±π; a dense unwrapped grid picks the right branch.
        if self._yaw_t is None:
            tg = np.linspace(self.t0, self.t_end, max(int(self.duration * 200), 2) + 1)
            vg = _eval_pack(self.breaks, self._pack, tg)[:, 3:6]
            self._yaw_t, self._yaw_grid = tg, np.unwrap(np.arctan2(vg[:, 1], vg[:, 0]))
        raw = np.arctan2(v[:, 1], v[:, 0])
        assert self._yaw_grid is not None
        ref = np.interp(t, self._yaw_t, self._yaw_grid)
        return raw + 2 * np.pi * np.round((ref - raw) / (2 * np.pi))

    def _sample_clamped(self, t: np.ndarray) -> FlatState:
        out = _eval_pack(self.breaks, self._pack, t)
        p, v, a, j = out[:, 0:3], out[:, 3:6], out[:, 6:9], out[:, 9:12]
        q, omega, thrust = flat_to_attitude(v, a, j, self._unwrapped_yaw(t, v))
        return FlatState(t=t, p=p, v=v, a=a, j=j, q=q, omega=omega, thrust=thrust)


class SampledLap(ReferenceLap):
    """A lap given by samples (a stored CSV or a pilot's log).

    Position and velocity interpolate as cubic Hermite splines (using v and a), the
    other columns linearly, the attitude by normalised lerp of sign-aligned quaternions;
    jerk is the finite difference of a.
    """

    def __init__(self, t: np.ndarray, p: np.ndarray, q: np.ndarray, v: np.ndarray, a: np.ndarray,
                 omega: np.ndarray, thrust: np.ndarray, gate_times: np.ndarray | None = None,
                 meta: dict | None = None):
        t = np.asarray(t, dtype=float)
        if t.ndim != 1 or len(t) < 2 or np.any(np.diff(t) <= 0):
            raise ValueError("sample times must be a strictly increasing 1-D array of at least 2 values")
        super().__init__(t[0], t[-1], np.zeros(0) if gate_times is None else gate_times, meta)
        q = sign_continuous_quats(quat_normalize(np.asarray(q, dtype=float)))
        a = np.asarray(a, dtype=float)
        self._t = t
        self._table = np.column_stack([p, v, a, np.gradient(a, t, axis=0), q, omega, thrust])

    @classmethod
    def from_states(cls, t: np.ndarray, state: np.ndarray, gate_times: np.ndarray | None = None,
                    meta: dict | None = None) -> SampledLap:
        """A lap through recorded states (N, 13) = (p, q wxyz, v, ω body) at times t (N,), e.g. a
        flown episode; a and c come from finite differences of v.
        """
        t = np.asarray(t, dtype=float)
        state = np.asarray(state, dtype=float)
        a = np.gradient(state[:, 7:10], t, axis=0)
        thrust = np.linalg.norm(a + [0.0, 0.0, GRAVITY], axis=1)
        return cls(t, state[:, 0:3], state[:, 3:7], state[:, 7:10], a, state[:, 10:13], thrust, gate_times, meta)

    def _sample_clamped(self, t: np.ndarray) -> FlatState:
        tt = self._t
        k = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, len(tt) - 2)
        h = (tt[k + 1] - tt[k])[:, None]
        s = (t - tt[k])[:, None] / h
        r0, r1 = self._table[k], self._table[k + 1]
        lin = r0 + s * (r1 - r0)
        s2, s3 = s * s, s * s * s
        h00, h10, h01, h11 = 2 * s3 - 3 * s2 + 1, (s3 - 2 * s2 + s) * h, 3 * s2 - 2 * s3, (s3 - s2) * h
        p = h00 * r0[:, 0:3] + h10 * r0[:, 3:6] + h01 * r1[:, 0:3] + h11 * r1[:, 3:6]
        v = h00 * r0[:, 3:6] + h10 * r0[:, 6:9] + h01 * r1[:, 3:6] + h11 * r1[:, 6:9]
        q = lin[:, 12:16] / np.linalg.norm(lin[:, 12:16], axis=1, keepdims=True)
        return FlatState(t=t, p=p, v=v, a=lin[:, 6:9], j=lin[:, 9:12], q=q,
                         omega=lin[:, 16:19], thrust=lin[:, 19])


def reference_state(reference: Any, t: float) -> np.ndarray:
    """(13,) reference state (p, q, v, ω) at time t from an object with ``sample(t)``."""
    s = reference.sample(np.array([t]))
    return np.concatenate([s.p[0], s.q[0], s.v[0], s.omega[0]])
