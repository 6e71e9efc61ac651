"""Where the drone is, from gate measurements and the known track map (ours).

A gate detector reports the next gate's centre ĉ in the body frame. With the gate's world centre
g (the track is known) and the attitude R, that is a measurement of the drone's position:
p = g − R ĉ. :class:`MapLocaliser` fuses these measurements with the velocity the state branch
sees (p̂ += v dt, trapezoidal) in a three-state Kalman filter, so that

- a detector's error without memory is averaged over frames instead of passed on;
- the gate need not be in view: between measurements (after a gate is passed, in a turn) p̂ is
  carried by the velocity, and the next gate's centre is R^T (g_next − p̂), always defined;
- a measurement far from the prediction (a detector's outlier, the wrong gate) is refused by
  its normalised innovation (χ², 3 degrees of freedom).

Inputs are only what a camera controller may use: the measurement, the attitude, the velocity,
the clock, the known map and the reference lap's start point (the prior before any gate is seen).
The true position never enters. Frames: world ENU m; body FLU m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LocaliserConfig:
    """The filter's noise model (RMS), sized to GateNet's measured in-view error; the range limit,
    prior and χ² gate chosen on camera flights (docs/experiments.md, "The map localiser").
    """

    range_frac: float = 0.15  # relative range error of a measurement
    bearing_deg: float = 5.0  # direction error of a measurement
    speed_noise: float = 0.3  # m/s, the velocity's error (process noise, per axis)
    prior_m: float = 0.3  # m, the start point's uncertainty (per axis; the protocol perturbs it by ±0.2 m)
    gate_chi2: float = 9.0  # refuse a measurement whose normalised innovation exceeds this (3 dof, ~97 %)
    max_range_m: float = 6.0  # ignore measurements of gates further than this (GateNet's error there is biased)
    reacquire: int | None = None  # after this many refusals in a row, restart from the measurement (None: never)

    def validate(self) -> None:
        """ValueError naming the first setting out of range."""
        if not (0 < self.range_frac < 2 and 0 < self.bearing_deg < 45 and 0 <= self.speed_noise < 10
                and 0 < self.prior_m < 100 and self.gate_chi2 > 0 and self.max_range_m > 0
                and (self.reacquire is None or self.reacquire >= 1)):
            raise ValueError(f"localiser settings out of range: {self}")


class MapLocaliser:
    """Kalman filter of the world position from gate measurements (see the module docstring).

    ``reset(p0, t0)`` starts a flight at the known start point; each tick ``predict(v, t)`` then,
    when a measurement exists, ``update(g, R, centre)``; ``position`` is p̂ (3,) world m.
    """

    def __init__(self, config: LocaliserConfig | None = None):
        self.cfg = config if config is not None else LocaliserConfig()
        self.cfg.validate()
        self.p = np.zeros(3)
        self.P = np.eye(3)
        self.t: float | None = None
        self.v: np.ndarray | None = None
        self.refused = 0
        self.accepted = 0

    def reset(self, p0: np.ndarray, t0: float) -> None:
        """Start at ``p0`` (world m, uncertain by ``prior_m``) at clock ``t0`` s."""
        self.p = np.asarray(p0, dtype=float).copy()
        self.P = np.eye(3) * self.cfg.prior_m**2
        self.t, self.v, self.refused, self.accepted = float(t0), None, 0, 0

    @property
    def position(self) -> np.ndarray:
        """(3,) the estimated position (world m)."""
        return self.p.copy()

    def predict(self, v: np.ndarray, t: float) -> None:
        """Carry p̂ to clock ``t`` s with the world velocity ``v`` (3,) m/s (trapezoid with the last one)."""
        v = np.asarray(v, dtype=float)
        if self.t is None:
            raise ValueError("the localiser needs reset(p0, t0) before the first tick")
        dt = max(float(t) - self.t, 0.0)
        v_mean = v if self.v is None else 0.5 * (v + self.v)
        self.p = self.p + v_mean * dt
        self.P = self.P + np.eye(3) * self.cfg.speed_noise**2 * dt
        self.t, self.v = float(t), v

    def measurement_cov(self, R: np.ndarray, centre: np.ndarray) -> np.ndarray:
        """(3, 3) world-frame covariance of p = g − R ĉ for a body-frame centre ĉ (m)."""
        d = max(float(np.linalg.norm(centre)), 1e-3)
        b = R @ (np.asarray(centre, dtype=float) / d)
        along = np.outer(b, b)
        sig_r, sig_t = self.cfg.range_frac * d, np.tan(np.radians(self.cfg.bearing_deg)) * d
        return along * sig_r**2 + (np.eye(3) - along) * sig_t**2

    def update(self, gate_world: np.ndarray, R: np.ndarray, centre: np.ndarray) -> bool:
        """Fuse one measurement: the gate's world centre (3,) m, the attitude R (3, 3) body→world and
        the measured centre (3,) body m. Returns whether it was accepted.
        """
        if float(np.linalg.norm(centre)) > self.cfg.max_range_m:
            return False
        z = np.asarray(gate_world, dtype=float) - R @ np.asarray(centre, dtype=float)
        S = self.measurement_cov(R, centre)
        innov = z - self.p
        total = self.P + S
        nis = float(innov @ np.linalg.solve(total, innov))
        if not np.isfinite(nis):
            return False
        if nis > self.cfg.gate_chi2:
            self.refused += 1
            if self.cfg.reacquire is None or self.refused < self.cfg.reacquire:
                return False
            self.p, self.P = z, S  # lost: restart from the measurement
        else:
            K = self.P @ np.linalg.inv(total)
            self.p = self.p + K @ innov
            self.P = (np.eye(3) - K) @ self.P
            self.P = 0.5 * (self.P + self.P.T)
        self.refused = 0
        self.accepted += 1
        return True
