"""Race events: gates passed in order, collisions, lap completion.

A gate counts when the drone's centre crosses the gate plane in the direction of
flight (gate frame x from < 0 to ≥ 0) with the crossing point inside the opening
(|y|, |z| < size/2 in the gate frame). Only the next gate in order can be passed;
crossing another gate does not count. The lap time is the time from passing gate 0
to passing the last gate.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from bulletrace.sim.track import Track


def next_gate_at(gate_times: Sequence[float] | np.ndarray, t: float | np.ndarray, n_gates: int) -> np.ndarray:
    """The next gate in racing order at time(s) ``t`` of a flight whose gates were passed at
    ``gate_times`` (the race's own record, :attr:`StepInfo.gate_times`): the count of gates
    passed by then, the last gate once the lap is complete. The one rule for "next gate".
    """
    passed = np.searchsorted(np.asarray(gate_times, dtype=float), np.asarray(t, dtype=float), side="right")
    return np.minimum(passed, n_gates - 1)


@dataclass
class StepInfo:
    """What happened during one :meth:`World.step` call (times in s, simulation clock)."""

    t: float
    next_gate: int
    new_gates: list[int] = field(default_factory=list)  # indices of the gates passed during this call
    gate_times: list[float] = field(default_factory=list)  # crossing time of every gate so far
    collision: str | None = None  # "gate", "floor", "obstacle" or "arena"
    lap_complete: bool = False
    lap_time: float | None = None

    @property
    def done(self) -> bool:
        """The flight is over: a collision ended it or the lap is complete."""
        return self.collision is not None or self.lap_complete

    def as_dict(self) -> dict:
        """The step's events as plain types (for episode files and gymnasium's info)."""
        return {"t": self.t, "next_gate": self.next_gate, "new_gates": list(self.new_gates),
                "n_gates_passed": len(self.gate_times), "gate_times": list(self.gate_times),
                "collision": self.collision, "lap_complete": self.lap_complete, "lap_time": self.lap_time}


Gate = tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float], float]


def race_gates(track: Track) -> list[Gate]:
    """Per gate of ``track``: (position m world, normal, lateral axis, half the opening m) as 3-tuples."""
    return [(tuple(track.positions[i]), tuple(track.normals[i]), tuple(track.laterals[i]), track.sizes[i] / 2)
            for i in range(track.n_gates)]


def segment_crossing(gate: Gate, p0, p1) -> tuple[float, float, float] | None:
    """The gate-crossing rule (module doc) for the straight segment p0 -> p1 (world, m).

    Returns (s, lateral, up): the fraction s ∈ (0, 1] along the segment where it crosses
    the gate plane in the direction of flight and the crossing point's gate-frame y and
    z (m), when that point lies inside the opening; else None. Plain-float arithmetic:
    this runs every physics step.
    """
    (gx, gy, gz), (nx, ny, nz), (lx, ly, lz), half = gate
    x0 = (p0[0] - gx) * nx + (p0[1] - gy) * ny + (p0[2] - gz) * nz
    x1 = (p1[0] - gx) * nx + (p1[1] - gy) * ny + (p1[2] - gz) * nz
    if not (x0 < 0.0 <= x1):
        return None
    s = -x0 / (x1 - x0)
    px, py, pz = (p0[k] + s * (p1[k] - p0[k]) for k in range(3))
    lat = (px - gx) * lx + (py - gy) * ly + (pz - gz) * lz
    up = pz - gz
    if abs(lat) < half and abs(up) < half:
        return s, lat, up
    return None


class RaceMonitor:
    """Tracks gate progress along ``track``; fed positions at the physics rate."""

    def __init__(self, track: Track):
        self.track = track
        # Plain floats: this runs every physics step.
        self._gates = race_gates(track)
        lo, hi = track.arena.low, track.arena.high
        self._lo, self._hi = tuple(lo.tolist()), tuple(hi.tolist())
        self.reset()

    def reset(self) -> None:
        """Start a new race: no gate passed."""
        self.next_gate = 0
        self.gate_times: list[float] = []

    @property
    def lap_complete(self) -> bool:
        """Whether every gate has been passed, in order."""
        return self.next_gate >= len(self._gates)

    @property
    def lap_time(self) -> float | None:
        """Seconds from the first gate to the last, None until the lap is complete."""
        return self.gate_times[-1] - self.gate_times[0] if self.lap_complete else None

    def update(self, p0, p1, t0: float, t1: float) -> int | None:
        """Check the segment p0 -> p1 (world, m) flown between t0 and t1; returns a gate passed or None."""
        if self.next_gate >= len(self._gates):
            return None
        hit = segment_crossing(self._gates[self.next_gate], p0, p1)
        if hit is None:
            return None
        gate = self.next_gate
        self.gate_times.append(t0 + hit[0] * (t1 - t0))
        self.next_gate += 1
        return gate

    def out_of_arena(self, p) -> bool:
        """True when p (world, m) is outside the virtual colliders (the floor is handled by contact)."""
        lo, hi = self._lo, self._hi
        return not (lo[0] <= p[0] <= hi[0] and lo[1] <= p[1] <= hi[1] and p[2] <= hi[2])
