"""Pilot-like reference laps: minimum-snap polynomials through the gates, differential flatness.

A reference lap is a flying lap through a track's gates in order. Its position p(t)
(world frame, m) is a piecewise degree-7 polynomial, continuous up to jerk, that
minimises snap while passing through a crossing point inside every gate opening (and
through racing-line via points in the middle of long segments), with the velocity at
each gate along a crossing direction within ~20° of the gate normal, and straight
lead-in and lead-out lines in steady flight. The yaw ψ follows the direction of
horizontal motion, so the forward-looking FPV camera looks where the drone goes (the
heading lies in the body x-z plane, i.e. on the image's vertical centre line). Attitude,
body rates and collective thrust follow from the flat outputs (p, ψ) exactly
(:func:`flat_to_attitude`).

Generation, per track: :func:`nominal_plan` optimises a racing line (crossing offsets,
via points, time allocation) for the lowest peak use of the thrust and body-rate
limits. Per lap (:func:`make_lap`): a ``numpy.random.default_rng(lap_seed)`` draws the
pilot's variation (crossing offsets, crossing directions, racing-line via offsets,
per-segment time scalings; gates closer than ``via_min_length`` share one offset and
keep the line's directions, since they are flown as one straight manoeuvre); the whole
lap is scaled in time to the target lap time.
When the target is too fast for the drawn variation, the variation is shrunk towards
the optimised line (a more precise pilot; ``skill_scale`` < 1 records it); when even
the optimised line cannot fly the target, the lap is slowed to its fastest feasible
time (bisection on the global time scale) and the achieved time is recorded.

**Lap time** (used everywhere here, as in :mod:`bulletrace.race`): the time from
crossing gate 0 to crossing the last gate, ``lap_time = gate_times[-1] - gate_times[0]``.
**Flying start / finish**: the reference starts ``lead_in`` (default 3 m) before gate 0
on the straight line through gate 0's crossing point along its crossing direction, at
racing speed in steady flight (a = 0, jerk = 0: level attitude but for the yaw, ω = 0,
c = g), and ends ``lead_out`` (3 m) after the last gate in the same steady state on
the same kind of line. The reference duration therefore exceeds the lap time by the
lead-in and lead-out times (~0.25 s each). Reference time starts at t0 = 0.

Reference-lap CSV (``worlds/laps/<track>/*.csv``): one header row, then one row per
sample (100 Hz from t = 0, plus a final row at the exact end time), floats ``%.9g``:

====== ======================================================= ===========
column meaning                                                 unit
====== ======================================================= ===========
t      time since the start of the reference                   s
px..pz position, world frame (z up)                            m
qw..qz attitude body -> world, unit quaternion (w, x, y, z),
       sign-continuous along the lap
vx..vz velocity, world frame                                   m/s
ax..az acceleration, world frame (without gravity)             m/s²
wx..wz body rates, body frame (x forward, y left, z up)        rad/s
c      collective thrust along body z, mass-normalised         m/s²
====== ======================================================= ===========

so that ``R(q) @ [0, 0, c] - [0, 0, 9.81] == a``. :func:`load_lap` reads this layout,
also from a real pilot's log (missing v, a, ω, c columns are derived by finite
differences). ``manifest.yaml`` next to the CSVs records each lap's seed, target and
achieved lap time, gate times, feasibility, and the nominal plan and parameters that
regenerate the files: numerically equal within 1e-6 (absolute + relative), byte-identical only
on the same CPU and BLAS build (:func:`regenerate_lap`, :func:`compare_lap_csv`).
"""

from __future__ import annotations

import dataclasses
import io
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bulletrace.geometry import GRAVITY
from bulletrace.track import WORLDS_DIR, Track, load_track

GENERATOR_VERSION = "1"
CSV_COLUMNS = ("t", "px", "py", "pz", "qw", "qx", "qy", "qz", "vx", "vy", "vz",
               "ax", "ay", "az", "wx", "wy", "wz", "c")
CSV_FLOAT_FORMAT = "%.9g"
DEFAULT_RATE_HZ = 100.0
LAPS_DIR = WORLDS_DIR / "laps"
LAP_TIME_DEFINITION = ("t(cross last gate) - t(cross gate 0), s; the reference also has a "
                       "lead-in before gate 0 and a lead-out after the last gate")

# Pfeiffer et al. 2022: lap times of the 36 selected human laps on the flat track, s.
PAPER_LAP_STATS = {"train": {"median": 11.69, "min": 10.79, "max": 14.46},
                   "test": {"median": 11.83, "min": 11.05, "max": 14.91}}

_DEG = 7
_NC = _DEG + 1
_E3 = np.array([0.0, 0.0, 1.0])


# ---------------------------------------------------------------------------------------
# Public data types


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


@dataclass(frozen=True)
class Limits:
    """Feasibility limits for a reference lap (defaults: 90 % of the platform's limits)."""

    thrust_max: float = 0.9 * 21.7  # m/s² (21.7 N on 1 kg)
    thrust_min: float = 1.0  # m/s², clear of the MPC's 0.5 lower bound
    rate_max: float = 0.9 * 6.0  # rad/s, per body axis
    rate_norm_max: float = 0.9 * 6.0  # rad/s, norm of the body-rate vector
    clearance: float = 0.3  # m, drone centre to any frame bar and to the opening's inner edge
    arena_margin: float = 1.0  # m, to the arena's x, y walls and its ceiling
    z_min: float = 0.5  # m, above the floor
    min_horizontal_speed: float = 2.0  # m/s, keeps the heading (yaw) well defined


@dataclass(frozen=True)
class LapParams:
    """Shape of the generated laps and of their per-lap variation (lengths m, angles deg)."""

    lead_in: float = 3.0  # m before gate 0, along its crossing direction
    lead_out: float = 3.0  # m after the last gate, along its crossing direction
    offset_max: float = 0.4  # crossing-point variation: uniform in ±offset_max, lateral and vertical
    dir_yaw_sigma_deg: float = 4.0  # crossing-direction variation, yaw (normal, clipped at 2σ)
    dir_pitch_sigma_deg: float = 2.0  # crossing-direction variation, pitch (normal, clipped at 2σ)
    time_sigma: float = 0.06  # per-segment time scaling: log-normal σ (clipped at 2σ)
    line_lateral_sigma: float = 0.03  # via-point variation per metre of segment chord, horizontal
    line_vertical_sigma: float = 0.01  # ... and vertical (normal, clipped at 2σ)
    via_min_length: float = 8.0  # m: gate-to-gate segments at least this long get a via point
    max_crossing_yaw_deg: float = 12.0  # racing line: crossing-direction bounds around the normal
    max_crossing_pitch_deg: float = 6.0
    plan_max_iter: int = 100  # L-BFGS-B iterations of the racing-line optimisation
    rate_hz: float = DEFAULT_RATE_HZ  # CSV sample rate
    check_rate_hz: float = 500.0  # feasibility check sample rate
    skill_scales: tuple[float, ...] = (1.0, 0.8, 0.6, 0.45, 0.3, 0.2, 0.1, 0.05, 0.0)


@dataclass
class FeasibilityReport:
    """Measured extremes of a lap against :class:`Limits` (units as in Limits)."""

    thrust_max: float
    thrust_min: float
    rate_max: np.ndarray  # (3,) max |ω| per body axis, rad/s
    rate_norm_max: float
    speed_max: float  # m/s
    min_horizontal_speed: float  # m/s
    gates_passed: int  # gates crossed in order through their openings
    min_gate_margin: float  # crossing point to the opening's inner edge, m
    max_crossing_angle_deg: float  # velocity vs gate normal at the crossings
    min_frame_clearance: float  # drone centre to the nearest frame bar of any gate, m
    min_arena_margin: float  # to the x, y walls and the ceiling, m
    z_min: float  # m
    dynamics_ok: bool
    geometry_ok: bool
    violations: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.dynamics_ok and self.geometry_ok

    def as_dict(self, digits: int = 4) -> dict[str, Any]:
        """Plain, rounded values for manifests and tables."""
        d: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = [round(float(x), digits) for x in v]
            elif isinstance(v, (bool, np.bool_)):
                v = bool(v)
            elif isinstance(v, (int, np.integer)):
                v = int(v)
            elif isinstance(v, (float, np.floating)):
                v = round(float(v), digits)
            d[f.name] = v
        d["ok"] = self.ok
        return d


# ---------------------------------------------------------------------------------------
# Reference laps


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
        q = _sign_continuous(np.asarray(q, dtype=float))
        a = np.asarray(a, dtype=float)
        self._t = t
        self._table = np.column_stack([p, v, a, np.gradient(a, t, axis=0), q, omega, thrust])

    @classmethod
    def from_states(cls, t: np.ndarray, state: np.ndarray, gate_times: np.ndarray | None = None,
                    meta: dict | None = None) -> SampledLap:
        """A lap through recorded states (N, 13) = (p, q wxyz, v, ω body) at times t (N,), e.g. a
        flown episode; a and c come from finite differences of v."""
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


def _sign_continuous(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    flips = np.concatenate([[1.0], np.cumprod(np.where(np.sum(q[1:] * q[:-1], axis=1) < 0, -1.0, 1.0))])
    return q * flips[:, None]


# ---------------------------------------------------------------------------------------
# Differential flatness


def flat_to_attitude(v: np.ndarray, a: np.ndarray, j: np.ndarray, yaw: np.ndarray,
                     yaw_rate: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Attitude q (N,4) wxyz body->world, body rates ω (N,3) rad/s body frame, thrust c (N,) m/s².

    From world-frame v, a, j (N,3) and yaw ψ (N,) rad; ψ̇ defaults to the heading rate
    of the horizontal velocity (ψ = atan2(vy, vx)). The standard map: c = |a + g e3|,
    z_b = (a + g e3)/c, x_c = (cos ψ, sin ψ, 0), y_b = z_b × x_c / |z_b × x_c|,
    x_b = y_b × z_b, i.e. R = Rz(ψ) Rx(φ) Ry(θ). y_b stays horizontal and perpendicular to
    the heading, so the heading x_c lies in the body x-z plane: the forward camera sees
    the direction of horizontal motion on its image's vertical centre line. (The body x
    axis's own horizontal projection, ``geometry.yaw_of(q)``, deviates from ψ by
    atan(sin φ tan θ) when the drone is both rolled and pitched.)
    Rates: ωx = -ż_b·y_b, ωy = ż_b·x_b with ż_b = (j - (z_b·j) z_b)/c, and the exact
    ωz = (ωx (x_c·z_b) + ψ̇ (y_b·y_c)) / (x_c·x_b) (from ẏ_b·x_c = -y_b·ẋ_c), which is
    the usual ψ̇ z_w·z_b at zero pitch. q is continuous in time when ψ is. Valid for |θ| < 90°.
    """
    vx, vy = v[:, 0], v[:, 1]
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2] + GRAVITY
    if yaw_rate is None:
        yaw_rate = (vx * ay - vy * ax) / np.maximum(vx * vx + vy * vy, 1e-9)
    c = np.sqrt(ax * ax + ay * ay + az * az)
    a0, a3 = np.cos(0.5 * yaw), np.sin(0.5 * yaw)
    cy, sy = a0 * a0 - a3 * a3, 2.0 * a0 * a3
    # z_b in the yaw frame: (sin θ, -sin φ cos θ, cos φ cos θ).
    zx = (cy * ax + sy * ay) / c
    zy = (cy * ay - sy * ax) / c
    zz = az / c
    cth = np.sqrt(zy * zy + zz * zz)
    sth = zx
    sphi, cphi = -zy / cth, zz / cth
    ct = np.sqrt(0.5 * (1.0 + cth))
    st = sth / (2.0 * ct)
    cp = np.sqrt(0.5 * (1.0 + cphi))
    sp = sphi / (2.0 * cp)
    m0, m1, m2, m3 = a0 * cp, a0 * sp, a3 * sp, a3 * cp  # qz(ψ) ⊗ qx(φ)
    q = np.column_stack([m0 * ct - m2 * st, m1 * ct - m3 * st, m0 * st + m2 * ct, m3 * ct + m1 * st])
    # ż_b = (j - (z_b·j) z_b) / c, in the yaw frame.
    jx = cy * j[:, 0] + sy * j[:, 1]
    jy = cy * j[:, 1] - sy * j[:, 0]
    jz = j[:, 2]
    dot = zx * jx + zy * jy + zz * jz
    hx, hy, hz = (jx - dot * zx) / c, (jy - dot * zy) / c, (jz - dot * zz) / c
    # Body axes in the yaw frame: x_b = (cθ, sφ sθ, -cφ sθ), y_b = (0, cφ, sφ).
    wx = -(cphi * hy + sphi * hz)
    wy = cth * hx + sth * (sphi * hy - cphi * hz)
    wz = (wx * sth + yaw_rate * cphi) / cth
    return q, np.column_stack([wx, wy, wz]), c


# ---------------------------------------------------------------------------------------
# Minimum-snap piecewise polynomials (Hermite form: the unknowns are end derivatives)


def _hermite_matrices() -> tuple[np.ndarray, np.ndarray]:
    """B⁻¹ (coefficients from unit-interval end derivatives p, p', p'', p''' at s=0, 1) and
    the unit-interval snap cost M = B⁻ᵀ Q B⁻¹."""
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
    ∫|snap|² dt (durations in s)."""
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


# ---------------------------------------------------------------------------------------
# Racing line (per track) and lap shapes


@dataclass
class NominalPlan:
    """A track's optimised racing line, the base every lap's variation is added to.

    gate_offsets (N,2): crossing point (lateral, vertical) in each gate frame, m.
    gate_dirs (N,2): crossing direction as (yaw, pitch) deviation from the gate normal, rad.
    via_segments (V,): index of the segment (0 = lead-in, i = gate i-1 -> gate i) holding
    each via point, at half the segment's time; via_base (V,3) m world and via_normal
    (V,3) horizontal unit normal of the unoptimised line there; via_offsets (V,2) the
    optimised (horizontal, vertical) offsets from via_base, m. durations: time shares
    (sum 1) of the sub-segments in order. fastest_lap_time: the line's fastest feasible
    lap time, s.
    """

    track_name: str
    gate_offsets: np.ndarray
    gate_dirs: np.ndarray
    via_segments: np.ndarray
    via_base: np.ndarray
    via_normal: np.ndarray
    via_offsets: np.ndarray
    durations: np.ndarray
    fastest_lap_time: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        """Full-precision plain values (YAML writes floats by repr, which round-trips exactly)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = v.tolist() if isinstance(v, np.ndarray) else v
        return out

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> NominalPlan:
        arr = lambda k, w: np.asarray(d[k], dtype=float).reshape(-1, w)
        return cls(track_name=d["track_name"], gate_offsets=arr("gate_offsets", 2),
                   gate_dirs=arr("gate_dirs", 2), via_segments=np.asarray(d["via_segments"], dtype=int),
                   via_base=arr("via_base", 3), via_normal=arr("via_normal", 3),
                   via_offsets=arr("via_offsets", 2), durations=np.asarray(d["durations"], dtype=float),
                   fastest_lap_time=float(d["fastest_lap_time"]))


@dataclass
class _Shape:
    """A lap in normalised time (duration 1 s)."""

    breaks: np.ndarray
    coeffs: np.ndarray
    gate_idx: np.ndarray
    pack: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.pack = _derivative_pack(self.coeffs)

    @property
    def span(self) -> float:
        """Gate-0-to-last-gate share of the duration."""
        return float(self.breaks[self.gate_idx[-1]] - self.breaks[self.gate_idx[0]])

    def lap(self, lap_time: float, meta: dict | None = None) -> PolynomialLap:
        d = lap_time / self.span
        breaks = self.breaks * d
        coeffs = self.coeffs / (d ** np.arange(_NC))[None, :, None]
        return PolynomialLap(breaks, coeffs, breaks[self.gate_idx], meta)

    def dynamics(self, lap_time: float, n_samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Thrust (n,), body rates (n,3) and velocity (n,3) at uniform times of the scaled lap."""
        d = lap_time / self.span
        out = _eval_pack(self.breaks, self.pack, np.linspace(0.0, 1.0, n_samples))
        v, a, j = out[:, 3:6] / d, out[:, 6:9] / d**2, out[:, 9:12] / d**3
        _, omega, c = flat_to_attitude(v, a, j, np.arctan2(v[:, 1], v[:, 0]))
        return c, omega, v


def _max_offsets(track: Track, limits: Limits) -> np.ndarray:
    """(N,) largest crossing offset that keeps the clearance to the opening's edge, m."""
    return track.sizes / 2 - limits.clearance - 0.05


def _crossing_dirs(track: Track, dev: np.ndarray) -> np.ndarray:
    """Unit crossing directions (N,3) from (yaw, pitch) deviations (N,2) rad from the normals."""
    yaw, pitch = track.yaws + dev[:, 0], dev[:, 1]
    return np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=1)


def _build_shape(track: Track, params: LapParams, gate_offsets: np.ndarray, dirs: np.ndarray,
                 via_segments: np.ndarray, via_points: np.ndarray, durations: np.ndarray) -> _Shape:
    """Junctions start, gates (via points inside long segments), end; min-snap in normalised time."""
    cross = track.positions + gate_offsets[:, :1] * track.laterals + gate_offsets[:, 1:] * _E3
    juncs = [_Junction(cross[0] - params.lead_in * dirs[0], dirs[0], steady=True)]
    gate_idx = []
    vias = dict(zip(via_segments.tolist(), via_points, strict=True))
    for k in range(track.n_gates + 1):
        if k in vias:
            juncs.append(_Junction(vias[k], None))
        if k < track.n_gates:
            juncs.append(_Junction(cross[k], dirs[k]))
            gate_idx.append(len(juncs) - 1)
    juncs.append(_Junction(cross[-1] + params.lead_out * dirs[-1], dirs[-1], steady=True))
    durations = np.asarray(durations, dtype=float)
    durations = durations / durations.sum()
    coeffs = _min_snap(juncs, durations)
    return _Shape(np.concatenate([[0.0], np.cumsum(durations)]), coeffs, np.asarray(gate_idx))


def _split_durations(seg_durations: np.ndarray, via_segments: np.ndarray) -> np.ndarray:
    out = []
    for k, d in enumerate(seg_durations):
        out += [0.5 * d, 0.5 * d] if k in via_segments else [d]
    return np.asarray(out)


def _demand(c: np.ndarray, omega: np.ndarray, limits: Limits) -> np.ndarray:
    """Per-sample use of the dynamic limits (1 = at a limit)."""
    return np.maximum.reduce([c / limits.thrust_max, np.abs(omega).max(axis=1) / limits.rate_max,
                              np.linalg.norm(omega, axis=1) / limits.rate_norm_max])


def _dynamics_ok(shape: _Shape, lap_time: float, limits: Limits, rate_hz: float) -> bool:
    n = int(rate_hz * lap_time / shape.span) + 2
    c, omega, v = shape.dynamics(lap_time, n)
    return bool(np.all(_demand(c, omega, limits) <= 1.0) and c.min() >= limits.thrust_min
                and np.linalg.norm(v[:, :2], axis=1).min() >= limits.min_horizontal_speed)


def _fastest_lap_time(shape: _Shape, limits: Limits, rate_hz: float, guess: float) -> float:
    """Fastest dynamically feasible lap time of a shape (bisection, rounded up to 1 ms)."""
    lo, hi = 0.5 * guess, guess
    while not _dynamics_ok(shape, hi, limits, rate_hz):
        lo, hi = hi, hi * 1.25
        if hi > 20 * guess:
            raise RuntimeError("no dynamically feasible lap time (thrust_min or heading limit?)")
    while hi - lo > 2.5e-4:
        mid = 0.5 * (lo + hi)
        if _dynamics_ok(shape, mid, limits, rate_hz):
            hi = mid
        else:
            lo = mid
    return math.ceil(hi * 1000.0 - 1e-6) / 1000.0


def nominal_plan(track: Track, params: LapParams = LapParams(), limits: Limits = Limits()) -> NominalPlan:
    """Optimise a track's racing line for the lowest peak use of the dynamic limits.

    Variables: crossing offsets (inside the opening, leaving room for the per-lap
    variation), crossing directions (within ``max_crossing_yaw_deg`` / ``_pitch_deg`` of
    the normal), via-point offsets and the time allocation. Objective: a 16-norm of the
    demand (thrust and body rates relative to the limits) at a reference lap time,
    minimised by L-BFGS-B with finite differences (deterministic) in two rounds.
    """
    from scipy.optimize import minimize

    n = track.n_gates
    cross = track.positions
    pts = np.vstack([cross[0] - params.lead_in * track.normals[0], cross,
                     cross[-1] + params.lead_out * track.normals[-1]])
    chord = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    via_segments = np.array([k for k in range(1, n) if chord[k] >= params.via_min_length], dtype=int)
    seg0 = chord / chord.sum()
    # Via points start on the unoptimised line (gate centres, normals, chord-proportional times).
    plain = _build_shape(track, params, np.zeros((n, 2)), track.normals, np.zeros(0, int), np.zeros((0, 3)), seg0)
    mid = _eval_pack(plain.breaks, plain.pack, plain.breaks[via_segments] + 0.5 * seg0[via_segments])
    via_base = mid[:, 0:3].reshape(-1, 3)
    hn = np.stack([-mid[:, 4], mid[:, 3], np.zeros(len(mid))], axis=1).reshape(-1, 3)
    via_normal = hn / np.linalg.norm(hn, axis=1, keepdims=True)
    nv = len(via_segments)
    base_d = np.log(_split_durations(seg0, via_segments))
    guess = chord[1:-1].sum() / 10.0
    omax = np.maximum(_max_offsets(track, limits) - params.offset_max, 0.0)
    i_dir, i_via, i_dur = 2 * n, 4 * n, 4 * n + 2 * nv

    def unpack(x: np.ndarray) -> _Shape:
        vo = x[i_via:i_dur].reshape(nv, 2)
        vp = via_base + vo[:, :1] * via_normal + vo[:, 1:] * _E3
        return _build_shape(track, params, x[:i_dir].reshape(n, 2), _crossing_dirs(track, x[i_dir:i_via].reshape(n, 2)),
                            via_segments, vp, np.exp(base_d + x[i_dur:]))

    def cost(x: np.ndarray, lap_time: float) -> float:
        shape = unpack(x)
        c, omega, _ = shape.dynamics(lap_time, int(50 * lap_time / shape.span))
        d = _demand(c, omega, limits)
        return float(np.mean(d**16) ** (1 / 16)) + 1e-3 * float(np.mean(x * x))

    yaw_b, pitch_b = math.radians(params.max_crossing_yaw_deg), math.radians(params.max_crossing_pitch_deg)
    bounds = ([(-o, o) for o in omax for _ in range(2)] + [(-yaw_b, yaw_b), (-pitch_b, pitch_b)] * n
              + [(-3.0, 3.0), (-1.0, 1.0)] * nv + [(-0.7, 0.7)] * len(base_d))
    # Two rounds: at 85 % of the plain line's fastest lap time, then at the first
    # round's fastest lap time (the demand's peaks move with the speed).
    x = np.zeros(len(bounds))
    lap_time_ref = 0.85 * _fastest_lap_time(unpack(x), limits, 100.0, guess)
    for _ in range(2):
        res = minimize(cost, x, args=(lap_time_ref,), method="L-BFGS-B", bounds=bounds,
                       options={"maxiter": max(params.plan_max_iter // 2, 1), "eps": 1e-4})
        if res.fun < cost(x, lap_time_ref):
            x = res.x
        lap_time_ref = _fastest_lap_time(unpack(x), limits, 100.0, lap_time_ref)
    durations = np.exp(base_d + x[i_dur:])
    plan = NominalPlan(track.name, x[:i_dir].reshape(n, 2), x[i_dir:i_via].reshape(n, 2), via_segments,
                       via_base, via_normal, x[i_via:i_dur].reshape(nv, 2), durations / durations.sum())
    shape = _plan_shape(track, params, limits, plan)
    if not check_geometry(shape.lap(lap_time_ref), track, limits, params.check_rate_hz)[-1]:
        raise RuntimeError(f"the optimised racing line of track {track.name!r} violates the geometric limits")
    plan.fastest_lap_time = _fastest_lap_time(shape, limits, params.check_rate_hz, lap_time_ref)
    return plan


def _plan_shape(track: Track, params: LapParams, limits: Limits, plan: NominalPlan,
                draw: LapDraw | None = None, scale: float = 0.0) -> _Shape:
    """The plan's line plus ``scale`` × a lap's variation."""
    omax = _max_offsets(track, limits)[:, None]
    offsets, dev = plan.gate_offsets.copy(), plan.gate_dirs.copy()
    vo, durs = plan.via_offsets.copy(), plan.durations.copy()
    if draw is not None and scale > 0:
        offsets = np.clip(offsets + scale * draw.offsets, -omax, omax)
        dev = dev + scale * draw.dirs
        vo = vo + scale * draw.line
        durs = durs * draw.time_factors**scale
    vp = plan.via_base + vo[:, :1] * plan.via_normal + vo[:, 1:] * _E3
    return _build_shape(track, params, offsets, _crossing_dirs(track, dev), plan.via_segments, vp, durs)


@dataclass
class LapDraw:
    """One lap's random variation (see :class:`LapParams`)."""

    offsets: np.ndarray  # (N_gates, 2) lateral, vertical crossing offsets, m
    dirs: np.ndarray  # (N_gates, 2) yaw, pitch crossing-direction deviations, rad
    time_factors: np.ndarray  # (n_sub_segments,)
    line: np.ndarray  # (n_via, 2) horizontal, vertical via-point offsets, m


def draw_lap(rng: np.random.Generator, track: Track, plan: NominalPlan, params: LapParams) -> LapDraw:
    """Draw one lap's variation from ``rng`` (always in the same order)."""
    n = track.n_gates

    def clipped_normal(sigma: float, size: int) -> np.ndarray:
        return np.clip(rng.standard_normal(size), -2.0, 2.0) * sigma

    offsets = rng.uniform(-params.offset_max, params.offset_max, size=(n, 2))
    dirs = np.column_stack([clipped_normal(math.radians(params.dir_yaw_sigma_deg), n),
                            clipped_normal(math.radians(params.dir_pitch_sigma_deg), n)])
    time_factors = np.exp(clipped_normal(params.time_sigma, len(plan.durations)))
    nv = len(plan.via_segments)
    pts = np.vstack([track.positions[0] - params.lead_in * track.normals[0], track.positions])
    chord = np.linalg.norm(np.diff(pts, axis=0), axis=1)[plan.via_segments]
    line = np.column_stack([clipped_normal(params.line_lateral_sigma, nv) * chord,
                            clipped_normal(params.line_vertical_sigma, nv) * chord])
    # Close gates are flown as one manoeuvre along the racing line: any other variation
    # over a few metres needs an S-curve of tens of m/s². The second gate repeats the
    # first's offset variation and neither varies its direction.
    for i in range(1, n):
        if float(np.linalg.norm(track.positions[i] - track.positions[i - 1])) < params.via_min_length:
            offsets[i] = offsets[i - 1]
            dirs[i - 1] = dirs[i] = 0.0
    return LapDraw(offsets, dirs, time_factors, line)


def make_lap(track: Track, seed: int, target_lap_time: float, params: LapParams = LapParams(),
             limits: Limits = Limits(), plan: NominalPlan | None = None) -> PolynomialLap:
    """One pilot-like lap drawn from ``seed`` and flown in ``target_lap_time`` (s) if feasible.

    The variation is tried at the scales ``params.skill_scales`` (1 = as drawn, 0 = the
    optimised line); the first scale whose lap meets every limit at the target time is
    kept. If none does, the optimised line is slowed to its fastest feasible time.
    ``lap.meta``: seed, target_lap_time, lap_time (achieved), target_feasible, skill_scale.
    """
    plan = plan if plan is not None else nominal_plan(track, params, limits)
    draw = draw_lap(np.random.default_rng(seed), track, plan, params)
    chosen = None
    for scale in params.skill_scales:
        shape = _plan_shape(track, params, limits, plan, draw, scale)
        if not _dynamics_ok(shape, target_lap_time, limits, params.check_rate_hz):
            continue
        if check_geometry(shape.lap(target_lap_time), track, limits, params.check_rate_hz)[-1]:
            chosen = (scale, shape, float(target_lap_time))
            break
    if chosen is None:
        shape = _plan_shape(track, params, limits, plan)
        chosen = (0.0, shape, _fastest_lap_time(shape, limits, params.check_rate_hz, target_lap_time))
    scale, shape, achieved = chosen
    meta = {"seed": int(seed), "target_lap_time": float(target_lap_time), "lap_time": achieved,
            "target_feasible": achieved == float(target_lap_time), "skill_scale": float(scale),
            "generator_version": GENERATOR_VERSION}
    return shape.lap(achieved, meta)


# ---------------------------------------------------------------------------------------
# Feasibility


def _frame_boxes(track: Track, i: int) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (4, 3) of gate i's bars (top, bottom, left, right) in its frame, m."""
    h = track.sizes[i] / 2
    # Gate models scale with the opening (worlds/gate.urdf); keep the thicker bar.
    w = track.frame_width * max(1.0, track.sizes[i] / 2.5)
    lo = np.array([[-w / 2, -h - w, h], [-w / 2, -h - w, -h - w], [-w / 2, h, -h], [-w / 2, -h - w, -h]])
    hi = np.array([[w / 2, h + w, h + w], [w / 2, h + w, -h], [w / 2, h + w, h], [w / 2, -h, h]])
    return lo, hi


def frame_clearance(track: Track, p: np.ndarray) -> np.ndarray:
    """Distance (N,) m from world points p (N,3) to the nearest frame bar of any gate."""
    best = np.full(len(p), np.inf)
    for i in range(track.n_gates):
        local = track.to_gate_frame(i, p)
        lo, hi = _frame_boxes(track, i)
        d = np.maximum(np.maximum(lo[None] - local[:, None], local[:, None] - hi[None]), 0.0)
        best = np.minimum(best, np.sqrt(np.sum(d * d, axis=2)).min(axis=1))
    return best


def gate_crossings(lap: ReferenceLap, track: Track, rate_hz: float = 500.0) -> tuple[np.ndarray, np.ndarray]:
    """Crossing times (k,) s and crossing points in the gate frames (k, 3) m, gates in order.

    The rule of :class:`bulletrace.race.RaceMonitor`: gate-frame x goes from < 0 to ≥ 0
    with |y|, |z| < size/2, and only the next gate in order counts. Stops at the first
    gate not passed (then k < N_gates). Uses linear interpolation between samples.
    """
    t = lap.sample_times(rate_hz)
    p = lap.sample(t).p
    times, points = [], []
    start = 0
    for i in range(track.n_gates):
        local = track.to_gate_frame(i, p)
        x = local[:, 0]
        found = False
        for k in np.nonzero((x[start:-1] < 0) & (x[start + 1:] >= 0))[0] + start:
            s = -x[k] / (x[k + 1] - x[k])
            pt = local[k] + s * (local[k + 1] - local[k])
            if abs(pt[1]) < track.sizes[i] / 2 and abs(pt[2]) < track.sizes[i] / 2:
                times.append(t[k] + s * (t[k + 1] - t[k]))
                points.append(pt)
                start, found = k + 1, True
                break
        if not found:
            break
    return np.asarray(times), np.asarray(points).reshape(-1, 3)


def check_geometry(lap: ReferenceLap, track: Track, limits: Limits = Limits(),
                   rate_hz: float = 500.0) -> tuple[int, float, float, float, float, bool]:
    """(gates passed, min gate margin m, min frame clearance m, min arena margin m, z min m, ok)."""
    _, pts = gate_crossings(lap, track, rate_hz)
    sizes = track.sizes[: len(pts)]
    margin = float(np.min(sizes / 2 - np.abs(pts[:, 1:]).max(axis=1))) if len(pts) else -math.inf
    p = lap.sample(lap.sample_times(rate_hz)).p
    clear = float(frame_clearance(track, p).min())
    lo, hi = track.arena.low, track.arena.high
    arena = float(min(np.min(p[:, :2] - lo[:2]), np.min(hi - p)))
    zmin = float(p[:, 2].min())
    ok = (len(pts) == track.n_gates and margin >= limits.clearance and clear >= limits.clearance
          and arena >= limits.arena_margin and zmin >= limits.z_min)
    return len(pts), margin, clear, arena, zmin, ok


def check_feasibility(lap: ReferenceLap, track: Track, limits: Limits = Limits(),
                      rate_hz: float = 500.0) -> FeasibilityReport:
    """Measure a lap against the limits: thrust, body rates, gates, clearance, arena, floor."""
    s = lap.sample(lap.sample_times(rate_hz))
    cmax, cmin = float(s.thrust.max()), float(s.thrust.min())
    wmax = np.abs(s.omega).max(axis=0)
    wnorm = float(np.linalg.norm(s.omega, axis=1).max())
    hmin = float(np.linalg.norm(s.v[:, :2], axis=1).min())
    n_passed, margin, clear, arena, zmin, geo_ok = check_geometry(lap, track, limits, rate_hz)
    times, _ = gate_crossings(lap, track, rate_hz)
    angle = 0.0
    if len(times):
        vg = lap.sample(times).v
        cosang = np.sum(vg * track.normals[: len(times)], axis=1) / np.linalg.norm(vg, axis=1)
        angle = float(np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0))).max())
    checks = [
        (cmax <= limits.thrust_max, f"thrust {cmax:.2f} > {limits.thrust_max:.2f} m/s²"),
        (cmin >= limits.thrust_min, f"thrust {cmin:.2f} < {limits.thrust_min:.2f} m/s²"),
        (bool(np.all(wmax <= limits.rate_max)), f"body rate {wmax.max():.2f} > {limits.rate_max:.2f} rad/s"),
        (wnorm <= limits.rate_norm_max, f"body-rate norm {wnorm:.2f} > {limits.rate_norm_max:.2f} rad/s"),
        (hmin >= limits.min_horizontal_speed, f"horizontal speed {hmin:.2f} < {limits.min_horizontal_speed} m/s"),
    ]
    dyn_ok = all(ok for ok, _ in checks)
    checks += [
        (n_passed == track.n_gates, f"passes only {n_passed} of {track.n_gates} gates in order"),
        (margin >= limits.clearance, f"crossing {margin:.2f} m from the opening's edge < {limits.clearance} m"),
        (clear >= limits.clearance, f"frame clearance {clear:.2f} m < {limits.clearance} m"),
        (arena >= limits.arena_margin, f"arena margin {arena:.2f} m < {limits.arena_margin} m"),
        (zmin >= limits.z_min, f"altitude {zmin:.2f} m < {limits.z_min} m"),
    ]
    return FeasibilityReport(
        thrust_max=cmax, thrust_min=cmin, rate_max=wmax, rate_norm_max=wnorm,
        speed_max=float(np.linalg.norm(s.v, axis=1).max()), min_horizontal_speed=hmin,
        gates_passed=n_passed, min_gate_margin=margin, max_crossing_angle_deg=angle,
        min_frame_clearance=clear, min_arena_margin=arena, z_min=zmin, dynamics_ok=dyn_ok,
        geometry_ok=geo_ok, violations=[msg for ok, msg in checks if not ok])


# ---------------------------------------------------------------------------------------
# Lap sets: targets, generation, storage


def quantile_matched_times(median: float, low: float, high: float, n: int, gamma: float = 2.0,
                           gap: float = 0.02) -> np.ndarray:
    """n sorted lap times (s, 0.01 s steps) with exactly this median, min and max.

    Each half spreads from the median to its extreme as ((k/h)^gamma), i.e. dense near
    the median with tails, like laps chosen within one IQR of a group median.
    """
    if n < 1:
        return np.zeros(0)
    if n == 1:
        return np.array([round(median, 2)])
    h = n // 2
    if n % 2:
        u = (np.arange(1, h + 1) / h) ** gamma
        lower = median - (median - low) * u[::-1]
        upper = median + (high - median) * u
        out = np.concatenate([lower, [median], upper])
    else:
        u = (np.arange(h) / max(h - 1, 1)) ** gamma
        lower = median - gap - (median - gap - low) * u[::-1]
        upper = median + gap + (high - median - gap) * u
        out = np.concatenate([lower, upper])
    return np.round(out, 2)


def default_target_times(track: Track, plan: NominalPlan, split_sizes: dict[str, int],
                         headroom: float = 1.08) -> dict[str, np.ndarray]:
    """Target lap times (s) per split: the paper's statistics on the flat track; elsewhere
    the same shape scaled so the fastest target is ``headroom`` × the racing line's fastest."""
    stats = {name: PAPER_LAP_STATS.get(name, PAPER_LAP_STATS["test"]) for name in split_sizes}
    out = {name: quantile_matched_times(s["median"], s["min"], s["max"], split_sizes[name])
           for name, s in stats.items()}
    if track.name != "flat":
        fastest_paper = min(s["min"] for s in stats.values())
        k = headroom * plan.fastest_lap_time / fastest_paper
        out = {name: np.round(v * k, 3) for name, v in out.items()}
    return out


def lap_seed(seed: int, split_no: int, index: int) -> int:
    """The seed of lap ``index`` of the ``split_no``-th split of a set generated from ``seed``."""
    return int(np.random.SeedSequence([seed, split_no, index]).generate_state(1)[0])


@dataclass
class GeneratedLap:
    """One generated lap with its bookkeeping (times in s)."""

    name: str  # file stem, e.g. "train_03"
    split: str
    index: int
    seed: int
    target_lap_time: float
    lap: PolynomialLap
    report: FeasibilityReport

    @property
    def lap_time(self) -> float:
        return float(self.lap.meta["lap_time"])

    def record(self) -> dict[str, Any]:
        """The lap's manifest entry."""
        return {"file": f"{self.name}.csv", "split": self.split, "index": self.index, "seed": self.seed,
                "target_lap_time": float(self.target_lap_time), "lap_time": round(self.lap_time, 6),
                "target_feasible": bool(self.lap.meta["target_feasible"]),
                "skill_scale": float(self.lap.meta["skill_scale"]), "duration": round(self.lap.duration, 6),
                "gate_times": [round(float(t), 6) for t in self.lap.gate_times],
                "feasibility": self.report.as_dict()}


def _as_track(track: Track | str | Path) -> Track:
    return track if isinstance(track, Track) else load_track(track)


def generate_laps(track: Track | str, split_sizes: dict[str, int] | None = None, seed: int = 0,
                  target_times: dict[str, Sequence[float]] | None = None, params: LapParams = LapParams(),
                  limits: Limits = Limits(), plan: NominalPlan | None = None) -> list[GeneratedLap]:
    """Generate the laps of every split (default 18 train + 18 test) from ``seed``.

    Lap seeds are :func:`lap_seed` (seed, split number, index); the targets of a split
    (default :func:`default_target_times`) are assigned to its laps in an order shuffled
    by ``numpy.random.default_rng([seed, 1000 + split number])``.
    """
    track = _as_track(track)
    split_sizes = dict(split_sizes or {"train": 18, "test": 18})
    plan = plan if plan is not None else nominal_plan(track, params, limits)
    targets = target_times if target_times is not None else default_target_times(track, plan, split_sizes)
    laps = []
    for split_no, (split, n) in enumerate(split_sizes.items()):
        tt = np.asarray(targets[split], dtype=float)
        if len(tt) != n:
            raise ValueError(f"split {split!r}: {n} laps but {len(tt)} target times")
        order = np.random.default_rng([seed, 1000 + split_no]).permutation(n)
        for i in range(n):
            s = lap_seed(seed, split_no, i)
            target = float(tt[order[i]])
            lap = make_lap(track, s, target, params, limits, plan)
            laps.append(GeneratedLap(f"{split}_{i:02d}", split, i, s, target, lap,
                                     check_feasibility(lap, track, limits, params.check_rate_hz)))
    return laps


def _track_file(track: Track) -> str:
    p = Path(track.source)
    try:
        return str(p.resolve().relative_to(WORLDS_DIR.parent))
    except ValueError:
        return str(p)


def write_laps(out_dir: str | Path, laps: Sequence[GeneratedLap], track: Track, plan: NominalPlan,
               params: LapParams = LapParams(), limits: Limits = Limits(), seed: int = 0) -> Path:
    """Write ``<name>.csv`` per lap and ``manifest.yaml`` into ``out_dir``; returns the manifest path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for g in laps:
        g.lap.to_csv(out / f"{g.name}.csv", params.rate_hz)
    splits: dict[str, int] = {}
    for g in laps:
        splits[g.split] = splits.get(g.split, 0) + 1
    manifest = {
        "generator": "bulletrace.trajectory", "generator_version": GENERATOR_VERSION,
        "track": track.name, "track_file": _track_file(track), "seed": int(seed), "splits": splits,
        "lap_time_definition": LAP_TIME_DEFINITION, "columns": list(CSV_COLUMNS), "rate_hz": params.rate_hz,
        "float_format": CSV_FLOAT_FORMAT,
        "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(params).items()},
        "limits": dataclasses.asdict(limits), "nominal_plan": plan.to_dict(),
        "laps": [g.record() for g in laps],
    }
    path = out / "manifest.yaml"
    path.write_text(yaml.safe_dump(manifest, sort_keys=False, default_flow_style=None, width=100))
    return path


def read_manifest(path: str | Path) -> dict[str, Any]:
    """A lap set's manifest (``manifest.yaml`` or the folder holding it)."""
    p = Path(path)
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    return yaml.load((p / "manifest.yaml" if p.is_dir() else p).read_text(), Loader=loader)


def _manifest_setup(manifest: dict[str, Any]) -> tuple[LapParams, Limits, NominalPlan]:
    pd = dict(manifest["params"])
    pd["skill_scales"] = tuple(pd["skill_scales"])
    return LapParams(**pd), Limits(**manifest["limits"]), NominalPlan.from_dict(manifest["nominal_plan"])


def regenerate_lap(lap_dir: str | Path, name: str, track: Track | None = None) -> str:
    """Regenerate one stored lap's CSV text from its seed, target, and the manifest's
    plan and parameters (equal to the stored file within :func:`compare_lap_csv`'s tolerance;
    byte-identical on the same CPU and BLAS build)."""
    manifest = read_manifest(lap_dir)
    entry = next(e for e in manifest["laps"] if e["file"] in (name, f"{name}.csv"))
    params, limits, plan = _manifest_setup(manifest)
    track = track if track is not None else load_track(WORLDS_DIR.parent / manifest["track_file"])
    lap = make_lap(track, entry["seed"], entry["target_lap_time"], params, limits, plan)
    return lap.to_csv(None, params.rate_hz)


# Regenerated laps equal the stored ones to within |a - b| <= atol + rtol |b| (b = stored),
# not byte for byte: the minimum-snap block solve amplifies last-bit differences between
# BLAS kernels (CPU models, OpenBLAS builds) to ~1e-8, and the CSV keeps 9 significant
# digits, so ~10 % of the printed values may differ in their last digit on another CPU.
# The tolerance sits well above that and well below 1e-4 for every stored value (|x| < 100).
REGENERATION_RTOL = 1e-6
REGENERATION_ATOL = 1e-6


@dataclass
class LapCsvDifference:
    """How two lap CSV texts differ numerically (:func:`compare_lap_csv`)."""

    columns: list[str]  # header of the reference text
    rows: int  # data rows compared
    max_abs: dict[str, float]  # largest |a - b| per column
    max_excess: float  # largest |a - b| / (atol + rtol |b|): within tolerance while <= 1
    n_over: int  # values outside the tolerance
    worst: tuple[int, str] | None  # (data row from 0, column) of max_excess
    problems: list[str] = field(default_factory=list)  # header or shape mismatches, values out of tolerance

    @property
    def ok(self) -> bool:
        return not self.problems


def compare_lap_csv(text: str, reference: str, rtol: float = REGENERATION_RTOL,
                    atol: float = REGENERATION_ATOL) -> LapCsvDifference:
    """Compare lap CSV ``text`` (e.g. :func:`regenerate_lap`'s) with ``reference`` (the stored file).

    Same header and shape required; every value must satisfy ``|a - b| <= atol + rtol |b|``
    (b from ``reference``; NaN never matches).
    """
    heads = [t.split("\n", 1)[0].strip().split(",") for t in (text, reference)]
    data = [np.loadtxt(io.StringIO(t), delimiter=",", skiprows=1, ndmin=2) for t in (text, reference)]
    cols = heads[1]
    problems = []
    if heads[0] != heads[1]:
        problems.append(f"columns {heads[0]} != {heads[1]}")
    if data[0].shape != data[1].shape:
        problems.append(f"shape {data[0].shape} != {data[1].shape}")
    if problems:
        return LapCsvDifference(cols, 0, {}, math.inf, 0, None, problems)
    a, b = data
    diff = np.abs(a - b)
    excess = np.where(np.isnan(diff), np.inf, diff / (atol + rtol * np.abs(b)))
    max_abs = {c: float(np.nan_to_num(diff[:, k], nan=np.inf).max(initial=0.0)) for k, c in enumerate(cols)}
    over = excess > 1.0
    worst = None
    if excess.size:
        r, k = np.unravel_index(int(np.argmax(excess)), excess.shape)
        worst = (int(r), cols[k])
    n_over = int(over.sum())
    if n_over:
        r, c = worst
        problems.append(f"{n_over} values outside atol {atol:g} + rtol {rtol:g}; worst row {r} column {c}: "
                        f"{a[r, cols.index(c)]!r} vs {b[r, cols.index(c)]!r}")
    return LapCsvDifference(cols, int(a.shape[0]), max_abs, float(excess.max(initial=0.0)), n_over, worst,
                            problems)


def load_lap(path: str | Path, track: Track | None = None) -> SampledLap:
    """Read a reference lap (or a pilot's flight log) in the documented CSV layout.

    Required columns: t, px, py, pz, qw, qx, qy, qz (any order, header row first);
    missing v, a (finite differences of p, v), ω (from q̇) and c ((a + g e3)·z_b) are
    derived. Gate times: crossings of ``track``'s gates if given, else the
    ``manifest.yaml`` entry next to the file, else unknown (empty).
    """
    path = Path(path)
    with path.open() as f:
        header = [h.strip() for h in f.readline().split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    col = {name: i for i, name in enumerate(header)}
    missing = [c for c in ("t", "px", "py", "pz", "qw", "qx", "qy", "qz") if c not in col]
    if missing:
        raise ValueError(f"{path}: missing columns {missing} (have {header})")
    get = lambda names: data[:, [col[n] for n in names]]
    has = lambda names: all(n in col for n in names)
    t = data[:, col["t"]]
    p = get(("px", "py", "pz"))
    q = _sign_continuous(get(("qw", "qx", "qy", "qz")))
    v = get(("vx", "vy", "vz")) if has(("vx", "vy", "vz")) else np.gradient(p, t, axis=0)
    a = get(("ax", "ay", "az")) if has(("ax", "ay", "az")) else np.gradient(v, t, axis=0)
    if has(("wx", "wy", "wz")):
        omega = get(("wx", "wy", "wz"))
    else:  # ω = 2 vec(q* ⊗ q̇)
        w, x, y, z = q.T
        dw, dx, dy, dz = np.gradient(q, t, axis=0).T
        omega = 2 * np.stack([w * dx - x * dw - y * dz + z * dy,
                              w * dy + x * dz - y * dw - z * dx,
                              w * dz - x * dy + y * dx - z * dw], axis=1)
    if "c" in col:
        thrust = data[:, col["c"]]
    else:
        w, x, y, z = q.T
        zb = np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=1)
        thrust = np.sum((a + GRAVITY * _E3) * zb, axis=1)
    meta: dict[str, Any] = {"source": str(path)}
    gate_times = None
    manifest_path = path.parent / "manifest.yaml"
    if manifest_path.exists():
        entry = next((e for e in read_manifest(manifest_path).get("laps", []) if e.get("file") == path.name), None)
        if entry is not None:
            meta.update(entry)
            gate_times = np.asarray(entry.get("gate_times", []), dtype=float)
    lap = SampledLap(t, p, q, v, a, omega, thrust, gate_times, meta)
    if track is not None:
        lap.gate_times = gate_crossings(lap, track)[0]
    return lap


@dataclass
class RegenerateReport:
    """What :func:`regenerate` built: one row per lap, the plan's fastest time, the runtime."""

    track: str
    out_dir: Path
    rows: list[dict[str, Any]]
    fastest_lap_time: float  # s, the optimised racing line
    runtime_s: float
    all_feasible: bool  # every lap meets every limit (at its achieved lap time)

    def table(self) -> str:
        """Target vs achieved lap times and the feasibility maxima, as fixed-width text."""
        head = (f"{'lap':9s} {'seed':>10s} {'target':>7s} {'achieved':>8s} {'skill':>5s} {'c_max':>6s} "
                f"{'|wx|':>5s} {'|wy|':>5s} {'|wz|':>5s} {'|w|':>5s} {'v_max':>5s} {'clear':>5s} "
                f"{'gate':>5s} {'ok':>3s}")
        lines = [head]
        for r in self.rows:
            f = r["feasibility"]
            lines.append(
                f"{r['file'][:-4]:9s} {r['seed']:>10d} {r['target_lap_time']:7.2f} {r['lap_time']:8.3f} "
                f"{r['skill_scale']:5.2f} {f['thrust_max']:6.2f} {f['rate_max'][0]:5.2f} {f['rate_max'][1]:5.2f} "
                f"{f['rate_max'][2]:5.2f} {f['rate_norm_max']:5.2f} {f['speed_max']:5.1f} "
                f"{f['min_frame_clearance']:5.2f} {f['min_gate_margin']:5.2f} {'yes' if f['ok'] else 'NO':>3s}")
        return "\n".join(lines)


def regenerate(track_name: str = "flat", out_dir: str | Path | None = None, seed: int = 0,
               split_sizes: dict[str, int] | None = None, params: LapParams = LapParams(),
               limits: Limits = Limits(), replan: bool = False) -> RegenerateReport:
    """Build, check and write a track's lap set (default ``worlds/laps/<track>/``).

    The racing line is an optimisation result: it is reused from an existing manifest
    in ``out_dir`` made with the same generator version, parameters and limits, unless
    ``replan`` (or there is none); the laps then equal the stored ones numerically (to ~1e-7;
byte-identical on the same CPU and BLAS build).
    """
    t_start = time.perf_counter()
    track = load_track(track_name)
    out = Path(out_dir) if out_dir is not None else LAPS_DIR / track.name
    plan = None
    if not replan and (out / "manifest.yaml").exists():
        old = read_manifest(out)
        try:
            p_old, l_old, plan_old = _manifest_setup(old)
        except (KeyError, TypeError, ValueError):
            p_old = None
        if (p_old == params and l_old == limits and old.get("generator_version") == GENERATOR_VERSION
                and plan_old.track_name == track.name and len(plan_old.gate_offsets) == track.n_gates):
            plan = plan_old
    if plan is None:
        plan = nominal_plan(track, params, limits)
    laps = generate_laps(track, split_sizes, seed, None, params, limits, plan)
    write_laps(out, laps, track, plan, params, limits, seed)
    rows = [g.record() for g in laps]
    return RegenerateReport(track.name, out, rows, plan.fastest_lap_time, time.perf_counter() - t_start,
                            all(g.report.ok for g in laps))
