"""Lap generation: per-lap variation, pilot-like laps at target times, seeds and lap sets."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.sim.track import Track, load_track
from bulletrace.trajectory.feasibility import FeasibilityReport, check_feasibility, check_geometry
from bulletrace.trajectory.lap import PolynomialLap
from bulletrace.trajectory.params import LapParams, Limits
from bulletrace.trajectory.racing_line import (
    InfeasibleLapError,
    LapDraw,
    NominalPlan,
    _dynamics_ok,
    _fastest_lap_time,
    _plan_shape,
    nominal_plan,
)

GENERATOR_VERSION = "1"

# Pfeiffer et al. 2022: lap times of the 36 selected human laps on the flat track, s.
PAPER_LAP_STATS = {"train": {"median": 11.69, "min": 10.79, "max": 14.46},
                   "test": {"median": 11.83, "min": 11.05, "max": 14.91}}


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
        try:
            chosen = (0.0, shape, _fastest_lap_time(shape, limits, params.check_rate_hz, target_lap_time))
        except InfeasibleLapError as e:
            raise InfeasibleLapError(f"{track.source}: the lap of seed {seed} (target {target_lap_time:.2f} s) "
                                     f"cannot be flown: {e}") from None
    scale, shape, achieved = chosen
    meta = {"seed": int(seed), "target_lap_time": float(target_lap_time), "lap_time": achieved,
            "target_feasible": achieved == float(target_lap_time), "skill_scale": float(scale),
            "generator_version": GENERATOR_VERSION}
    return shape.lap(achieved, meta)


def quantile_matched_times(median: float, low: float, high: float, n: int, gamma: float = 2.0,
                           gap: float = 0.02) -> np.ndarray:
    """N sorted lap times (s, 0.01 s steps) with exactly this median, min and max.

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
                         headroom: float = 1.08, median: float | None = None) -> dict[str, np.ndarray]:
    """Target lap times (s) per split: the paper's statistics on the flat track; elsewhere
    the same shape scaled so the fastest target is ``headroom`` × the racing line's fastest.
    With ``median`` (s): the paper's shape scaled so the training split's median is ``median``
    (each split keeps its spread: min 0.92×, max 1.24× the training median).
    """
    stats = {name: PAPER_LAP_STATS.get(name, PAPER_LAP_STATS["test"]) for name in split_sizes}
    out = {name: quantile_matched_times(s["median"], s["min"], s["max"], split_sizes[name])
           for name, s in stats.items()}
    if median is not None:
        k = median / PAPER_LAP_STATS["train"]["median"]
        out = {name: np.round(v * k, 3) for name, v in out.items()}
    elif track.name != "flat":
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
        """The lap's achieved lap time, s."""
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
                  target_times: Mapping[str, Sequence[float] | np.ndarray] | None = None,
                  params: LapParams = LapParams(),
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
