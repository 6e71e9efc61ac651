"""Stored lap sets (``worlds/laps/<track>/``): writing, the manifest, regeneration."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from bulletrace.track import WORLDS_DIR, Track, load_track
from bulletrace.trajectory.generate import GENERATOR_VERSION, GeneratedLap, generate_laps, make_lap
from bulletrace.trajectory.lap import CSV_COLUMNS, CSV_FLOAT_FORMAT
from bulletrace.trajectory.lapfile import read_manifest
from bulletrace.trajectory.params import LapParams, Limits
from bulletrace.trajectory.racing_line import NominalPlan, nominal_plan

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
