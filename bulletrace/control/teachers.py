"""Teachers: what the MPC expert tracks when it labels a student's states.

- ``time`` (the paper's): the expert tracks the flight's own reference lap at the clock time.
  Its label corrects the error to a *time-indexed* point, early or late along the path as much
  as beside it, which no camera sees (docs/experiments.md, the teacher probe).
- ``line`` (ours): the expert tracks the lap set's optimised racing line
  (:func:`bulletrace.trajectory.nominal_lap`, the same line for every lap, fixed relative to
  the gates, at the lap's lap time) from the drone's *progress* along it, τ(p): the line's
  time whose position is nearest the drone's, searched forward from the previous τ. The
  label is then a function of the drone's state relative to the gates, not of the clock.

:class:`LineTeacher` wraps an :class:`~bulletrace.control.mpc.MPCExpert` as a
:class:`bulletrace.types.Policy`; :func:`progress_times` is the same search over a recorded
flight (the teacher probe relabels with it).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from bulletrace.types import Observation

TEACHERS: tuple[str, ...] = ("time", "line")

PROGRESS_WINDOW: tuple[float, float] = (-0.3, 0.6)  # s around the previous τ searched for the nearest point
PROGRESS_STEP = 0.005  # s between candidate times


def next_progress(tau: float, p: np.ndarray, line: Any, window: tuple[float, float] = PROGRESS_WINDOW,
                  step: float = PROGRESS_STEP) -> float:
    """τ (s): the time within ``window`` of the previous ``tau`` whose line position is nearest
    ``p`` (world m). The line extends straight beyond its ends (``ReferenceLap.sample``).
    """
    cand = tau + np.arange(window[0], window[1] + 1e-9, step)
    d = np.linalg.norm(line.sample(cand).p - np.asarray(p, dtype=float)[:3], axis=1)
    return float(cand[int(np.argmin(d))])


def progress_times(p: np.ndarray, t: np.ndarray, line: Any, window: tuple[float, float] = PROGRESS_WINDOW,
                   step: float = PROGRESS_STEP) -> np.ndarray:
    """τ (N,) s for positions ``p`` (N, 3) flown at clock times ``t``, starting the search at ``t[0]``."""
    taus = np.empty(len(t))
    tau = float(t[0])
    for i, pi in enumerate(p):
        tau = next_progress(tau, pi, line, window, step)
        taus[i] = tau
    return taus


class LineTeacher:
    """The ``line`` teacher: the MPC tracking ``line`` from the drone's progress along it.

    ``act(obs)`` updates τ from ``obs.state`` (the first tick starts the search at ``obs.t``)
    and returns the expert's command for (τ, state, line); ``tracked`` is the line's position
    at the latest τ (world m), which a position takeover measures the error to.
    """

    def __init__(self, expert: Any, line: Any):
        self.expert, self.line = expert, line
        self.tau: float | None = None
        self.tracked: np.ndarray | None = None
        self.errors: list[float] = []  # |p - line(τ)| (m) at every tick of the flight

    @property
    def rate_hz(self) -> float:
        """Hz: the wrapped MPC's rate."""
        return float(self.expert.rate_hz)

    @property
    def last_success(self) -> bool:
        """Whether the last solve succeeded."""
        return bool(self.expert.last_success)

    @property
    def failures(self) -> int:
        """Failed solves since the last reset."""
        return int(self.expert.failures)

    def reset(self) -> None:
        """Start a flight: the MPC's warm start and the progress along the line are reset."""
        self.expert.reset()
        self.tau, self.tracked, self.errors = None, None, []

    def act(self, obs: Observation) -> np.ndarray:
        """The MPC's command tracking the line from the drone's progress along it (not the clock)."""
        self.tau = next_progress(float(obs.t) if self.tau is None else self.tau, obs.state[:3], self.line)
        self.tracked = np.asarray(self.line.sample(self.tau).p, dtype=float).reshape(3)
        self.errors.append(float(np.linalg.norm(np.asarray(obs.state[:3], dtype=float) - self.tracked)))
        self.expert.last_result = self.expert.solve(self.tau, obs.state, self.line)
        return self.expert.last_result.command

    def tracking_error(self, obs: Observation) -> float:
        """|p − line(τ)| (m) at the latest tick (the teacher has acted on it)."""
        if self.tracked is None:
            raise ValueError("the line teacher has not acted yet")
        return float(np.linalg.norm(np.asarray(obs.state[:3], dtype=float) - self.tracked))
