"""The episode dataset: one compressed, chunked HDF5 file per episode plus an index.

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
    attrs: events (JSON), meta (JSON), summary (JSON), format_version

Writes are atomic: an interrupted collection leaves at most a ``.tmp`` file, which is
ignored and overwritten; a re-run skips episodes whose file is complete (see
:func:`is_complete`). A corrupt episode file (truncated, damaged) is reported with its path
and dropped from the index when the dataset is opened, so the next collection flies it again.
Format 1 files (before ``label_fresh``/``solve_ok``/``front_end``) are still read.
"""

from __future__ import annotations

import json
import os
import socket
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from bulletrace.types import Episode

FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
ARRAYS = ("t", "state", "reference", "command", "expert_command", "policy_command", "expert_acting", "frame_t")
ARRAYS_V2 = ("label_fresh", "solve_ok")


class CorruptEpisodeError(ValueError):
    """An episode file cannot be read (truncated, damaged, or not an episode file); names the path."""

    def __init__(self, path: str | Path, why: str):
        self.path = str(path)
        super().__init__(f"{path}: not a readable bulletrace episode file ({why})")


def _host() -> str:
    """This machine's name as it appears in temporary file names (no dots or dashes)."""
    return socket.gethostname().replace(".", "_").replace("-", "_") or "host"


def _owner() -> str:
    """``<host>-<pid>``: who writes a temporary file (see EpisodeDataset._remove_stale_tmp)."""
    return f"{_host()}-{os.getpid()}"


def _json_default(o: Any):
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _write_extras(group: h5py.Group, extras: dict[str, Any]) -> None:
    for key, value in extras.items():
        if isinstance(value, dict):
            _write_extras(group.create_group(key), value)
        elif isinstance(value, str):
            group.create_dataset(key, data=value, dtype=h5py.string_dtype())
        else:
            arr = np.asarray(value)
            kw = {"compression": "lzf", "chunks": True} if arr.ndim >= 1 and arr.size > 1024 else {}
            group.create_dataset(key, data=arr, **kw)


def _read_group(group: h5py.Group) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in group.items():
        if isinstance(v, h5py.Group):
            out[k] = _read_group(v)
        else:
            val = v[()]
            out[k] = val.decode() if isinstance(val, bytes) else val
    return out


def write_episode(path: str | Path, episode: Episode, extras: dict[str, Any] | None = None,
                  summary: dict[str, Any] | None = None) -> Path:
    """Write ``episode`` to ``path`` (.h5) atomically: a temporary name, synced, renamed when complete.

    ``summary`` (the episode's index row) is stored too, so an index can be rebuilt from the files.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{_owner()}.tmp")
    with h5py.File(tmp, "w") as f:
        for name in ARRAYS + ARRAYS_V2:
            f.create_dataset(name, data=getattr(episode, name))
        if episode.estimate is not None:
            f.create_dataset("estimate", data=episode.estimate)
        if episode.front_end:
            g = f.create_group("front_end")
            for key, arr in episode.front_end.items():
                arr = np.asarray(arr)
                kw = {"compression": "lzf", "chunks": True} if arr.ndim >= 1 and arr.size > 1024 else {}
                g.create_dataset(key, data=arr, **kw)
        if episode.frames is not None and len(episode.frames):
            fr = episode.frames
            f.create_dataset("frames", data=fr, chunks=(1, *fr.shape[1:]), compression="lzf")
        if extras:
            _write_extras(f.create_group("extras"), extras)
        f.attrs["events"] = json.dumps(episode.events, default=_json_default)
        f.attrs["meta"] = json.dumps(episode.meta, default=_json_default)
        f.attrs["summary"] = json.dumps(summary or {}, default=_json_default)
        f.attrs["format_version"] = FORMAT_VERSION
    with open(tmp, "rb+") as fh:
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


def read_episode(path: str | Path, frames: bool = True) -> tuple[Episode, dict[str, Any]]:
    """Read an episode file; returns the episode and its extras (nested dict of arrays).

    Raises :class:`CorruptEpisodeError` (naming the path) when the file cannot be read.
    """
    try:
        with h5py.File(path, "r") as f:
            version = int(f.attrs.get("format_version", -1))
            if version not in READABLE_VERSIONS:
                raise CorruptEpisodeError(path, f"episode format {version}, this bulletrace reads "
                                                f"{', '.join(map(str, READABLE_VERSIONS))}")
            arrays = {name: f[name][()] for name in ARRAYS}
            if version >= 2:
                arrays.update({name: f[name][()].astype(bool) for name in ARRAYS_V2})
            front = {k: v[()] for k, v in f["front_end"].items()} if "front_end" in f else {}
            fr = f["frames"][()] if frames and "frames" in f else None
            extras = _read_group(f["extras"]) if "extras" in f else {}
            est = f["estimate"][()] if "estimate" in f else None
            ep = Episode(**arrays, frames=fr, events=json.loads(f.attrs["events"]),
                         meta=json.loads(f.attrs["meta"]), front_end=front, estimate=est)
    except CorruptEpisodeError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as e:  # h5py reports damage as OSError/KeyError
        raise CorruptEpisodeError(path, f"{type(e).__name__}: {e}") from None
    ep.expert_acting = ep.expert_acting.astype(bool)
    return ep, extras


def is_complete(path: str | Path) -> bool:
    """True when ``path`` is a readable episode file (renamed into place after a full write)."""
    try:
        with h5py.File(path, "r") as f:
            version = int(f.attrs.get("format_version", -1))
            needed = ARRAYS + (ARRAYS_V2 if version >= 2 else ())
            return (version in READABLE_VERSIONS and all(n in f for n in needed)
                    and all(k in f.attrs for k in ("events", "meta")))
    except (OSError, KeyError, ValueError):
        return False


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
        be alive (in bulletrace only the driver writes, but a folder may be shared by drivers)."""
        host = _host()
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
            try:
                self.index = json.loads(self.index_path.read_text())
            except (json.JSONDecodeError, UnicodeDecodeError):
                self.index = {}
        # The files are the truth: drop entries without a readable file (reported: the next
        # collection flies them again), add complete files the index missed (a stop between
        # the rename and the index update).
        self.corrupt = sorted(str(p) for p in self.root.glob("*.h5") if not is_complete(p))
        if self.corrupt:
            warnings.warn(f"{self.root}: {len(self.corrupt)} corrupt episode file(s) dropped from the index "
                          f"(they are flown again by the next collection): {', '.join(self.corrupt)}",
                          RuntimeWarning, stacklevel=3)
        bad = {Path(p).stem for p in self.corrupt}
        self.index = {k: v for k, v in self.index.items() if (self.root / f"{k}.h5").exists() and k not in bad}
        for p in sorted(self.root.glob("*.h5")):
            if p.stem not in self.index and p.stem not in bad:
                with h5py.File(p, "r") as f:
                    summary = json.loads(f.attrs.get("summary", "{}")) or json.loads(f.attrs["events"])
                self.index[p.stem] = {**summary, "recovered": True}
        if bad:
            self._save_index()

    def path(self, name: str) -> Path:
        return self.root / f"{name}.h5"

    def has(self, name: str) -> bool:
        return self.path(name).exists() and is_complete(self.path(name))

    def add(self, name: str, episode: Episode, summary: dict | None = None, extras: dict | None = None) -> Path:
        """Write one episode and record it in the index (both atomically)."""
        p = write_episode(self.path(name), episode, extras, summary)
        self.index[name] = summary or {}
        self._save_index()
        return p

    def record(self, name: str, summary: dict | None = None) -> None:
        """Record an episode file written elsewhere (e.g. by a worker) in the index."""
        if not self.has(name):
            raise FileNotFoundError(f"{self.path(name)}: no complete episode file to record")
        self.index[name] = summary or {}
        self._save_index()

    def _save_index(self) -> None:
        tmp = self.index_path.with_name(f".index.json.{_owner()}.tmp")
        tmp.write_text(json.dumps(self.index, indent=1, sort_keys=True, default=_json_default))
        os.replace(tmp, self.index_path)

    def names(self) -> list[str]:
        return sorted(self.index)

    def __len__(self) -> int:
        return len(self.index)

    def __iter__(self) -> Iterator[tuple[str, Episode, dict]]:
        for name in self.names():
            ep, extras = read_episode(self.path(name))
            yield name, ep, extras
