"""Which laps a flight job flies, and from where: lap selection by name or split from a track's
lap set, the lap set's identity, episode names, and the perturbed start of a flight.

Every job (collection, DAgger, evaluation, the demo) selects its laps with :func:`select_laps`
and starts a perturbed flight with :func:`perturbed_start`.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.config import SEED_LIMIT
from bulletrace.files import path_problem
from bulletrace.sim.track import Track, load_track
from bulletrace.sim.world import QuadState
from bulletrace.trajectory import check_laps_track, lap_dir, read_manifest, reference_state

__all__ = ["episode_name", "lap_set_sha256", "perturbed_start", "select_laps"]


def select_laps(track: str | Track, wanted: Iterable[str] = (),
                laps_dir: str | Path | None = None) -> list[dict[str, Any]]:
    """Manifest entries of the stored laps of ``track`` (in :func:`lap_dir`, or ``laps_dir``)
    matching names or split names. The track file is validated first; laps made for other
    gates are a ValueError naming both files.
    """
    tr = track if isinstance(track, Track) else load_track(track)
    d = lap_dir(tr.source, laps_dir)
    named = tr.name if isinstance(track, Track) else track  # as the user called it (a loaded track: its name)
    track = tr.source if isinstance(track, Track) else track
    if not (d / "manifest.yaml").exists():
        problem = path_problem(d)
        if problem:  # a folder no command can use: say why, not how to fill it
            raise ValueError(f"--laps-dir {d}: cannot hold the laps of track '{track}': {problem}")
        make = f"bulletrace make-laps --track {track}" + (f" --out {laps_dir}" if laps_dir is not None else "")
        raise FileNotFoundError(f"no reference laps for track '{track}' in {d} (make them with: {make})")
    manifest = read_manifest(d)
    check_laps_track(manifest, d / "manifest.yaml", tr)
    entries = manifest["laps"]
    wanted = list(wanted)
    if not wanted:
        return entries
    out = [e for e in entries if Path(e["file"]).stem in wanted or e["split"] in wanted]
    unknown = set(wanted) - {Path(e["file"]).stem for e in entries} - {e["split"] for e in entries}
    if unknown:
        raise ValueError(f"unknown laps or splits for track '{named}': {sorted(unknown)} (laps in {d})")
    return out


def lap_set_sha256(entries: Iterable[dict[str, Any]]) -> str:
    """sha256 of a lap set's identity: each lap's file, seed, target and achieved lap time."""
    key = [[e["file"], int(e["seed"]), float(e["target_lap_time"]), float(e["lap_time"])] for e in entries]
    return hashlib.sha256(json.dumps(key).encode()).hexdigest()


def episode_name(lap: str, rep: int) -> str:
    """The episode file name of repetition ``rep`` of ``lap`` (``test_00_r01``)."""
    return f"{lap}_r{rep:02d}"


def perturbed_start(reference, rng: np.random.Generator, dp: float, dv: float, t: float | None = None) -> QuadState:
    """The reference's state at ``t`` (default its start) with uniform ±``dp`` m / ±``dv`` m/s
    perturbations on each axis of position and velocity.
    """
    s = QuadState.from_array(reference_state(reference, float(reference.t0) if t is None else t))
    s.p = s.p + rng.uniform(-dp, dp, 3)
    s.v = s.v + rng.uniform(-dv, dv, 3)
    return s


def flight_seeds(seed: int, lap_seed: int, repetition: int) -> np.random.SeedSequence:
    """The seed sequence of one flight: the job's ``seed``, its lap's own seed (from the manifest)
    and the repetition; collection, evaluation and the teacher probe draw each flight's start
    from it, so a flight is the same whichever job flies it and in whatever order.
    """
    return np.random.SeedSequence([int(seed), int(lap_seed) % SEED_LIMIT, int(repetition)])
