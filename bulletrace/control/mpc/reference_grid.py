"""The MPC's reference windows, read from one table sampled ahead when solves fall on a time grid.

Every solve needs the reference at t + j·h, j = 0 … 2N (h = dt/2: the nodes and the interval
midpoints). Sampling 41 times costs ~0.1 ms of numpy calls, a sixth of a solve, though flights
solve at a fixed rate along one lap, so consecutive windows overlap in all but a few times.
:class:`ReferenceGrid` notices that: when two consecutive intervals between solves are equal and a
whole number of grid steps g = h/k, it samples the reference once on that grid for the next
~``ahead`` solves (not past the reference's end plus a horizon) and slices every later window out
of the table. Other times (a teacher's progress times, the first solves of a flight, rates that do
not divide the physics rate evenly) are sampled as before.

A reference is taken to be immutable: the same object returns the same samples
(:class:`bulletrace.types.Reference`). A window read from the table is the reference at times
within ``_TOL`` (~1e-12 s) of its own, so it differs from a direct sample by at most that times the
reference's rate of change (< 1e-10 at racing speeds), and usually by rounding only.
"""

from __future__ import annotations

import math

import numpy as np

from bulletrace.types import Reference

_MAX_STRIDE = 20  # g = h/k for k ≤ this: 20, 25, 40, 50, 100 Hz solves against h = 0.05 s all fit
_EPS = float(np.finfo(float).eps)


def _tol(t: float) -> float:
    """s: how close a time must lie to a grid point to be read from the table (rounding of t0 + i/hz)."""
    return 1e-12 + 16 * _EPS * abs(t)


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
        """Forget the table and the previous solves' times."""
        self._ref: Reference | None = None
        self._last_t: float | None = None
        self._last_d: float | None = None  # the interval before the previous solve
        self._table: np.ndarray | None = None  # (M, 14) = p, q, v, c, ω at g0 + i·g
        self._g0 = self._g = 0.0
        self._stride = 1
        self.tables_built = 0  # how many times a table was sampled (tests and benchmarks read it)

    def window(self, t: float, reference: Reference) -> tuple[np.ndarray, np.ndarray]:
        """(Xr (N+1, 10) = p, q, v at the nodes t + 2j·h; Ur (N, 4) = c, ω at the midpoints).

        The quaternions are as sampled (not made sign-continuous); the arrays may be views of
        the table: copy before writing.
        """
        t = float(t)
        if not math.isfinite(t):  # sampled as given: the caller's checks see the non-finite result
            return self._split(_rows(reference.sample(t + self._tau)))
        if reference is not self._ref:
            self._ref, self._last_t, self._last_d, self._table = reference, None, None, None
        rows = self._from_table(t)
        if rows is None:
            self._table = None
            spacing = self._grid_spacing(t)
            if spacing is not None:
                self._build(t, *spacing)
                rows = self._from_table(t)
        if self._last_t is not None:
            self._last_d = t - self._last_t
        self._last_t = t
        if rows is None:
            rows = _rows(reference.sample(t + self._tau))
        return self._split(rows)

    @staticmethod
    def _split(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return rows[0::2, :10], rows[1::2, 10:]

    def _from_table(self, t: float) -> np.ndarray | None:
        if self._table is None:
            return None
        x = (t - self._g0) / self._g
        i = int(round(x))
        span = 2 * self.steps * self._stride
        if i < 0 or i + span >= len(self._table) or abs(t - (self._g0 + i * self._g)) > _tol(t):
            return None
        return self._table[i:i + span + 1:self._stride]

    def _grid_spacing(self, t: float) -> tuple[float, int] | None:
        """(g, k), g = h/k, when this interval equals the one before and is a whole number of steps g."""
        if self._last_t is None or self._last_d is None:
            return None
        d = t - self._last_t
        if not d > 0 or abs(d - self._last_d) > _tol(t):
            return None
        for k in range(1, _MAX_STRIDE + 1):
            g = self.h / k
            n = round(d / g)
            if n >= 1 and abs(d - n * g) <= _tol(t):
                return g, k
        return None

    def _build(self, t: float, g: float, k: int) -> None:
        """Sample the table from t at spacing g for the next ``ahead`` solves, if at least two."""
        assert self._ref is not None and self._last_t is not None
        span, d = 2 * self.steps * k, t - self._last_t
        ahead_s = self.ahead * d
        if math.isfinite(self._ref.t_end):  # nothing past the reference's end plus a horizon
            ahead_s = min(ahead_s, self._ref.t_end - t)
        if ahead_s < 2 * d:
            return
        rows = min(span + 1 + int(math.floor(ahead_s / g + 1e-9)), max(self.max_rows, span + 2))
        self._table = _rows(self._ref.sample(t + np.arange(rows) * g))
        self._g0, self._g, self._stride = t, g, k
        self.tables_built += 1


def _rows(s) -> np.ndarray:
    """(M, 14) = p, q, v, c, ω of a reference sample."""
    return np.column_stack([np.asarray(s.p, dtype=float), np.asarray(s.q, dtype=float),
                            np.asarray(s.v, dtype=float), np.asarray(s.thrust, dtype=float),
                            np.asarray(s.omega, dtype=float)])
