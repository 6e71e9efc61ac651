"""Stored lap sets (``worlds/laps/<track>/``): writing, the manifest, regeneration."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bulletrace.sim.track import WORLDS_DIR, Track, load_track
from bulletrace.tables import settings_diff, write_text_atomic
from bulletrace.trajectory import reference_state
from bulletrace.trajectory.generate import (
    GENERATOR_VERSION,
    GeneratedLap,
    default_target_times,
    generate_laps,
    make_lap,
)
from bulletrace.trajectory.lap import CSV_COLUMNS, CSV_FLOAT_FORMAT
from bulletrace.trajectory.lapfile import MAX_LAP_SPEED, lap_dir, read_manifest
from bulletrace.trajectory.params import LapParams, Limits
from bulletrace.trajectory.racing_line import NominalPlan, _plan_shape, nominal_plan

LAPS_DIR = WORLDS_DIR / "laps"
LAP_TIME_DEFINITION = ("t(cross last gate) - t(cross gate 0), s; the reference also has a "
                       "lead-in before gate 0 and a lead-out after the last gate")


def _track_file(track: Track) -> str:
    p = Path(track.source)
    try:
        return str(p.resolve().relative_to(WORLDS_DIR.parent))
    except ValueError:
        return str(p)


def write_laps(out_dir: str | Path, laps: Sequence[GeneratedLap], track: Track, plan: NominalPlan,
               params: LapParams = LapParams(), limits: Limits = Limits(), seed: int = 0,
               lap_time_target: dict[str, float] | None = None) -> Path:
    """Write ``<name>.csv`` per lap and ``manifest.yaml`` into ``out_dir`` (each file under a
    temporary name, then renamed); returns the manifest path. The manifest records each CSV's
    SHA-256 (``laps[i].sha256``, checked when the lap is read), the track's content hash
    (``track_sha256``) and ``lap_time_target`` when one was asked for.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    digests = {}
    for g in laps:
        text = g.lap.to_csv(None, params.rate_hz)
        write_text_atomic(out / f"{g.name}.csv", text)
        digests[g.name] = hashlib.sha256(text.encode()).hexdigest()
    splits: dict[str, int] = {}
    for g in laps:
        splits[g.split] = splits.get(g.split, 0) + 1
    manifest = {
        "generator": "bulletrace.trajectory", "generator_version": GENERATOR_VERSION,
        "track": track.name, "track_file": _track_file(track), "track_sha256": track.content_sha256(),
        "seed": int(seed), "splits": splits,
        "lap_time_definition": LAP_TIME_DEFINITION, "columns": list(CSV_COLUMNS), "rate_hz": params.rate_hz,
        "float_format": CSV_FLOAT_FORMAT,
        "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(params).items()},
        "limits": dataclasses.asdict(limits), "nominal_plan": plan.to_dict(),
        "laps": [{**g.record(), "sha256": digests[g.name]} for g in laps],
    }
    if lap_time_target is not None:
        manifest["lap_time_target"] = dict(lap_time_target)
    path = out / "manifest.yaml"
    write_text_atomic(path, yaml.safe_dump(manifest, sort_keys=False, default_flow_style=None, width=100))
    return path


def _manifest_setup(manifest: dict[str, Any]) -> tuple[LapParams, Limits, NominalPlan]:
    pd = dict(manifest["params"])
    pd["skill_scales"] = tuple(pd["skill_scales"])
    return LapParams(**pd), Limits(**manifest["limits"]), NominalPlan.from_dict(manifest["nominal_plan"])


def nominal_lap(lap_dir: str | Path, track: Track, lap_time: float) -> Any:
    """The lap set's optimised racing line (its ``nominal_plan``, without any lap's variation),
    scaled in time to a ``lap_time`` (s, gate 0 to the last gate): the same line for every lap,
    fixed relative to the gates.
    """
    params, limits, plan = _manifest_setup(read_manifest(lap_dir))
    return _plan_shape(track, params, limits, plan).lap(lap_time)


def regenerate_lap(lap_dir: str | Path, name: str, track: Track | None = None) -> str:
    """Regenerate one stored lap's CSV text from its seed, target, and the manifest's
    plan and parameters (equal to the stored file within :func:`compare_lap_csv`'s tolerance;
    byte-identical on the same CPU and BLAS build).
    """
    manifest = read_manifest(lap_dir)
    entry = next(e for e in manifest["laps"] if e["file"] in (name, f"{name}.csv"))
    params, limits, plan = _manifest_setup(manifest)
    track = track if track is not None else load_track(WORLDS_DIR.parent / manifest["track_file"])
    lap = make_lap(track, entry["seed"], entry["target_lap_time"], params, limits, plan)
    return lap.to_csv(None, params.rate_hz)


TABLE_LEGEND = """\
lap: file stem; seed: the lap's seed; target, achieved: lap time asked for and flown, s (achieved >
  target: the target was infeasible and the lap was slowed); skill: share of the drawn pilot variation
  kept (1 = as drawn, 0 = the optimised racing line); c_max: peak collective thrust, m/s² (limit
  {thrust_max:g}); |wx| |wy| |wz| |w|: peak body rates per axis and their norm, rad/s (limit {rate_max:g});
  v_max: top speed, m/s; clear: closest approach of the drone centre to any gate frame bar, m (limit
  {clearance:g}); gate: smallest distance of a crossing point to its opening's inner edge, m; ok: every
  limit met"""


def racing_line_length(track: Track, plan: NominalPlan, params: LapParams = LapParams(),
                       limits: Limits = Limits()) -> float:
    """Length (m) of the optimised racing line from gate 0 to the last gate (lap time x mean speed)."""
    lap = _plan_shape(track, params, limits, plan).lap(plan.fastest_lap_time)
    t = np.linspace(lap.gate_times[0], lap.gate_times[-1], 4001)
    return float(np.linalg.norm(np.diff(lap.sample(t).p, axis=0), axis=1).sum())


@dataclass
class RegenerateReport:
    """What :func:`regenerate` built: one row per lap, the plan's fastest time, the runtime."""

    track: str
    out_dir: Path
    rows: list[dict[str, Any]]
    fastest_lap_time: float  # s, the optimised racing line
    runtime_s: float
    all_feasible: bool  # every lap meets every limit (at its achieved lap time)
    line_length: float = math.nan  # m, the racing line from gate 0 to the last gate
    limits: Limits = Limits()
    warnings: list[str] = dataclasses.field(default_factory=list)  # said after the summary

    def table(self) -> str:
        """Target vs achieved lap times and the feasibility maxima, as fixed-width text, with a legend."""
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
        lim = self.limits
        lines.append(TABLE_LEGEND.format(thrust_max=lim.thrust_max, rate_max=lim.rate_max, clearance=lim.clearance))
        return "\n".join(lines)

    def summary(self) -> str:
        """Lap times and mean speeds per split, and the racing line's fastest."""
        out = [f"racing line: {self.line_length:.1f} m from gate 0 to the last gate, fastest feasible lap "
               f"{self.fastest_lap_time:.2f} s ({self.line_length / self.fastest_lap_time:.1f} m/s mean)"]
        for split in dict.fromkeys(r["split"] for r in self.rows):
            t = np.array([r["lap_time"] for r in self.rows if r["split"] == split])
            out.append(f"{split}: {len(t)} laps, lap time median {np.median(t):.2f} s (min {t.min():.2f}, "
                       f"max {t.max():.2f}), mean speed {self.line_length / np.median(t):.1f} m/s at the median")
        return "\n".join(out + [f"warning: {w}" for w in self.warnings])


def lap_set_settings(track: Track, seed: int, split_sizes: dict[str, int], params: LapParams, limits: Limits,
                     lap_time_target: dict[str, float] | None) -> dict[str, Any]:
    """What makes a lap set: compared with an existing manifest before it is overwritten."""
    return {"track_sha256": track.content_sha256(), "seed": int(seed),
            "splits": {k: int(v) for k, v in split_sizes.items() if v},
            "generator_version": GENERATOR_VERSION,
            "params": {k: (list(v) if isinstance(v, tuple) else v) for k, v in dataclasses.asdict(params).items()},
            "limits": dataclasses.asdict(limits), "lap_time_target": lap_time_target}


def _check_overwrite(out: Path, settings: dict[str, Any], replan: bool, force: bool) -> None:
    """Refuse to overwrite the shipped laps, laps of other settings, or to re-plan existing laps."""
    if force or not (out / "manifest.yaml").exists():
        return
    if out.resolve().is_relative_to(WORLDS_DIR):
        raise ValueError(f"{out} holds the shipped reference laps; write elsewhere with --out DIR (and read them "
                         "with --laps-dir DIR) or overwrite them with --force")
    old = read_manifest(out)
    old_settings = {k: old.get(k) for k in settings}
    if old_settings["track_sha256"] is None:  # written before the hash was recorded
        old_settings["track_sha256"] = settings["track_sha256"]
    diff = settings_diff(old_settings, settings)
    if diff:
        raise ValueError(f"{out}: holds laps made with other settings ({diff}); use another --out, the same "
                         "settings, or --force to replace them")
    if replan:
        raise ValueError(f"{out}: holds laps; --replan would re-optimise their racing line and change them "
                         "(use another --out, or --force to replace them)")


#: Laps per split make_laps writes (the study uses 18; each lap is a ~0.2 MB CSV and seconds of work).
MAX_LAPS_PER_SPLIT = 1000


def quick_target_check(track: Track, limits: Limits, lap_time: float | None, speed: float | None) -> None:
    """Refuse, before any planning, what no racing line can make feasible: a track of one gate,
    a ``speed`` outside [limits' minimum, :data:`~bulletrace.trajectory.lapfile.MAX_LAP_SPEED`],
    a ``lap_time`` shorter than the gates' straight-line path at that top speed or longer than
    twice it at the minimum speed. (:func:`target_median` checks against the planned line later.).
    """
    if track.n_gates < 2:
        raise ValueError(f"{track.source}: {track.n_gates} gate; a lap needs at least 2 gates (gate 0 to the last)")
    centres = np.array([g.position for g in track.spec.gates], dtype=float)
    straight = float(np.linalg.norm(np.diff(centres, axis=0), axis=1).sum())
    if speed is not None and not limits.min_horizontal_speed <= speed <= MAX_LAP_SPEED:
        raise ValueError(f"--speed {speed:g} m/s: expected a mean speed in [{limits.min_horizontal_speed:g}, "
                         f"{MAX_LAP_SPEED:g}] m/s")
    if lap_time is not None:
        lo, hi = straight / MAX_LAP_SPEED, 2 * straight / limits.min_horizontal_speed
        if not lo <= lap_time <= hi:
            raise ValueError(f"--lap-time {lap_time:g} s: no lap of {track.source} can take that long or short "
                             f"(its gates are {straight:.1f} m apart in a straight line: expected a time in "
                             f"[{lo:.2f}, {hi:.1f}] s)")


def target_median(track: Track, plan: NominalPlan, length: float, limits: Limits,
                  lap_time: float | None, speed: float | None) -> tuple[float | None, dict[str, float] | None]:
    """The training split's median target lap time (s) for ``lap_time`` or ``speed``, validated."""
    if lap_time is not None and speed is not None:
        raise ValueError("--lap-time and --speed: give one of them, not both")
    if lap_time is None and speed is None:
        return None, None
    for name, v, unit in (("--lap-time", lap_time, "s"), ("--speed", speed, "m/s")):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: expected a finite number > 0 {unit}, got {v}")
    if lap_time is not None:
        median = lap_time
    else:
        assert speed is not None  # one of the two is given (checked above)
        median = length / speed
    asked = f"--lap-time {lap_time:g} s" if lap_time is not None else f"--speed {speed:g} m/s"
    slowest = length / limits.min_horizontal_speed
    if median < plan.fastest_lap_time:
        raise ValueError(f"{asked}: faster than {track.source} allows: its fastest feasible lap is "
                         f"{plan.fastest_lap_time:.2f} s ({length / plan.fastest_lap_time:.1f} m/s mean over the "
                         f"{length:.1f} m racing line); choose a lap time >= {plan.fastest_lap_time:.2f} s")
    if median > slowest:
        raise ValueError(f"{asked}: slower than the {limits.min_horizontal_speed:g} m/s minimum speed allows "
                         f"({length:.1f} m racing line: at most {slowest:.1f} s)")
    target = {"median_lap_time_s": float(lap_time)} if lap_time is not None else {"mean_speed_m_s": length / median}
    return float(median), target


def regenerate(track_name: str = "flat", out_dir: str | Path | None = None, seed: int = 0,
               split_sizes: dict[str, int] | None = None, params: LapParams = LapParams(),
               limits: Limits = Limits(), replan: bool = False, lap_time: float | None = None,
               speed: float | None = None, force: bool = False) -> RegenerateReport:
    """Build, check and write a track's lap set (default :func:`lap_dir`: ``<track dir>/laps/<stem>/``).

    ``lap_time`` (s): the training split's median target lap time; or ``speed`` (m/s): the
    mean speed along the racing line at that median; default: the paper's times on the flat
    track, elsewhere 1.08 × the racing line's fastest for the fastest lap. An existing set
    is replaced only when made with the same settings (seed, splits, parameters, limits,
    lap-time target, track hash) and not re-planned, and never the shipped laps, unless ``force``.

    The racing line is an optimisation result: it is reused from an existing manifest
    in ``out_dir`` made with the same generator version, parameters and limits, unless
    ``replan`` (or there is none); the laps then equal the stored ones numerically (to ~1e-7;
    byte-identical on the same CPU and BLAS build).
    """
    t_start = time.perf_counter()
    track = load_track(track_name)
    split_sizes = dict(split_sizes or {"train": 18, "test": 18})
    if not any(split_sizes.values()):
        raise ValueError("no laps asked for: give --train and/or --test a number >= 1")
    for split, n in split_sizes.items():
        if not 0 <= n <= MAX_LAPS_PER_SPLIT:
            raise ValueError(f"--{split} {n}: expected at most {MAX_LAPS_PER_SPLIT} laps per split")
    quick_target_check(track, limits, lap_time, speed)
    out = lap_dir(track_name, out_dir)
    target_hint = ({"median_lap_time_s": float(lap_time)} if lap_time is not None and speed is None else
                   {"mean_speed_m_s": float(speed)} if speed is not None and lap_time is None else None)
    _check_overwrite(out, lap_set_settings(track, seed, split_sizes, params, limits, target_hint), replan, force)
    plan = None
    if not replan and (out / "manifest.yaml").exists():
        old = read_manifest(out)
        try:
            p_old, l_old, plan_old = _manifest_setup(old)
        except (KeyError, TypeError, ValueError):
            p_old = None
        if (p_old == params and l_old == limits and old.get("generator_version") == GENERATOR_VERSION
                and old.get("track_sha256", track.content_sha256()) == track.content_sha256()
                and plan_old.track_name == track.name and len(plan_old.gate_offsets) == track.n_gates):
            plan = plan_old
    if plan is None:
        try:
            plan = nominal_plan(track, params, limits)
        except (RuntimeError, np.linalg.LinAlgError, FloatingPointError) as e:
            raise ValueError(f"{track.source}: no racing line can be planned through its gates "
                             f"({str(e).splitlines()[0][:300]})") from None
    length = racing_line_length(track, plan, params, limits)
    median, target = target_median(track, plan, length, limits, lap_time, speed)
    targets = default_target_times(track, plan, split_sizes, median=median)
    laps = generate_laps(track, split_sizes, seed, targets, params, limits, plan)
    old_files = ({e["file"] for e in read_manifest(out).get("laps", [])}
                 if (out / "manifest.yaml").exists() else set())
    write_laps(out, laps, track, plan, params, limits, seed, target)
    for f in old_files - {f"{g.name}.csv" for g in laps}:  # a replaced set's laps that the new one lacks
        (out / f).unlink(missing_ok=True)
    rows = [g.record() for g in laps]
    return RegenerateReport(track.name, out, rows, plan.fastest_lap_time, time.perf_counter() - t_start,
                            all(g.report.ok for g in laps), length, limits, low_starts(laps, float(track.arena.z[0])))


def low_starts(laps: list[Any], floor_z: float = 0.0, lead_s: float = 0.5, clearance_m: float = 0.5) -> list[str]:
    """One line per lap whose flights would start within ``clearance_m`` of the floor (``floor_z``,
    m): the evaluation and DAgger start ``lead_s`` before the lap, on its straight continuation back
    along gate 0's approach, which runs down towards the floor when the approach climbs steeply.
    """
    out = []
    for g in laps:
        lap = g.lap
        x = reference_state(lap, float(lap.t0) - lead_s)
        if x[2] < floor_z + clearance_m:
            z_lap = float(np.min(lap.sample(lap.sample_times(50.0)).p[:, 2]))
            out.append(f"{g.name}: the flights start {lead_s:g} s before the lap at z = {x[2]:.2f} m "
                       f"({np.linalg.norm(x[7:10]):.1f} m/s), under {clearance_m:g} m above the floor and below "
                       f"the lap's lowest point ({z_lap:.2f} m): gate 0's approach climbs; lower gate 0 or raise "
                       "the point before it")
    return out
