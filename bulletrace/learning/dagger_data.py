"""DAgger's aggregated training data: network-rate episodes turned into (window, label) samples.

A sample is one network tick k of a flight with a fresh, successful expert label: its
inputs are the window of steps k−H+1 .. k (:func:`bulletrace.control.dda_inputs.window_indices`,
clamped at the flight's first step, exactly as the controller builds it online) — the
state features of each row and the branch's front-end output of the latest frame at that
row — and its label the expert's command at k. Episodes are recorded at the network
rate, so rows are ticks.
"""

from __future__ import annotations

from collections.abc import Set as AbstractSet
from pathlib import Path
from typing import Any

import numpy as np
import torch

from bulletrace.control.dda import VISUAL_KEY
from bulletrace.control.dda_inputs import FrameWindows, state_features
from bulletrace.control.privileged import episode_rng, features_from_measurement, privileged_features
from bulletrace.dataset import read_episode
from bulletrace.sim.race import next_gate_at
from bulletrace.types import Episode


class DaggerData:
    """Samples from the flights added with :meth:`add_file` / :meth:`add_episode`.

    Args:
        branch: the controller branch (which front-end output is the visual input).
        history: H, steps per window.
        val_laps: laps whose flights are validation data.
        drop_error_m: flights whose summary says ``used`` False are skipped (counted in ``dropped``).
    """

    def __init__(self, branch: str, history: int, val_laps: AbstractSet[str] = frozenset(), drop_error_m: float = 1.5,
                 position: bool = False, privileged: str = "none", tracks: dict[str, Any] | None = None):
        self.branch, self.history = branch, int(history)
        self.position = bool(position)  # the oracle's p - p_ref in the state features
        # A ladder rung's gate measurement (control.privileged), computed on the track each flight names.
        self.privileged, self.tracks = privileged, dict(tracks or {})
        self.key = VISUAL_KEY.get(branch)
        self.val_laps = set(val_laps)
        self.drop_error_m = drop_error_m
        self._parts: list[dict[str, np.ndarray]] = []
        self._cat: dict[str, np.ndarray] | None = None
        self.dropped = 0

    def add_file(self, path: str | Path, row: dict[str, Any]) -> None:
        """Add a flight's rows from its episode file (to validation on a validation lap; a flight its
        ``row`` marks as not ``used`` is counted as dropped).
        """
        if not row.get("used", True):
            self.dropped += 1
            return
        ep, _ = read_episode(path, frames=False)
        # Validation laps are the own track's (a flight on an extra track carries its ``track``).
        val = row.get("lap") in self.val_laps and not row.get("track")
        self.add_episode(ep, split="val" if val else "train",
                         name=str(row.get("episode", Path(path).stem)))

    def add_episode(self, ep: Episode, split: str = "train", name: str | None = None) -> None:
        """Add one flight recorded at the network rate (rows = ticks). Flights are ordered by
        ``name`` (default: the order added), so the samples do not depend on which worker
        finished first or on a resume.
        """
        n = len(ep.t)
        labels = ep.expert_command.astype(np.float32)
        ok = ep.label_fresh & ep.solve_ok & np.isfinite(labels).all(axis=1)
        seen = ep.estimate if ep.estimate is not None else ep.state  # what the network saw in flight
        state = state_features(seen, ep.reference, self.position)
        if self.privileged != "none":
            state = np.hstack([state, self._privileged(ep, seen, name)])
        part = {"state": state, "label": np.nan_to_num(labels),
                "ok": ok, "split": np.full(n, split == "val"),
                "name": name if name is not None else f"{len(self._parts):08d}"}
        if self.key is not None:
            if self.key not in ep.front_end:
                raise ValueError(f"episode {ep.meta.get('lap', '?')}: no '{self.key}' front-end output for the "
                                 f"{self.branch} branch (flown with another front end?)")
            part["visual"] = np.asarray(ep.front_end[self.key])
            part["frame"] = np.maximum(ep.frame_index(ep.t), 0)
        self._parts.append(part)
        self._cat = None

    def _privileged(self, ep: Episode, seen: np.ndarray, name: str | None) -> np.ndarray:
        """The rung's values for every row, as the controller computes them live (same function)."""
        key = ep.meta.get("track_file") or ep.meta.get("track")
        track = self.tracks.get(key) if key in self.tracks else self.tracks.get("")
        if track is None:
            raise ValueError(f"the privileged input {self.privileged!r} needs the track of episode "
                             f"{name or ep.meta.get('lap', '?')} ({key!r})")
        gate = next_gate_at(ep.events.get("gate_times", []), ep.t, track.n_gates)
        if "gate" in ep.front_end:  # flown with a GateNet front end: what it measured, frame by frame
            frame = np.maximum(ep.frame_index(ep.t), 0)
            return features_from_measurement(self.privileged, track, gate, seen, ep.reference,
                                             ep.front_end["gate"][frame], ep.front_end["gate_visible"][frame],
                                             ep.t, {})
        return privileged_features(self.privileged, track, gate, seen, ep.reference,
                                   episode_rng(name or str(ep.meta.get("lap", ""))), ep.t, {})

    def _data(self) -> dict[str, np.ndarray]:
        if self._cat is None:
            if not self._parts:
                raise ValueError("no DAgger data yet: every flight so far was dropped")
            self._parts.sort(key=lambda p: p["name"])
            cat = {k: np.concatenate([p[k] for p in self._parts]) for k in ("state", "label", "ok", "split")}
            lens = [len(p["state"]) for p in self._parts]
            cat["start"] = np.repeat(np.cumsum([0] + lens[:-1]), lens)  # each row's flight's first row
            if self.key is not None:
                cat["visual"] = np.concatenate([p["visual"] for p in self._parts])
                f_off = np.cumsum([0] + [len(p["visual"]) for p in self._parts[:-1]])
                cat["frame"] = np.concatenate([p["frame"] + o for p, o in zip(self._parts, f_off)])
            self._cat = cat
        return self._cat

    def __len__(self) -> int:
        return len(self.samples("train")) + len(self.samples("val")) if self._parts else 0

    def samples(self, split: str = "train") -> np.ndarray:
        """Global row indices of the labelled ticks of ``split`` ('train' or 'val')."""
        if not self._parts:
            return np.zeros(0, dtype=np.int64)
        d = self._data()
        return np.flatnonzero(d["ok"] & (d["split"] == (split == "val")))

    def windows(self, idx: np.ndarray) -> np.ndarray:
        """(B, H) rows of each sample's window, clamped at its flight's first row."""
        d = self._data()
        idx = np.asarray(idx)
        rows = idx[:, None] - np.arange(self.history - 1, -1, -1)
        return np.maximum(rows, d["start"][idx][:, None])

    def batch(self, idx: np.ndarray) -> tuple[torch.Tensor, FrameWindows | None, torch.Tensor]:
        """(state (B, H, 30), visual or None, label (B, 4)) tensors for samples ``idx``; the visual
        windows as their distinct frames and an index (:class:`~bulletrace.control.dda_inputs.FrameWindows`).
        """
        d = self._data()
        rows = self.windows(idx)
        state = torch.from_numpy(d["state"][rows])
        visual = FrameWindows.select(d["visual"], d["frame"][rows]) if self.key is not None else None
        return state, visual, torch.from_numpy(d["label"][np.asarray(idx)])

    def normalisation_arrays(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """(state rows, per-step visual inputs, labels) of the training samples, for fitting."""
        d = self._data()
        idx = self.samples("train")
        if len(idx) == 0:
            raise ValueError("no training samples to fit the normalisation on")
        visual = d["visual"][d["frame"][idx]] if self.key in ("tracks", "attention") else None
        return d["state"][idx], visual, d["label"][idx]
