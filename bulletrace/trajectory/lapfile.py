"""Lap files: reading a lap CSV (or a pilot's log) and its manifest, comparing lap CSV texts."""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bulletrace.geometry import GRAVITY, quat_normalize, sign_continuous_quats
from bulletrace.track import Track, resolve_track_path
from bulletrace.trajectory.feasibility import gate_crossings
from bulletrace.trajectory.lap import SampledLap

_E3 = np.array([0.0, 0.0, 1.0])


def lap_dir(track: str | Path, laps_dir: str | Path | None = None) -> Path:
    """Where a track's reference laps live: ``laps_dir`` if given, else next to the track
    file, ``<track file's folder>/laps/<track file's stem>/`` (``flat`` -> ``worlds/laps/flat``;
    ``~/tracks/mine.yaml`` -> ``~/tracks/laps/mine``). The one rule every tool uses."""
    if laps_dir is not None:
        return Path(laps_dir)
    path = resolve_track_path(track)
    return path.parent / "laps" / path.stem


def check_laps_track(manifest: dict[str, Any], manifest_path: str | Path, track: Track) -> None:
    """Raise ValueError naming both files when the laps in ``manifest`` were made for a track
    whose gates or arena differ from ``track``'s (:meth:`Track.content_sha256`). A manifest
    without ``track_sha256`` (written before it was recorded) is not checked."""
    made_for = manifest.get("track_sha256")
    if made_for is None or made_for == track.content_sha256():
        return
    raise ValueError(
        f"{manifest_path}: these laps were made for another track ({manifest.get('track_file')}, gates/arena "
        f"sha256 {made_for[:12]}) than {track.source} (sha256 {track.content_sha256()[:12]}); make laps for "
        f"it with: python tools/make_laps.py --track {track.source} (and pass their folder as --laps-dir)")


def read_manifest(path: str | Path) -> dict[str, Any]:
    """A lap set's manifest (``manifest.yaml`` or the folder holding it)."""
    p = Path(path)
    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    return yaml.load((p / "manifest.yaml" if p.is_dir() else p).read_text(), Loader=loader)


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
    ``manifest.yaml`` entry next to the file, else unknown (empty). With ``track`` and a
    manifest that records the track's hash, laps made for other gates are a ValueError.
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
    q = sign_continuous_quats(quat_normalize(get(("qw", "qx", "qy", "qz"))))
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
        manifest = read_manifest(manifest_path)
        if track is not None:
            check_laps_track(manifest, manifest_path, track)
        entry = next((e for e in manifest.get("laps", []) if e.get("file") == path.name), None)
        if entry is not None:
            meta.update(entry)
            gate_times = np.asarray(entry.get("gate_times", []), dtype=float)
    lap = SampledLap(t, p, q, v, a, omega, thrust, gate_times, meta)
    if track is not None:
        lap.gate_times = gate_crossings(lap, track)[0]
    return lap
