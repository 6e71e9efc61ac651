"""The episode dataset: one HDF5 file per episode plus an index (arrays of more than 1024 values
are chunked and LZF-compressed, the frames one chunk per frame; small arrays are stored plain).

Layout of ``<root>/``::

    index.json              one entry per complete episode (name, summary), rebuilt from the files
    <name>.h5               one episode (below); written as ``.<name>.h5.<host>-<pid>.tmp``, renamed when complete

Episode file (every array of :class:`bulletrace.types.Episode`, same names)::

    /t (N,) /state (N,13) /reference (N,13) /command (N,4) /expert_command (N,4)
    /policy_command (N,4) /expert_acting (N,) /label_fresh (N,) /solve_ok (N,) /frame_t (F,)
    /frames (F,H,W,3) uint8, chunked per frame (absent when frames were not kept)
    /front_end/<name> (F, ...) per-frame front-end outputs (tracks, attention features, small images)
    /estimate (N,13)        the drone's own state estimate (only for flights on ``state_source: estimate``)
    /extras/<name>/...      optional per-consumer data (gaze, ...), arrays or groups
    attrs: events (JSON), meta (JSON), summary (JSON), format_version, attrs_sha256
    every dataset: attr sha256 (of its dtype, shape and bytes; :mod:`bulletrace.files`)

Writes are atomic: an interrupted collection leaves at most a ``.tmp`` file, which is
ignored and overwritten; a re-run skips episodes whose file is complete (see
:func:`is_complete`). Reading checks every checksum of what it reads, the arrays' shapes
(one leading length per clock, 13 state columns, 4 command columns) and that times, states
and estimates are finite. A file that fails any check (truncated, damaged, edited) is a
:class:`CorruptEpisodeError` naming it; when a dataset is opened or resumed every file is
checked in full, and a bad one is reported with its path and dropped from the index, so the
next collection flies it again. Format 1 and 2 files (before the checksums) are still read,
with the shape and value checks only.
"""

from __future__ import annotations

import json
import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from bulletrace.files import atomic_output, content_sha256, host_tag, read_json, write_text_atomic
from bulletrace.types import Episode

FORMAT_VERSION = 3
READABLE_VERSIONS = (1, 2, 3)
CHECKSUMMED_VERSION = 3  # from this format on, every dataset and the JSON attributes carry a sha256
JSON_ATTRS = ("events", "meta", "summary")
ARRAYS = ("t", "state", "reference", "command", "expert_command", "policy_command", "expert_acting", "frame_t")
ARRAYS_V2 = ("label_fresh", "solve_ok")


class CorruptEpisodeError(ValueError):
    """An episode file cannot be read (truncated, damaged, or not an episode file); names the path."""

    def __init__(self, path: str | Path, why: str):
        self.path = str(path)
        super().__init__(f"{path}: not a readable bulletrace episode file ({why})")


def _json_default(o: Any):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _dataset(group: h5py.Group, key: str, arr: Any, **kw: Any) -> None:
    """Create dataset ``key`` holding ``arr``, with the sha256 of its content as an attribute."""
    if isinstance(arr, str):
        arr = str(arr)  # np.str_ too
        group.create_dataset(key, data=arr, dtype=h5py.string_dtype(), **kw)
        digest = content_sha256(arr.encode())  # h5py reads a string back as its UTF-8 bytes
    else:
        arr = np.asarray(arr)
        group.create_dataset(key, data=arr, **kw)
        digest = content_sha256(arr)
    group[key].attrs["sha256"] = digest


def _read_dataset(ds: h5py.Dataset, checked: bool) -> Any:
    """A dataset's value; with ``checked``, ValueError unless it matches its stored sha256."""
    val = ds[()]
    if checked:  # on the value as stored, before any decoding
        stored = ds.attrs.get("sha256")
        if stored is None:
            raise ValueError(f"{ds.name}: no checksum")
        if isinstance(stored, bytes):
            stored = stored.decode()
        if content_sha256(val) != stored:
            raise ValueError(f"{ds.name}: its content does not match its sha256 (damaged data)")
    return val.decode() if isinstance(val, bytes) else val


def _write_extras(group: h5py.Group, extras: dict[str, Any]) -> None:
    for key, value in extras.items():
        if isinstance(value, dict):
            _write_extras(group.create_group(key), value)
        elif isinstance(value, str):
            _dataset(group, key, value)
        else:
            arr = np.asarray(value)
            kw = {"compression": "lzf", "chunks": True} if arr.ndim >= 1 and arr.size > 1024 else {}
            _dataset(group, key, arr, **kw)


def _read_group(group: h5py.Group, checked: bool) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in group.items():
        out[k] = _read_group(v, checked) if isinstance(v, h5py.Group) else _read_dataset(v, checked)
    return out


def _attrs_sha256(texts: dict[str, str]) -> str:
    return content_sha256({k: texts.get(k, "") for k in JSON_ATTRS})


def write_episode(path: str | Path, episode: Episode, extras: dict[str, Any] | None = None,
                  summary: dict[str, Any] | None = None) -> Path:
    """Write ``episode`` to ``path`` (.h5) atomically: a temporary name, synced, renamed when complete.

    ``summary`` (the episode's index row) is stored too, so an index can be rebuilt from the files.
    """
    path = Path(path)
    if path.is_dir():  # checked first: h5py would write the whole temporary file before the rename fails
        raise IsADirectoryError(f"{path}: is a folder (expected an episode file to write)")
    with atomic_output(path) as tmp:  # .<name>.h5.<host>-<pid>.tmp (see EpisodeDataset._remove_stale_tmp)
        _write_episode_file(tmp, episode, extras, summary)
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
    return path


def _write_episode_file(tmp: Path, episode: Episode, extras: dict[str, Any] | None,
                        summary: dict[str, Any] | None) -> None:
    with h5py.File(tmp, "w") as f:
        for name in ARRAYS + ARRAYS_V2:
            _dataset(f, name, getattr(episode, name))
        if episode.estimate is not None:
            _dataset(f, "estimate", episode.estimate)
        if episode.front_end:
            g = f.create_group("front_end")
            for key, arr in episode.front_end.items():
                arr = np.asarray(arr)
                kw = {"compression": "lzf", "chunks": True} if arr.ndim >= 1 and arr.size > 1024 else {}
                _dataset(g, key, arr, **kw)
        if episode.frames is not None and len(episode.frames):
            fr = episode.frames
            _dataset(f, "frames", fr, chunks=(1, *fr.shape[1:]), compression="lzf")
        if extras:
            _write_extras(f.create_group("extras"), extras)
        texts = {"events": json.dumps(episode.events, default=_json_default),
                 "meta": json.dumps(episode.meta, default=_json_default),
                 "summary": json.dumps(summary or {}, default=_json_default)}
        for key, text in texts.items():
            f.attrs[key] = text
        f.attrs["attrs_sha256"] = _attrs_sha256(texts)
        f.attrs["format_version"] = FORMAT_VERSION


def _attr_text(f: h5py.File, key: str) -> str:
    v = f.attrs.get(key, "")
    return v.decode() if isinstance(v, bytes) else str(v)


def _json_attr(f: h5py.File, key: str) -> dict[str, Any]:
    try:
        value = json.loads(_attr_text(f, key) or "{}")
    except json.JSONDecodeError as e:
        raise ValueError(f"attribute {key!r} is not valid JSON ({e.msg})") from None
    if not isinstance(value, dict):
        raise ValueError(f"attribute {key!r} is a JSON {type(value).__name__}, expected an object")
    return value


def _check_shapes(ep: Episode) -> None:
    """ValueError unless the arrays have the documented shapes and finite times and states."""
    n = len(ep.t)
    want = {"t": (n,), "state": (n, 13), "reference": (n, 13), "command": (n, 4), "expert_command": (n, 4),
            "policy_command": (n, 4), "expert_acting": (n,), "label_fresh": (n,), "solve_ok": (n,)}
    if ep.estimate is not None:
        want["estimate"] = (n, 13)
    for name, shape in want.items():
        got = np.shape(getattr(ep, name))
        if got != shape:
            raise ValueError(f"{name} has shape {got}, expected {shape}")
    for name in ("t", "state", "estimate"):
        arr = getattr(ep, name)
        if arr is not None and not np.isfinite(arr).all():
            rows = np.flatnonzero(~np.isfinite(np.reshape(arr, (n, -1))).all(axis=1))
            raise ValueError(f"{name} holds NaN or inf (rows {rows[:5].tolist()})")
    if n > 1 and np.any(np.diff(ep.t) < 0):
        raise ValueError("t is not non-decreasing")
    nf = len(ep.frame_t)
    if np.ndim(ep.frame_t) != 1 or not np.isfinite(ep.frame_t).all():
        raise ValueError(f"frame_t has shape {np.shape(ep.frame_t)} or non-finite values, expected ({nf},) finite")
    if ep.frames is not None and (ep.frames.dtype != np.uint8 or ep.frames.ndim != 4 or ep.frames.shape[0] != nf
                                  or ep.frames.shape[3] != 3):
        raise ValueError(f"frames have shape {ep.frames.shape} {ep.frames.dtype}, expected ({nf}, H, W, 3) uint8")
    for key, arr in ep.front_end.items():
        if np.ndim(arr) < 1 or len(arr) != nf:
            raise ValueError(f"front_end/{key} has shape {np.shape(arr)}, expected ({nf}, ...) (one row per frame)")


def read_episode(path: str | Path, frames: bool = True) -> tuple[Episode, dict[str, Any]]:
    """Read an episode file; returns the episode and its extras (nested dict of arrays).

    Every checksum of what is read is checked (format 3), and the shapes and values (see the
    module docstring). Raises :class:`CorruptEpisodeError` (naming the path) when the file
    cannot be read or fails a check.
    """
    try:
        with h5py.File(path, "r") as f:
            version = int(f.attrs.get("format_version", -1))
            if version not in READABLE_VERSIONS:
                raise CorruptEpisodeError(path, f"episode format {version}, this bulletrace reads "
                                                f"{', '.join(map(str, READABLE_VERSIONS))}")
            checked = version >= CHECKSUMMED_VERSION
            if checked:
                texts = {k: _attr_text(f, k) for k in JSON_ATTRS}
                if _attr_text(f, "attrs_sha256") != _attrs_sha256(texts):
                    raise ValueError("its events/meta/summary attributes do not match attrs_sha256 (damaged)")
            arrays = {name: _read_dataset(f[name], checked) for name in ARRAYS}
            if version >= 2:
                arrays.update({name: _read_dataset(f[name], checked).astype(bool) for name in ARRAYS_V2})
            front = ({k: _read_dataset(v, checked) for k, v in f["front_end"].items()} if "front_end" in f else {})
            fr = _read_dataset(f["frames"], checked) if frames and "frames" in f else None
            extras = _read_group(f["extras"], checked) if "extras" in f else {}
            est = _read_dataset(f["estimate"], checked) if "estimate" in f else None
            ep = Episode(**arrays, frames=fr, events=_json_attr(f, "events"), meta=_json_attr(f, "meta"),
                         front_end=front, estimate=est)
            _check_shapes(ep)
    except CorruptEpisodeError:
        raise
    except (OSError, KeyError, ValueError, TypeError, AttributeError) as e:  # h5py reports damage as OSError/KeyError
        raise CorruptEpisodeError(path, f"{type(e).__name__}: {e}") from None
    ep.expert_acting = ep.expert_acting.astype(bool)
    return ep, extras


def check_episode(path: str | Path) -> str | None:
    """None when ``path`` is a complete, undamaged episode file (every array read and checked),
    else why not (one line).
    """
    try:
        read_episode(path, frames=True)
    except CorruptEpisodeError as e:
        return str(e)
    return None


def is_complete(path: str | Path) -> bool:
    """True when ``path`` is a readable episode file (renamed into place after a full write)
    whose every checksum, shape and value passes :func:`read_episode`'s checks.
    """
    return check_episode(path) is None


class EpisodeDataset:
    """A folder of episode files with an index; safe to resume after an interruption."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.index_path = self.root / "index.json"
        self.index: dict[str, dict] = {}
        self._remove_stale_tmp()
        self._load_index()

    def _remove_stale_tmp(self) -> None:
        """Delete temporary files left by writers of *this host* that are gone (e.g. killed with
        kill -9). A file owned by another host is left alone: on shared storage its writer may
        be alive (in bulletrace only the driver writes, but a folder may be shared by drivers).
        """
        host = host_tag()
        for p in self.root.glob(".*.tmp"):
            owner = p.name.rsplit(".", 2)[-2]
            owner_host, _, pid_text = owner.rpartition("-")
            if owner_host not in ("", host) or not pid_text.isdigit():
                continue
            try:
                os.kill(int(pid_text), 0)  # still running: a concurrent writer, leave it
            except ProcessLookupError:
                p.unlink(missing_ok=True)
            except PermissionError:
                pass

    def _load_index(self) -> None:
        if self.index_path.exists():
            try:  # the index is rebuilt from the files, so a damaged one costs nothing but a warning
                self.index = read_json(self.index_path, "an episode index (index.json)")
                if not all(isinstance(v, dict) for v in self.index.values()):
                    raise ValueError(f"{self.index_path}: entries are not objects")
            except ValueError as e:
                warnings.warn(f"{e}; rebuilt from the episode files", RuntimeWarning, stacklevel=3)
                self.index = {}
        # The files are the truth: drop entries without a readable file (reported: the next
        # collection flies them again), add complete files the index missed (a stop between
        # the rename and the index update).
        why = {str(p): check_episode(p) for p in sorted(self.root.glob("*.h5"))}
        self.corrupt = sorted(p for p, w in why.items() if w is not None)
        if self.corrupt:
            warnings.warn(f"{self.root}: {len(self.corrupt)} corrupt episode file(s) dropped from the index "
                          f"(they are flown again by the next collection): "
                          f"{'; '.join(str(why[p]) for p in self.corrupt[:5])}"
                          f"{' ...' if len(self.corrupt) > 5 else ''}", RuntimeWarning, stacklevel=3)
        bad = {Path(p).stem for p in self.corrupt}
        old = self.index
        self.index = {k: v for k, v in old.items() if (self.root / f"{k}.h5").exists() and k not in bad}
        changed = sorted(set(old) - set(self.index) - bad)  # corrupt files: said above
        for p in sorted(self.root.glob("*.h5")):
            if p.stem in bad:
                continue
            with h5py.File(p, "r") as f:  # checked in full above: its summary is what was written
                stored = _json_attr(f, "summary")
                summary = stored or _json_attr(f, "events")
            if p.stem not in self.index:
                self.index[p.stem] = {**summary, "recovered": True}
            elif stored and {k: v for k, v in self.index[p.stem].items() if k != "recovered"} != stored:
                self.index[p.stem] = dict(stored)  # an entry edited or damaged in index.json: the file's row
                changed.append(p.stem)
        if changed:
            warnings.warn(f"{self.index_path}: {len(changed)} entr{'y' if len(changed) == 1 else 'ies'} without "
                          f"a file or unlike its file's summary, taken from the files: {', '.join(changed[:5])}"
                          f"{' ...' if len(changed) > 5 else ''}", RuntimeWarning, stacklevel=3)
        if bad or changed:
            self._save_index()

    def path(self, name: str) -> Path:
        """The file of episode ``name`` in this folder."""
        return self.root / f"{name}.h5"

    def has(self, name: str) -> bool:
        """True when the episode is in the index (its file was checked in full when the dataset
        was opened, or written by this object) and its file is still there.
        """
        return name in self.index and self.path(name).exists()

    def add(self, name: str, episode: Episode, summary: dict | None = None, extras: dict | None = None) -> Path:
        """Write one episode and record it in the index (both atomically)."""
        p = write_episode(self.path(name), episode, extras, summary)
        self.index[name] = summary or {}
        self._save_index()
        return p

    def record(self, name: str, summary: dict | None = None) -> None:
        """Record an episode file written elsewhere (e.g. by a worker) in the index."""
        why = check_episode(self.path(name)) if self.path(name).exists() else "no such file"
        if why is not None:
            raise FileNotFoundError(f"{self.path(name)}: no complete episode file to record ({why})")
        self.index[name] = summary or {}
        self._save_index()

    def _save_index(self) -> None:
        write_text_atomic(self.index_path, json.dumps(self.index, indent=1, sort_keys=True, default=_json_default))

    def names(self) -> list[str]:
        """The episodes in the index, in the order they were added."""
        return sorted(self.index)

    def __len__(self) -> int:
        return len(self.index)

    def __iter__(self) -> Iterator[tuple[str, Episode, dict]]:
        for name in self.names():
            ep, extras = read_episode(self.path(name))
            yield name, ep, extras
