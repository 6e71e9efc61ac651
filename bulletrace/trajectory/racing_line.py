"""A track's racing line (the nominal plan) and lap shapes built from it by minimum snap."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bulletrace.sim.track import Track
from bulletrace.trajectory.feasibility import check_geometry
from bulletrace.trajectory.flatness import flat_to_attitude
from bulletrace.trajectory.lap import PolynomialLap
from bulletrace.trajectory.minsnap import _NC, _derivative_pack, _eval_pack, _Junction, _min_snap
from bulletrace.trajectory.params import LapParams, Limits

_E3 = np.array([0.0, 0.0, 1.0])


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
        """The plan from its manifest mapping (:meth:`to_dict`)."""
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


class InfeasibleLapError(RuntimeError, ValueError):
    """No lap time makes a line meet the dynamic limits; the message names the limit and the gate.
    A ValueError too: a track or lap time a user gave that cannot be flown.
    """


def binding_limit(shape: _Shape, lap_time: float, limits: Limits, rate_hz: float) -> str:
    """The dynamic limit a line flown in ``lap_time`` (s) misses most, and where (the nearest gate,
    0-based, in flight order): e.g. ``horizontal speed 1.2 m/s under min_horizontal_speed 2 m/s
    before gate 2``; '' when every limit is met.
    """
    n = int(rate_hz * lap_time / shape.span) + 2
    c, omega, v = shape.dynamics(lap_time, n)
    speed = np.linalg.norm(v[:, :2], axis=1)
    rate = np.abs(omega).max(axis=1)
    checks = [  # (relative miss per sample, what it is)
        (c / limits.thrust_max - 1, lambda k: f"collective thrust {c[k]:.1f} m/s² over thrust_max "
                                              f"{limits.thrust_max:g}"),
        ((limits.thrust_min - c) / max(limits.thrust_min, 1e-9), lambda k: f"collective thrust {c[k]:.2f} m/s² "
                                                                          f"under thrust_min {limits.thrust_min:g}"),
        (rate / limits.rate_max - 1, lambda k: f"body rate {rate[k]:.1f} rad/s over rate_max {limits.rate_max:g}"),
        (np.linalg.norm(omega, axis=1) / limits.rate_norm_max - 1,
         lambda k: f"body-rate norm {np.linalg.norm(omega[k]):.1f} rad/s over rate_norm_max {limits.rate_norm_max:g}"),
        ((limits.min_horizontal_speed - speed) / max(limits.min_horizontal_speed, 1e-9),
         lambda k: f"horizontal speed {speed[k]:.2f} m/s under min_horizontal_speed {limits.min_horizontal_speed:g} "
                   "(the heading follows the velocity)"),
    ]
    miss, (say, k) = max(((float(m.max()), (say, int(np.argmax(m)))) for m, say in checks), key=lambda x: x[0])
    if miss <= 0:
        return ""
    describe = say(k)
    s = k / max(n - 1, 1)  # normalised time of the worst sample
    gates = shape.breaks[shape.gate_idx]
    i = int(np.argmin(np.abs(gates - s)))
    where = f"at gate {i}" if abs(gates[i] - s) < 0.02 * shape.span / max(len(gates), 1) else \
        (f"before gate {i}" if s < gates[i] else f"after gate {i}")
    return f"{describe} {where}"


def _fastest_lap_time(shape: _Shape, limits: Limits, rate_hz: float, guess: float) -> float:
    """Fastest dynamically feasible lap time of a shape (bisection, rounded up to 1 ms);
    :class:`InfeasibleLapError` naming the binding limit and gate when slowing down does not help.
    """
    lo, hi = 0.5 * guess, guess
    while not _dynamics_ok(shape, hi, limits, rate_hz):
        lo, hi = hi, hi * 1.25
        if hi > 20 * guess:
            first, last = binding_limit(shape, guess, limits, rate_hz), binding_limit(shape, lo, limits, rate_hz)
            raise InfeasibleLapError(f"no dynamically feasible lap time: flown in {guess:.2f} s, {first}; "
                                     f"still at {lo:.1f} s, {last}")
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
