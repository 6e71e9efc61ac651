"""Settings of reference-lap generation: feasibility limits, lap shape and per-lap variation."""

from __future__ import annotations

from dataclasses import dataclass

from bulletrace.trajectory.lap import DEFAULT_RATE_HZ


@dataclass(frozen=True)
class Limits:
    """Feasibility limits for a reference lap (defaults: 90 % of the platform's limits)."""

    thrust_max: float = 0.9 * 21.7  # m/s² (21.7 N on 1 kg)
    thrust_min: float = 1.0  # m/s², clear of the MPC's 0.5 lower bound
    rate_max: float = 0.9 * 6.0  # rad/s, per body axis
    rate_norm_max: float = 0.9 * 6.0  # rad/s, norm of the body-rate vector
    clearance: float = 0.3  # m, drone centre to any frame bar and to the opening's inner edge
    arena_margin: float = 1.0  # m, to the arena's x, y walls and its ceiling
    z_min: float = 0.5  # m, above the floor
    min_horizontal_speed: float = 2.0  # m/s, keeps the heading (yaw) well defined


@dataclass(frozen=True)
class LapParams:
    """Shape of the generated laps and of their per-lap variation (lengths m, angles deg)."""

    lead_in: float = 3.0  # m before gate 0, along its crossing direction
    lead_out: float = 3.0  # m after the last gate, along its crossing direction
    offset_max: float = 0.4  # crossing-point variation: uniform in ±offset_max, lateral and vertical
    dir_yaw_sigma_deg: float = 4.0  # crossing-direction variation, yaw (normal, clipped at 2σ)
    dir_pitch_sigma_deg: float = 2.0  # crossing-direction variation, pitch (normal, clipped at 2σ)
    time_sigma: float = 0.06  # per-segment time scaling: log-normal σ (clipped at 2σ)
    line_lateral_sigma: float = 0.03  # via-point variation per metre of segment chord, horizontal
    line_vertical_sigma: float = 0.01  # ... and vertical (normal, clipped at 2σ)
    via_min_length: float = 8.0  # m: gate-to-gate segments at least this long get a via point
    max_crossing_yaw_deg: float = 12.0  # racing line: crossing-direction bounds around the normal
    max_crossing_pitch_deg: float = 6.0
    plan_max_iter: int = 100  # L-BFGS-B iterations of the racing-line optimisation
    rate_hz: float = DEFAULT_RATE_HZ  # CSV sample rate
    check_rate_hz: float = 500.0  # feasibility check sample rate
    skill_scales: tuple[float, ...] = (1.0, 0.8, 0.6, 0.45, 0.3, 0.2, 0.1, 0.05, 0.0)
