"""Lap files: reading a lap CSV (or a pilot's log) and its manifest, comparing lap CSV texts."""

from __future__ import annotations

import hashlib
import io
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bulletrace.config import ConfigError, load_yaml
from bulletrace.files import MAX_LAP_BYTES, read_bytes
from bulletrace.geometry import GRAVITY, quat_normalize, sign_continuous_quats
from bulletrace.sim.track import Track, resolve_track_path
from bulletrace.trajectory.feasibility import gate_crossings
from bulletrace.trajectory.lap import SampledLap

_E3 = np.array([0.0, 0.0, 1.0])


def lap_dir(track: str | Path, laps_dir: str | Path | None = None) -> Path:
    """Where a track's reference laps live: ``laps_dir`` if given, else next to the track
    file, ``<track file's folder>/laps/<track file's stem>/`` (``flat`` -> ``worlds/laps/flat``;
    ``~/tracks/mine.yaml`` -> ``~/tracks/laps/mine``). The one rule every tool uses.
    """
    if laps_dir is not None:
        return Path(laps_dir)
    path = resolve_track_path(track)
    return path.parent / "laps" / path.stem


def check_laps_track(manifest: dict[str, Any], manifest_path: str | Path, track: Track) -> None:
    """Raise ValueError naming both files when the laps in ``manifest`` were made for a track
    whose gates or arena differ from ``track``'s (:meth:`Track.content_sha256`). A manifest
    without ``track_sha256`` (written before it was recorded) is not checked.
    """
    made_for = manifest.get("track_sha256")
    if made_for is None or made_for == track.content_sha256():
        return
    raise ValueError(
        f"{manifest_path}: these laps were made for another track ({manifest.get('track_file')}, gates/arena "
        f"sha256 {made_for[:12]}) than {track.source} (sha256 {track.content_sha256()[:12]}); make laps for "
        f"it with: bulletrace make-laps --track {track.source} (and pass their folder as --laps-dir)")


# Limits on what a lap file may hold. A lap outside them is a damaged or foreign file, not a
# lap a 1 kg racing quadrotor can fly (the shipped laps reach 20.5 m/s, 5 m/s^2 besides
# gravity, 12 rad/s, a collective thrust of 19.5 m/s^2).
MAX_LAP_SPEED = 60.0  # m/s, |v| and |dp/dt| between rows: above any racing quadrotor's top speed
MAX_LAP_ACCEL = 200.0  # m/s^2, |a|: 20 g
MAX_LAP_RATE = 50.0  # rad/s, |omega|: 8 turns a second
MAX_LAP_THRUST = 200.0  # m/s^2, collective thrust c: 20 g (>= 0: rotors do not push down)
MAX_LAP_EXTENT = 1e4  # m, |p| without a track (= the arena bound limit of track files)
MAX_LAP_DURATION = 3600.0  # s
QUAT_NORM_TOL = 1e-3  # |‖q‖ − 1|: the CSV keeps 9 digits (the shipped laps: < 1e-9)
MAX_LAP_RATE_HZ = 10_000.0  # Hz, manifest rate_hz
ARENA_TOL = 0.5  # m, how far a lap may reach beyond its track's arena box (laps keep 1 m inside)


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def validate_manifest(data: Any, source: str) -> dict[str, Any]:
    """Check the fields of a lap set's manifest that the readers use; returns ``data``.

    ``laps``: a non-empty list of entries, each with a plain ``file`` name ending ``.csv``
    (listed once), a ``split`` name, an integer ``seed``, finite positive ``lap_time`` /
    ``target_lap_time`` / ``duration`` (≤ :data:`MAX_LAP_DURATION`) and increasing finite
    ``gate_times`` within the duration, and ``sha256``, the SHA-256 of its CSV file (64 hex
    digits); ``rate_hz`` in (0, :data:`MAX_LAP_RATE_HZ`]; ``track_sha256`` (optional) 64 hex
    digits. Raises :class:`ConfigError` naming the file and field.
    """
    if not isinstance(data, dict):
        raise ConfigError(source, "<top level>", "a mapping (a lap set's manifest)", type(data).__name__)
    rate = data.get("rate_hz", 100.0)
    if not _finite(rate) or not 0 < rate <= MAX_LAP_RATE_HZ:
        raise ConfigError(source, "rate_hz", f"a sample rate in (0, {MAX_LAP_RATE_HZ:g}] Hz", rate)
    sha = data.get("track_sha256")
    if sha is not None and not (isinstance(sha, str) and re.fullmatch(r"[0-9a-f]{64}", sha) and sha.strip("0")):
        raise ConfigError(source, "track_sha256", "64 hex digits (the track's content hash), not all zero", sha)
    laps = data.get("laps")
    if not isinstance(laps, list) or not laps:
        raise ConfigError(source, "laps", "a non-empty list of lap entries", laps)
    seen: dict[str, int] = {}
    for i, e in enumerate(laps):
        f = f"laps[{i}]"
        if not isinstance(e, dict):
            raise ConfigError(source, f, "a mapping (file, split, seed, lap_time, duration, gate_times)", e)
        name = e.get("file")
        if not isinstance(name, str) or not name.endswith(".csv") or not re.fullmatch(r"[A-Za-z0-9][\w.+-]*", name) \
                or ".." in name:
            raise ConfigError(source, f"{f}.file", "a plain file name ending .csv (no folder, no '..')", name)
        if name in seen:
            raise ConfigError(source, f"{f}.file", f"each lap listed once ({name} is also laps[{seen[name]}])", name)
        seen[name] = i
        if not isinstance(e.get("split"), str) or not re.fullmatch(r"[A-Za-z0-9_-]+", e["split"]):
            raise ConfigError(source, f"{f}.split", "a split name (letters, digits, _ -)", e.get("split"))
        if not isinstance(e.get("seed"), int) or isinstance(e.get("seed"), bool) or e["seed"] < 0:
            raise ConfigError(source, f"{f}.seed", "an integer >= 0", e.get("seed"))
        for key in ("lap_time", "target_lap_time", "duration"):
            v = e.get(key)
            if not (_finite(v) and v is not None and 0 < v <= MAX_LAP_DURATION):
                raise ConfigError(source, f"{f}.{key}", f"a time in (0, {MAX_LAP_DURATION:g}] s", v)
        gt = e.get("gate_times", [])
        if not isinstance(gt, list) or not all(_finite(x) for x in gt) or any(b <= a for a, b in zip(gt, gt[1:])) \
                or any(not 0 <= x <= e["duration"] for x in gt):
            raise ConfigError(source, f"{f}.gate_times", "increasing finite times within [0, duration] s", gt)
        digest = e.get("sha256")
        if not (isinstance(digest, str) and re.fullmatch(r"[0-9a-f]{64}", digest)):
            raise ConfigError(source, f"{f}.sha256", "the SHA-256 of the lap's CSV file, 64 hex digits (a lap set "
                              "written before laps carried one: make it again with `bulletrace make-laps`)", digest)
    return data


def read_manifest(path: str | Path) -> dict[str, Any]:
    """A lap set's manifest (``manifest.yaml`` or the folder holding it), validated
    (:func:`validate_manifest`); read as every YAML file is (:func:`bulletrace.config.load_yaml`).
    """
    p = Path(path)
    p = p / "manifest.yaml" if p.is_dir() else p
    return validate_manifest(load_yaml(p, top=object), str(p))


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
        """Whether the two lap files agree within the tolerances."""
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
    worst: tuple[int, str] | None = None
    if excess.size:
        r_max, k_max = np.unravel_index(int(np.argmax(excess)), excess.shape)
        worst = (int(r_max), cols[k_max])
    n_over = int(over.sum())
    if n_over and worst is not None:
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
    return _load_lap(path, track, _folder_manifest(path.parent))


def load_laps(folder: str | Path, names: Iterable[str], track: Track | None = None) -> dict[str, SampledLap]:
    """``{name: load_lap(folder / f"{name}.csv", track)}`` for ``names``, the folder's manifest read
    once (a lap set's manifest holds every lap's entry: parsing it per lap cost 0.08 s each here).
    """
    folder = Path(folder)
    manifest = _folder_manifest(folder)
    return {name: _load_lap(folder / f"{name}.csv", track, manifest) for name in names}


def _folder_manifest(folder: Path) -> dict[str, Any] | None:
    """The lap folder's ``manifest.yaml``, validated, or None when it has none."""
    path = folder / "manifest.yaml"
    return read_manifest(path) if path.exists() else None


def _load_lap(path: Path, track: Track | None, manifest: dict[str, Any] | None) -> SampledLap:
    """:func:`load_lap` with the folder's manifest already read (None: there is none)."""
    manifest_path = path.parent / "manifest.yaml"
    entry = (next((e for e in manifest["laps"] if e["file"] == path.name), None) if manifest is not None else None)
    header, data = _read_lap_table(path, entry["sha256"] if entry is not None else None, manifest_path)
    col = {name: i for i, name in enumerate(header)}
    missing = [c for c in ("t", "px", "py", "pz", "qw", "qx", "qy", "qz") if c not in col]
    if missing:
        raise ValueError(f"{path}: missing columns {missing} (have {header[:20]})")
    check_lap_values(path, header, data, track, entry, manifest.get("rate_hz", 100.0) if manifest else None)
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
    if manifest is not None:
        if track is not None:
            check_laps_track(manifest, manifest_path, track)
        if entry is not None:
            meta.update(entry)
            gate_times = np.asarray(entry.get("gate_times", []), dtype=float)
    lap = SampledLap(t, p, q, v, a, omega, thrust, gate_times, meta)
    if track is not None:
        lap.gate_times = gate_crossings(lap, track)[0]
    return lap


def _read_lap_table(path: Path, sha256: str | None = None, manifest_path: Path | None = None
                    ) -> tuple[list[str], np.ndarray]:
    """Header and (rows, columns) floats of a lap CSV; ValueError naming the file. ``sha256``: the
    digest its manifest records for it (a file that differs in one byte is refused).
    """
    raw = read_bytes(path, "a lap CSV", MAX_LAP_BYTES)
    if sha256 is not None and hashlib.sha256(raw).hexdigest() != sha256:
        raise ValueError(f"{path}: its content is not what {manifest_path} records (SHA-256 "
                         f"{hashlib.sha256(raw).hexdigest()[:12]}... against {sha256[:12]}...): the file was changed "
                         "or damaged; restore it or make the lap set again (bulletrace make-laps)")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text at byte {e.start} (expected a lap CSV)") from None
    first, _, body = text.partition("\n")
    header = [h.strip() for h in first.split(",")]
    if len(set(header)) != len(header):
        raise ValueError(f"{path}: a column is named twice in the header {header[:20]}")
    if not body.strip():
        raise ValueError(f"{path}: 0 data rows, expected a lap (at least 2 rows after the header)")
    try:
        data = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2)
    except ValueError as e:
        raise ValueError(f"{path}: not a lap CSV of numbers ({str(e).splitlines()[0][:160]})") from None
    if data.shape[0] < 2:
        raise ValueError(f"{path}: {data.shape[0]} data rows, expected a lap (at least 2 rows after the header)")
    if data.shape[1] != len(header):
        raise ValueError(f"{path}: {data.shape[1]} values per row, the header names {len(header)} columns")
    return header, data


def check_lap_values(path: str | Path, header: list[str], data: np.ndarray, track: Track | None = None,
                     entry: dict[str, Any] | None = None, rate_hz: float | None = None) -> None:
    """ValueError naming the file, row and column unless every value of a lap table is finite and in
    range (see the ``MAX_LAP_*`` limits), quaternions are unit, time increases, the position is
    continuous and, with a manifest ``entry``, the table ends at its ``duration`` with the rows
    that ``rate_hz`` gives; with ``track``, the lap stays within its arena (± :data:`ARENA_TOL`).
    """
    col = {name: i for i, name in enumerate(header)}
    bad = np.argwhere(~np.isfinite(data))
    if len(bad):
        r, c = bad[0]
        raise ValueError(f"{path}: row {r + 2} column {header[c]}: {float(data[r, c])!r}, expected a finite number")

    def limit(names: tuple[str, ...], bound: float, what: str) -> None:
        present = [n for n in names if n in col]
        if not present:
            return
        part = np.abs(data[:, [col[n] for n in present]])
        r, k = np.unravel_index(int(np.argmax(part)), part.shape)
        if part[r, k] > bound:
            raise ValueError(f"{path}: row {r + 2} column {present[k]}: {float(data[r, col[present[k]]]):.4g}, "
                             f"expected {what} within ±{bound:g}")

    t = data[:, col["t"]]
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        r = 0 if t[0] < 0 else int(np.argmax(np.diff(t) <= 0)) + 1
        raise ValueError(f"{path}: row {r + 2} column t: {float(t[r])!r}, expected times from >= 0 that increase")
    if t[-1] > MAX_LAP_DURATION:
        raise ValueError(f"{path}: lap of {t[-1]:.4g} s, expected at most {MAX_LAP_DURATION:g} s")
    limit(("px", "py", "pz"), MAX_LAP_EXTENT, "a position (m)")
    limit(("vx", "vy", "vz"), MAX_LAP_SPEED, "a speed (m/s)")
    limit(("ax", "ay", "az"), MAX_LAP_ACCEL, "an acceleration (m/s^2)")
    limit(("wx", "wy", "wz"), MAX_LAP_RATE, "a body rate (rad/s)")
    qn = np.linalg.norm(data[:, [col[n] for n in ("qw", "qx", "qy", "qz")]], axis=1)
    r = int(np.argmax(np.abs(qn - 1)))
    if abs(qn[r] - 1) > QUAT_NORM_TOL:
        raise ValueError(f"{path}: row {r + 2}: quaternion norm {qn[r]:.6g}, expected a unit quaternion "
                         f"(|norm - 1| <= {QUAT_NORM_TOL:g})")
    if "c" in col:
        c = data[:, col["c"]]
        r = int(np.argmax((c < 0) | (c > MAX_LAP_THRUST)))
        if not 0 <= c[r] <= MAX_LAP_THRUST:
            raise ValueError(f"{path}: row {r + 2} column c: {c[r]:.4g}, expected a thrust in "
                             f"[0, {MAX_LAP_THRUST:g}] m/s^2")
    p = data[:, [col[n] for n in ("px", "py", "pz")]]
    step = np.linalg.norm(np.diff(p, axis=0), axis=1) / np.diff(t)
    r = int(np.argmax(step))
    if step[r] > MAX_LAP_SPEED:
        raise ValueError(f"{path}: rows {r + 2}-{r + 3}: the position jumps {step[r] * (t[r + 1] - t[r]):.4g} m in "
                         f"{t[r + 1] - t[r]:.4g} s, expected a continuous lap (<= {MAX_LAP_SPEED:g} m/s)")
    if track is not None:
        lo, hi = track.spec.arena.low - ARENA_TOL, track.spec.arena.high + ARENA_TOL
        out = np.flatnonzero(((p < lo) | (p > hi)).any(axis=1))
        if len(out):
            raise ValueError(f"{path}: row {out[0] + 2}: position {np.round(p[out[0]], 3).tolist()} lies outside "
                             f"the arena of {track.source}")
    if entry is not None:
        duration, rate = float(entry["duration"]), float(rate_hz or 100.0)
        rows = math.floor(duration * rate + 1e-6)
        if abs(t[-1] - duration) > 1e-5 + 1e-6 * duration or not rows + 1 <= len(t) <= rows + 2:
            raise ValueError(f"{path}: {len(t)} rows ending at t = {t[-1]:.6g} s, expected the manifest's lap: "
                             f"{rows + 1}-{rows + 2} rows at {rate:g} Hz ending at its duration {duration:g} s "
                             "(a truncated or foreign file?)")
