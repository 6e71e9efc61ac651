"""Seeded random race tracks: gates along a loop or a figure-eight, validated and lap-feasible.

:func:`generate_track` (config, seed) draws, from ``numpy.random.default_rng(seed)``:

- a path around the arena's centre — ``loop``: an ellipse; ``figure_eight``: the
  lemniscate x = A sin θ, y = B sin 2θ — with semi-axes ``extent`` × (arena half size
  − ``wall_margin``), the extent uniform in ``extent_range`` and the direction of travel
  (clockwise or not) at random;
- N gates at evenly spaced path parameters θ_i = 2π i / N + θ_0 with a uniform jitter of
  ± ``angle_jitter`` × 2π / N (and, for the figure-eight, kept ``crossing_clearance`` rad
  of θ away from the self-crossing at θ = 0 and π), radially scaled by a factor uniform in
  [1 − ``radial_jitter``, 1];
- each gate's centre height uniform in ``height_range`` and opening uniform in
  ``size_range`` (m), its yaw along the direction of travel: the heading of the chord
  from the previous gate to the next one (deg, as in the track files);
- the start 5 m behind gate 0 along its normal, 0.6 m above the floor, facing gate 0.

A draw is kept when (i) every pair of gate centres is at least ``min_spacing`` apart
(m, horizontal distance), (ii) the track passes :mod:`bulletrace.sim.track`'s validation
(frames in the arena, no overlapping frames, a clear start) and (iii) the lap generator
(:func:`bulletrace.trajectory.nominal_plan` + :func:`~bulletrace.trajectory.make_lap`)
gives a lap that :func:`~bulletrace.trajectory.check_feasibility` passes. Otherwise the
next draw from the same generator is tried, at most ``max_attempts`` times; then a
``RuntimeError`` lists why the attempts failed. Same config + seed -> the same track.

Positions are rounded to mm (yaw to 0.01°, sizes to cm) before validation, so the written file is
exactly the checked track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from bulletrace.config import ConfigError, from_mapping, load_yaml, to_mapping
from bulletrace.sim.track import MAX_GATES, ArenaSpec, GateSpec, SceneryConfig, StartSpec, Track, TrackSpec, load_track
from bulletrace.trajectory import (
    FeasibilityReport,
    LapParams,
    Limits,
    NominalPlan,
    PolynomialLap,
    check_feasibility,
    generate_laps,
    make_lap,
    nominal_plan,
    write_laps,
)

ROUND_DIGITS = 3  # decimals of written positions (mm); yaw (deg) and sizes (m) get 2
START_BEHIND = 5.0  # m behind gate 0
START_HEIGHT = 0.6  # m above the floor
DEFAULT_LIMITS = Limits()


@dataclass
class TrackGenConfig:
    """How random tracks are drawn (lengths m, angles as named); see the module docstring."""

    n_gates: int = 10
    shape: Literal["loop", "figure_eight"] = "loop"
    arena: ArenaSpec = field(default_factory=ArenaSpec)
    wall_margin: float = 4.0  # m, path semi-axes = extent × (arena half size − this)
    extent_range: tuple[float, float] = (0.75, 1.0)
    min_spacing: float = 6.0  # m, horizontal, between any two gate centres
    height_range: tuple[float, float] = (2.0, 4.0)  # m, gate centre z
    size_range: tuple[float, float] = (2.0, 3.0)  # m, square inner opening
    frame_width: float = 0.2  # m
    angle_jitter: float = 0.25  # × the even spacing 2π / N of the path parameter
    radial_jitter: float = 0.2  # fraction of the semi-axes
    crossing_clearance: float = 0.3  # rad of path parameter kept clear of the figure-eight's crossing
    max_attempts: int = 30
    lap_time_factor: float = 1.1  # feasibility lap target = factor × the racing line's fastest lap time
    plan_max_iter: int = 20  # racing-line optimisation iterations for the feasibility lap
    scenery_props: int = 24

    def validate(self, source: str = "<TrackGenConfig>", prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first setting out of range."""
        def bad(name: str, expected: str, got) -> ConfigError:
            return ConfigError(source, prefix + name, expected, got)

        def finite(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        n = self.n_gates
        if not (isinstance(n, int) and not isinstance(n, bool) and 3 <= n <= MAX_GATES):
            raise bad("n_gates", f"an integer in [3, {MAX_GATES}]", self.n_gates)
        if self.shape not in ("loop", "figure_eight"):
            raise bad("shape", "'loop' or 'figure_eight'", self.shape)
        self.arena.validate(source, prefix + "arena.")
        self._check_numbers(bad, finite)
        z0, z1 = self.arena.z
        reach = self.size_range[1] / 2 + self.frame_width
        if not (self.height_range[0] - reach > z0 and self.height_range[1] + reach < z1):
            raise bad("height_range", f"gate centre heights whose largest frames (half height {reach:g} m) fit "
                                      f"between the floor z = {z0:g} and the ceiling z = {z1:g}",
                      list(self.height_range))
        ax, ay = self._semi_axes(1.0)
        if not (ax > 0 and ay > 0):
            raise bad("wall_margin", "a margin smaller than half of the arena's x and y sizes", self.wall_margin)
        # The path at its smallest (extent low, full radial jitter) must hold N gates min_spacing apart.
        e = self.extent_range[0] * (1 - self.radial_jitter)
        perimeter = math.pi * (3 * (ax + ay) - math.sqrt((3 * ax + ay) * (ax + 3 * ay)))  # Ramanujan
        if self.shape == "figure_eight":
            perimeter *= 1.2  # the lemniscate is longer than the ellipse of the same semi-axes
        if not e * perimeter >= self.n_gates * self.min_spacing:
            raise bad("min_spacing", f"a spacing for which {self.n_gates} gates fit along a path of "
                                     f"{e * perimeter:.1f} m (the smallest path in this arena)", self.min_spacing)

    def _check_numbers(self, bad: Any, finite: Any) -> None:
        """The ranges, positive sizes, jitters and counts (ConfigError from ``bad`` for the first wrong one)."""
        for name, lo_min, hi_max in (("extent_range", 0.0, 1.0), ("height_range", None, None),
                                     ("size_range", 0.0, None)):
            lo, hi = getattr(self, name)
            if not (finite(lo) and finite(hi) and lo <= hi and (lo_min is None or lo > lo_min)
                    and (hi_max is None or hi <= hi_max)):
                rng = {"extent_range": "[low, high] with 0 < low <= high <= 1",
                       "height_range": "[low, high] in metres with low <= high",
                       "size_range": "[low, high] in metres with 0 < low <= high"}[name]
                raise bad(name, rng, [lo, hi])
        for name in ("wall_margin", "min_spacing", "frame_width", "lap_time_factor"):
            v = getattr(self, name)
            if not (finite(v) and v > 0):
                raise bad(name, "a finite number > 0", v)
        if self.lap_time_factor < 1.0:
            raise bad("lap_time_factor", "a factor >= 1 (1 = the racing line's fastest lap)", self.lap_time_factor)
        for name, hi in (("angle_jitter", 0.5), ("radial_jitter", 0.9), ("crossing_clearance", 1.0)):
            v = getattr(self, name)
            if not (finite(v) and 0 <= v <= hi):
                raise bad(name, f"a number in [0, {hi}]", v)
        for name, lo, hi in (("max_attempts", 1, 10000), ("plan_max_iter", 2, 10000), ("scenery_props", 0, 1000)):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and lo <= v <= hi):
                raise bad(name, f"an integer in [{lo}, {hi}]", v)

    def _semi_axes(self, extent: float) -> tuple[float, float]:
        (x0, x1), (y0, y1) = self.arena.x, self.arena.y
        return extent * ((x1 - x0) / 2 - self.wall_margin), extent * ((y1 - y0) / 2 - self.wall_margin)


def load_track_gen_config(path: str | Path) -> TrackGenConfig:
    """Read a :class:`TrackGenConfig` from YAML (every field optional)."""
    return from_mapping(TrackGenConfig, load_yaml(path), str(path))


@dataclass
class GeneratedTrack:
    """A kept draw: the track (spec and loaded form), its racing line and feasibility lap."""

    spec: TrackSpec
    track: Track
    seed: int
    attempts: int  # draws made, this one included
    plan: NominalPlan
    lap: PolynomialLap
    report: FeasibilityReport
    rejections: list[str]  # why the earlier draws were refused


def _path_point(shape: str, theta: np.ndarray, ax: float, ay: float) -> np.ndarray:
    if shape == "loop":
        return np.stack([ax * np.cos(theta), ay * np.sin(theta)], axis=-1)
    return np.stack([ax * np.sin(theta), ay * np.sin(theta) * np.cos(theta) * 2.0], axis=-1)


def draw_spec(cfg: TrackGenConfig, rng: np.random.Generator, name: str, seed: int) -> TrackSpec:
    """One unvalidated draw of a track (see the module docstring)."""
    n = cfg.n_gates
    ax, ay = cfg._semi_axes(float(rng.uniform(*cfg.extent_range)))
    step = 2 * math.pi / n
    theta = rng.uniform(0, 2 * math.pi) + step * np.arange(n) + rng.uniform(-1, 1, n) * cfg.angle_jitter * step
    if cfg.shape == "figure_eight":
        # Keep gates off the self-crossing (θ = 0, π): push them to the edge of the clear band.
        phase = np.mod(theta, math.pi)
        c = cfg.crossing_clearance
        theta = theta + np.where(phase < c, c - phase, 0.0) - np.where(phase > math.pi - c, phase - (math.pi - c), 0.0)
    if rng.random() < 0.5:
        theta = -theta  # the other direction of travel
    radial = rng.uniform(1 - cfg.radial_jitter, 1.0, n)
    centre = np.array([np.mean(cfg.arena.x), np.mean(cfg.arena.y)])
    xy = centre + _path_point(cfg.shape, theta, ax, ay) * radial[:, None]
    z = rng.uniform(*cfg.height_range, n)
    sizes = rng.uniform(*cfg.size_range, n)
    chord = np.roll(xy, -1, axis=0) - np.roll(xy, 1, axis=0)  # previous gate -> next gate
    yaw = np.degrees(np.arctan2(chord[:, 1], chord[:, 0]))

    def r(x: float, digits: int = ROUND_DIGITS) -> float:
        return round(float(x), digits)

    gates = [GateSpec((r(xy[i, 0]), r(xy[i, 1]), r(z[i])), r(yaw[i], 2), r(sizes[i], 2)) for i in range(n)]
    normal0 = np.array([math.cos(math.radians(yaw[0])), math.sin(math.radians(yaw[0]))])
    start_xy = xy[0] - START_BEHIND * normal0
    lo, hi = np.array([cfg.arena.x[0], cfg.arena.y[0]]) + 1.0, np.array([cfg.arena.x[1], cfg.arena.y[1]]) - 1.0
    start_xy = np.clip(start_xy, lo, hi)
    to_gate = xy[0] - start_xy
    start = StartSpec((r(start_xy[0]), r(start_xy[1]), r(cfg.arena.z[0] + START_HEIGHT)),
                      r(math.degrees(math.atan2(to_gate[1], to_gate[0])), 2))
    return TrackSpec(name=name, gates=gates, arena=cfg.arena, start=start, frame_width=cfg.frame_width,
                     scenery=SceneryConfig(seed=int(seed) % 2**32, props=cfg.scenery_props, walls=True))


def _min_spacing(spec: TrackSpec) -> float:
    xy = np.array([g.position[:2] for g in spec.gates])
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    return float(d[np.triu_indices(len(xy), 1)].min())


def lap_params(cfg: TrackGenConfig) -> LapParams:
    """The lap-generator settings used for the feasibility check (and for laps written with a track)."""
    return LapParams(plan_max_iter=cfg.plan_max_iter)


def generate_track(cfg: TrackGenConfig | None = None, seed: int = 0, name: str | None = None,
                   limits: Limits = DEFAULT_LIMITS) -> GeneratedTrack:
    """A random track from ``seed`` that validates and has a feasible lap (see the module doc).

    Raises ConfigError for a bad ``cfg`` and RuntimeError when ``cfg.max_attempts`` draws fail.
    """
    cfg = cfg if cfg is not None else TrackGenConfig()
    cfg.validate()
    name = name or f"random_{cfg.shape}_{seed}"
    rng = np.random.default_rng(seed)
    params = lap_params(cfg)
    rejections: list[str] = []
    for attempt in range(1, cfg.max_attempts + 1):
        spec = draw_spec(cfg, rng, name, seed)
        spacing = _min_spacing(spec)
        if spacing < cfg.min_spacing:
            rejections.append(f"draw {attempt}: gates {spacing:.2f} m apart < min_spacing {cfg.min_spacing} m")
            continue
        try:  # the track file's own validation, as if loaded from YAML
            spec = from_mapping(TrackSpec, to_mapping(spec), f"<{name} draw {attempt}>")
        except ConfigError as e:
            rejections.append(f"draw {attempt}: {e}")
            continue
        track = Track(spec, f"<{name}>")
        try:
            plan = nominal_plan(track, params, limits)
        except RuntimeError as e:  # the optimised racing line breaks the geometric limits
            rejections.append(f"draw {attempt}: {e}")
            continue
        lap = make_lap(track, seed, cfg.lap_time_factor * plan.fastest_lap_time, params, limits, plan)
        report = check_feasibility(lap, track, limits, params.check_rate_hz)
        if not report.ok:
            rejections.append(f"draw {attempt}: lap infeasible ({'; '.join(report.violations)})")
            continue
        return GeneratedTrack(spec, track, int(seed), attempt, plan, lap, report, rejections)
    raise RuntimeError(f"no valid, lap-feasible track in {cfg.max_attempts} draws from seed {seed} "
                       f"({cfg.n_gates} gates, {cfg.shape}, min_spacing {cfg.min_spacing} m); "
                       f"last reasons: {rejections[-3:]}")


def track_yaml(gen: GeneratedTrack, cfg: TrackGenConfig) -> str:
    """The track file text (format of ``worlds/flat.yaml``) with a header naming seed and settings."""
    data = to_mapping(gen.spec)
    for g in data["gates"]:
        g["position"] = [float(v) for v in g["position"]]
    header = (f"# Random track from bulletrace.trajectory.track_gen: seed {gen.seed}, {cfg.shape}, {cfg.n_gates} gates "
              f"(draw {gen.attempts}).\n# Format: see bulletrace/sim/track.py. Yaw = direction of flight through the "
              f"gate.\n# Feasibility lap at {gen.lap.meta['lap_time']:.2f} s ({cfg.lap_time_factor:g} x the fastest "
              f"lap of a quick racing line, {gen.plan.fastest_lap_time:.2f} s after {cfg.plan_max_iter} optimiser "
              "iterations;\n# make_laps optimises the line fully and may find a faster one).\n")
    body = yaml.safe_dump({k: data[k] for k in ("name",)}, sort_keys=False)
    body += "gates:\n" + "".join(f"  - {yaml.safe_dump(g, default_flow_style=True, sort_keys=False).strip()}\n"
                                 for g in data["gates"])
    rest = {k: v for k, v in data.items() if k not in ("name", "gates")}
    body += yaml.safe_dump(rest, sort_keys=False, default_flow_style=None)
    return header + body


def write_track(gen: GeneratedTrack, cfg: TrackGenConfig, path: str | Path, laps_dir: str | Path | None = None,
                split_sizes: dict[str, int] | None = None, limits: Limits = DEFAULT_LIMITS) -> Track:
    """Write the track file to ``path`` and, when ``split_sizes`` names any laps, the lap set
    (CSVs + manifest, :func:`bulletrace.trajectory.write_laps`) into ``laps_dir``, generated
    from the track's seed on its racing line. Returns the track loaded back from ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(track_yaml(gen, cfg))
    track = load_track(path)
    sizes = {k: v for k, v in (split_sizes or {}).items() if v > 0}
    if sizes:
        if laps_dir is None:
            raise ValueError("laps_dir is needed to write laps")
        params = lap_params(cfg)
        laps = generate_laps(track, sizes, gen.seed, None, params, limits, gen.plan)
        write_laps(laps_dir, laps, track, gen.plan, params, limits, gen.seed)
    return track
