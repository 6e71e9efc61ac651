"""The MPC's reference windows, read from one table sampled ahead when solves fall on a time grid.

Every solve needs the reference at t + j·h, j = 0 … 2N (h = dt/2: the nodes and the interval
midpoints). Sampling 41 times costs ~0.1 ms of numpy calls, a sixth of a solve, though flights
solve at a fixed rate along one lap, so consecutive windows overlap in all but a few times.
:class:`ReferenceGrid` notices that: when a solve's time lies a whole number of grid steps
g = h/k after the previous solve's, it samples the reference once on that grid for the next
~``ahead`` solves and slices every later window out of the table. Times off the grid (a
teacher's progress times, the first solve of a flight) are sampled as before.

A reference is taken to be immutable: the same object returns the same samples. The windows
equal a direct sample to the rounding of the sample times (~1e-15 s).
"""

from __future__ import annotations

import math

import numpy as np

from bulletrace.types import Reference

_MAX_STRIDE = 20  # g = h/k for k ≤ this: 20, 25, 40, 50, 100 Hz solves against h = 0.05 s all fit
_TOL = 1e-9  # s: how close a time must lie to a grid point to be read from the table


class ReferenceGrid:
    """Reference samples (p, q, v; c, ω) at t + j·``h`` for j = 0 … 2·``steps``.

    ``ahead``: how many solves of the observed spacing one table covers; ``max_rows`` caps
    its size (a 4096 × 14 table is 0.46 MB).
    """

    def __init__(self, steps: int, h: float, ahead: int = 200, max_rows: int = 4096):
        self.steps, self.h, self.ahead, self.max_rows = int(steps), float(h), int(ahead), int(max_rows)
        self._tau = np.arange(2 * self.steps + 1) * self.h
        self.reset()

    def reset(self) -> None:
        """Forget the table and the previous solve's time."""
        self._ref: Reference | None = None
        self._last_t: float | None = None
        self._table: np.ndarray | None = None  # (M, 14) = p, q, v, c, ω at g0 + i·g
        self._g0 = self._g = 0.0
        self._stride = 1
        self.tables_built = 0  # how many times a table was sampled (tests and benchmarks read it)

    def window(self, t: float, reference: Reference) -> tuple[np.ndarray, np.ndarray]:
        """(Xr (N+1, 10) = p, q, v at the nodes t + 2j·h; Ur (N, 4) = c, ω at the midpoints).

        The quaternions are as sampled (not made sign-continuous).
        """
        if reference is not self._ref:
            self._ref, self._last_t, self._table = reference, None, None
        rows = self._from_table(t)
        if rows is None:
            spacing = self._grid_spacing(t)
            if spacing is not None:
                self._build(t, *spacing)
                rows = self._from_table(t)
        self._last_t = float(t)
        if rows is None:
            rows = _rows(reference.sample(t + self._tau))
        return rows[0::2, :10], rows[1::2, 10:]

    def _from_table(self, t: float) -> np.ndarray | None:
        if self._table is None:
            return None
        x = (t - self._g0) / self._g
        i = int(round(x))
        span = 2 * self.steps * self._stride
        if i < 0 or i + span >= len(self._table) or abs(x - i) * self._g > _TOL + 1e-12 * abs(t):
            return None
        return self._table[i:i + span + 1:self._stride]

    def _grid_spacing(self, t: float) -> tuple[float, int] | None:
        """(g, k) with g = h/k such that t lies a whole number of steps g after the previous solve."""
        if self._last_t is None:
            return None
        d = t - self._last_t
        if not d > 0:
            return None
        for k in range(1, _MAX_STRIDE + 1):
            g = self.h / k
            n = round(d / g)
            if n >= 1 and abs(d - n * g) <= _TOL + 1e-12 * abs(t):
                return g, k
        return None

    def _build(self, t: float, g: float, k: int) -> None:
        d = t - (self._last_t if self._last_t is not None else t)
        span = 2 * self.steps * k
        rows = min(span + 1 + max(int(math.ceil(self.ahead * d / g)), 1), max(self.max_rows, span + 2))
        assert self._ref is not None
        self._table = _rows(self._ref.sample(t + np.arange(rows) * g))
        self._g0, self._g, self._stride = float(t), g, k
        self.tables_built += 1


def _rows(s) -> np.ndarray:
    """(M, 14) = p, q, v, c, ω of a reference sample."""
    return np.column_stack([np.asarray(s.p, dtype=float), np.asarray(s.q, dtype=float),
                            np.asarray(s.v, dtype=float), np.asarray(s.thrust, dtype=float),
                            np.asarray(s.omega, dtype=float)])
