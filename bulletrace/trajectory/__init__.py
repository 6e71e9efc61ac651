"""Pilot-like reference laps: minimum-snap polynomials through the gates, differential flatness;
their CSV files and manifests, and seeded random tracks that such laps can fly (track_gen).
Imports sim (tracks) and the root only; control, flights and everything above import it.

A reference lap is a flying lap through a track's gates in order. Its position p(t)
(world frame, m) is a piecewise degree-7 polynomial, continuous up to jerk, that
minimises snap while passing through a crossing point inside every gate opening (and
through racing-line via points in the middle of long segments), with the velocity at
each gate along a crossing direction within ~20° of the gate normal, and straight
lead-in and lead-out lines in steady flight. The yaw ψ follows the direction of
horizontal motion, so the forward-looking FPV camera looks where the drone goes (the
heading lies in the body x-z plane, i.e. on the image's vertical centre line). Attitude,
body rates and collective thrust follow from the flat outputs (p, ψ) exactly
(:func:`flat_to_attitude`).

Generation, per track: :func:`nominal_plan` optimises a racing line (crossing offsets,
via points, time allocation) for the lowest peak use of the thrust and body-rate
limits. Per lap (:func:`make_lap`): a ``numpy.random.default_rng(lap_seed)`` draws the
pilot's variation (crossing offsets, crossing directions, racing-line via offsets,
per-segment time scalings; gates closer than ``via_min_length`` share one offset and
keep the line's directions, since they are flown as one straight manoeuvre); the whole
lap is scaled in time to the target lap time.
When the target is too fast for the drawn variation, the variation is shrunk towards
the optimised line (a more precise pilot; ``skill_scale`` < 1 records it); when even
the optimised line cannot fly the target, the lap is slowed to its fastest feasible
time (bisection on the global time scale) and the achieved time is recorded.

**Lap time** (used everywhere here, as in :mod:`bulletrace.sim.race`): the time from
crossing gate 0 to crossing the last gate, ``lap_time = gate_times[-1] - gate_times[0]``.
**Flying start / finish**: the reference starts ``lead_in`` (default 3 m) before gate 0
on the straight line through gate 0's crossing point along its crossing direction, at
racing speed in steady flight (a = 0, jerk = 0: level attitude but for the yaw, ω = 0,
c = g), and ends ``lead_out`` (3 m) after the last gate in the same steady state on
the same kind of line. The reference duration therefore exceeds the lap time by the
lead-in and lead-out times (~0.25 s each). Reference time starts at t0 = 0.

Reference-lap CSV (``worlds/laps/<track>/*.csv``): one header row, then one row per
sample (100 Hz from t = 0, plus a final row at the exact end time), floats ``%.9g``:

====== ======================================================= ===========
column meaning                                                 unit
====== ======================================================= ===========
t      time since the start of the reference                   s
px..pz position, world frame (z up)                            m
qw..qz attitude body -> world, unit quaternion (w, x, y, z),
       sign-continuous along the lap
vx..vz velocity, world frame                                   m/s
ax..az acceleration, world frame (without gravity)             m/s²
wx..wz body rates, body frame (x forward, y left, z up)        rad/s
c      collective thrust along body z, mass-normalised         m/s²
====== ======================================================= ===========

so that ``R(q) @ [0, 0, c] - [0, 0, 9.81] == a``. :func:`load_lap` reads this layout,
also from a real pilot's log (missing v, a, ω, c columns are derived by finite
differences). ``manifest.yaml`` next to the CSVs (where: :func:`lap_dir`) records the track's
content hash (``track_sha256``, :meth:`bulletrace.sim.track.Track.content_sha256`: loading the
laps for a track with other gates is an error), each lap's seed, target and
achieved lap time, gate times, feasibility, and the nominal plan and parameters that
regenerate the files: numerically equal within 1e-6 (absolute + relative), byte-identical only
on the same CPU and BLAS build (:func:`regenerate_lap`, :func:`compare_lap_csv`).
"""

from __future__ import annotations

from bulletrace.trajectory.feasibility import (
    FeasibilityReport,
    check_feasibility,
    check_geometry,
    frame_clearance,
    gate_crossings,
)
from bulletrace.trajectory.flatness import flat_to_attitude
from bulletrace.trajectory.generate import (
    GENERATOR_VERSION,
    PAPER_LAP_STATS,
    GeneratedLap,
    default_target_times,
    draw_lap,
    generate_laps,
    lap_seed,
    make_lap,
    quantile_matched_times,
)
from bulletrace.trajectory.lap import (
    CSV_COLUMNS,
    CSV_FLOAT_FORMAT,
    DEFAULT_RATE_HZ,
    FlatState,
    PolynomialLap,
    ReferenceLap,
    SampledLap,
    reference_state,
)
from bulletrace.trajectory.lapfile import (
    REGENERATION_ATOL,
    REGENERATION_RTOL,
    LapCsvDifference,
    check_laps_track,
    compare_lap_csv,
    lap_dir,
    load_lap,
    load_laps,
    read_manifest,
)
from bulletrace.trajectory.lapsets import (
    LAP_TIME_DEFINITION,
    LAPS_DIR,
    RegenerateReport,
    nominal_lap,
    racing_line_length,
    regenerate,
    regenerate_lap,
    write_laps,
)
from bulletrace.trajectory.params import LapParams, Limits
from bulletrace.trajectory.racing_line import LapDraw, NominalPlan, nominal_plan

__all__ = [
    "CSV_COLUMNS", "CSV_FLOAT_FORMAT", "DEFAULT_RATE_HZ", "GENERATOR_VERSION", "LAPS_DIR", "LAP_TIME_DEFINITION",
    "PAPER_LAP_STATS", "REGENERATION_ATOL", "REGENERATION_RTOL", "FeasibilityReport", "FlatState", "GeneratedLap",
    "LapCsvDifference", "LapDraw", "LapParams", "Limits", "NominalPlan", "PolynomialLap", "ReferenceLap",
    "RegenerateReport", "SampledLap", "check_feasibility", "check_geometry", "check_laps_track", "compare_lap_csv",
    "default_target_times", "draw_lap", "flat_to_attitude", "frame_clearance", "gate_crossings", "generate_laps",
    "lap_dir", "lap_seed", "load_lap", "load_laps", "make_lap", "nominal_lap", "nominal_plan", "quantile_matched_times",
    "racing_line_length",
    "read_manifest", "reference_state", "regenerate",
    "regenerate_lap", "write_laps",
]
