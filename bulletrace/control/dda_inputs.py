"""What the DDA network is fed: the state features and the window of steps it sees.

:func:`window_indices` is the one history rule, used online (the controller's :class:`History`)
and offline (training, :class:`FrameWindows`): the window of step k holds steps k−H+1 .. k, and
steps before the first one are copies of the first step (the history at the start of a flight is
the first observation repeated).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch

from bulletrace.geometry import quat_to_rot


def state_features(state: np.ndarray, reference: np.ndarray, position: bool = False) -> np.ndarray:
    """(…, 30) float32: R (9), v, ω of ``state`` (…, 13) then of ``reference`` (…, 13); with
    ``position`` (…, 33): then p − p_ref (world m), the oracle's extra input.
    """
    state, reference = np.asarray(state, dtype=float), np.asarray(reference, dtype=float)

    def part(x):
        r = quat_to_rot(x[..., 3:7]).reshape(*x.shape[:-1], 9)
        return np.concatenate([r, x[..., 7:10], x[..., 10:13]], axis=-1)

    parts = [part(state), part(reference)] + ([state[..., :3] - reference[..., :3]] if position else [])
    return np.concatenate(parts, axis=-1).astype(np.float32)


def window_indices(k: int | np.ndarray, history: int) -> np.ndarray:
    """Rows of the window ending at step ``k`` (oldest first), steps before 0 clamped to 0.

    ``k`` may be an array of steps: the result is then (len(k), history).
    """
    k = np.asarray(k)
    idx = k[..., None] - np.arange(history - 1, -1, -1)
    return np.maximum(idx, 0)


class FrameWindows(NamedTuple):
    """A batch's visual windows as its distinct steps and an index into them (training's form).

    ``frames`` (U, ...): each distinct front-end output the batch's windows hold, once;
    ``rows`` (B, H) int64: the row of ``frames`` at each step of each window, oldest first. The
    network ticks at 25 Hz and the camera at 15 Hz, so a window of 8 steps holds about 5
    distinct frames: a branch's per-step layers then run on U ≈ 5/8 of the B·H steps.
    """

    frames: torch.Tensor
    rows: torch.Tensor

    @classmethod
    def select(cls, frames: np.ndarray, ids: np.ndarray) -> FrameWindows:
        """The windows whose steps are rows ``ids`` (B, H) of ``frames`` (N, ...), each distinct row once."""
        distinct, rows = np.unique(ids, return_inverse=True)  # rows: (B, H) or flat, by numpy version
        return cls(torch.from_numpy(frames[distinct]), torch.from_numpy(rows.reshape(ids.shape).astype(np.int64)))

    def full(self) -> torch.Tensor:
        """The (B, H, ...) windows, every step spelled out."""
        return self.frames[self.rows]


class History:
    """The controller's online window: one entry per network step, read with :func:`window_indices`."""

    def __init__(self, history: int):
        self.history = int(history)
        self.reset()

    def reset(self) -> None:
        """Forget every step (the next push fills the window with copies of it)."""
        self._items: list[dict[str, np.ndarray]] = []

    def push(self, item: dict[str, np.ndarray]) -> None:
        """Append one network step's inputs (``state`` and the branch's ``visual``), dropping the oldest."""
        self._items.append(item)
        if len(self._items) > self.history:  # only the last H are ever read
            self._items.pop(0)

    def window(self) -> dict[str, np.ndarray]:
        """Name -> (H, ...) arrays of the current window."""
        if not self._items:
            raise RuntimeError("empty history: push the first step before reading the window")
        n = len(self._items)
        rows = window_indices(n - 1, self.history)
        return {key: np.stack([self._items[i][key] for i in rows]) for key in self._items[0]}
