"""Feasibility of a reference lap: dynamic limits, gates passed in order, clearances, arena."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bulletrace.sim.race import race_gates, segment_crossing
from bulletrace.sim.track import Track
from bulletrace.trajectory.lap import ReferenceLap
from bulletrace.trajectory.params import Limits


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
        """Whether every limit holds (no violation)."""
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
    """Crossing times (k,) s and crossing points in the gate frames (k, 3) m (x = 0), gates in order.

    The rule of :class:`bulletrace.sim.race.RaceMonitor` (:func:`bulletrace.sim.race.segment_crossing`)
    applied to the straight segments between samples at ``rate_hz``: gate-frame x goes from
    < 0 to ≥ 0 with |y|, |z| < size/2 at the crossing, and only the next gate in order
    counts. Stops at the first gate not passed (then k < N_gates).
    """
    t = lap.sample_times(rate_hz)
    p = lap.sample(t).p
    gates = race_gates(track)
    times, points = [], []
    start = 0
    for gate in gates:
        (gx, gy, gz), (nx, ny, nz), _, _ = gate
        # The rule's plane test, vectorised with the same arithmetic, picks the candidate segments.
        x = (p[:, 0] - gx) * nx + (p[:, 1] - gy) * ny + (p[:, 2] - gz) * nz
        found = False
        for k in np.nonzero((x[start:-1] < 0) & (x[start + 1:] >= 0))[0] + start:
            hit = segment_crossing(gate, p[k], p[k + 1])
            if hit is not None:
                s, lateral, up = hit
                times.append(t[k] + s * (t[k + 1] - t[k]))
                points.append((0.0, lateral, up))
                start, found = int(k) + 1, True
                break
        if not found:
            break
    return np.asarray(times), np.asarray(points, dtype=float).reshape(-1, 3)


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
