"""Shared test scaffolding (not part of the library)."""

from __future__ import annotations

import numpy as np

from bulletrace.geometry import GRAVITY


class HoverPolicy:
    """Constant level-hover command (c = g, ω = 0) at ``rate_hz`` (a :class:`bulletrace.types.Policy`)."""

    def __init__(self, rate_hz: float = 100.0):
        self.rate_hz = rate_hz

    def reset(self) -> None:
        pass

    def act(self, obs) -> np.ndarray:
        return np.array([GRAVITY, 0.0, 0.0, 0.0])
