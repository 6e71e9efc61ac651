"""Limits on the settings every flight job shares (collection, evaluation, DAgger), stated once.

Each limit is where a value stops being an experiment and becomes a mistake (a typo, a unit
error, an exponent too many); the reason is beside it. :func:`check_flight_settings` checks
the fields a config has, so collection, evaluation and DAgger refuse the same values with
the same message, and the command-line options (:mod:`bulletrace.apps.cli`) use the same bounds
when they are parsed, before any work.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from bulletrace.config import ConfigError

#: Flights per lap: the study flies 3; 1000 × 36 laps is ~10 CPU-days with the camera.
MAX_REPETITIONS = 1000
#: m and m/s, uniform ± start perturbation on each axis: the paper's is 0.2 m / 0.5 m/s; beyond
#: 10 m the drone starts outside the 30 m-wide arena or inside a gate, and beyond 10 m/s it
#: starts in a crash, not in a recoverable error.
MAX_PERTURB_POS = 10.0
MAX_PERTURB_VEL = 10.0
#: Hz: the paper's camera runs at 15 Hz, a racing FPV camera at most 60-120 Hz; the physics
#: rate bounds it too (a frame needs a physics step).
MAX_CAMERA_HZ = 100.0
#: px, camera image sides: below 8 px nothing is left to see; above 2048 px a TinyRenderer frame
#: takes seconds and 12 MB (the networks read 400×300 at most, the paper's camera is 800×600).
MIN_IMAGE_SIDE, MAX_IMAGE_SIDE = 8, 2048
#: Random tracks one job draws (each is a track file, its laps and a planning run of seconds).
MAX_RANDOM_TRACKS = 1000
SEED_LIMIT = 2**32  # numpy's SeedSequence entropy words

STATE_SOURCES = ("ground_truth", "estimate")

#: field name -> (check, expected), for the fields a flight config may have.
_CHECKS: dict[str, tuple[Any, str]] = {
    "repetitions": (lambda v: 1 <= v <= MAX_REPETITIONS, f"an integer in [1, {MAX_REPETITIONS}]"),
    "perturb_pos": (lambda v: math.isfinite(v) and 0 <= v <= MAX_PERTURB_POS,
                    f"a value in [0, {MAX_PERTURB_POS:g}] m"),
    "perturb_vel": (lambda v: math.isfinite(v) and 0 <= v <= MAX_PERTURB_VEL,
                    f"a value in [0, {MAX_PERTURB_VEL:g}] m/s"),
    "seed": (lambda v: 0 <= v < SEED_LIMIT, "a seed in [0, 2**32)"),
    "width": (lambda v: MIN_IMAGE_SIDE <= v <= MAX_IMAGE_SIDE,
              f"an image width in [{MIN_IMAGE_SIDE}, {MAX_IMAGE_SIDE}] px"),
    "height": (lambda v: MIN_IMAGE_SIDE <= v <= MAX_IMAGE_SIDE,
               f"an image height in [{MIN_IMAGE_SIDE}, {MAX_IMAGE_SIDE}] px"),
    "camera_hz": (lambda v: math.isfinite(v) and 0 < v <= MAX_CAMERA_HZ, f"a rate in (0, {MAX_CAMERA_HZ:g}] Hz"),
    "state_source": (lambda v: v in STATE_SOURCES, f"one of {', '.join(STATE_SOURCES)}"),
}


def check_flight_settings(cfg: Any, source: str, prefix: str = "") -> None:
    """Raise :class:`ConfigError` naming ``source`` and the field for the first shared flight
    setting of ``cfg`` outside its limit (fields ``cfg`` lacks are skipped).
    """
    for name, (ok, expected) in _CHECKS.items():
        if not hasattr(cfg, name):
            continue
        v = getattr(cfg, name)
        try:
            good = bool(ok(v))
        except TypeError:
            good = False
        if not good:
            raise ConfigError(source, prefix + name, expected, v)
    physics_hz = getattr(cfg, "physics_hz", None)
    if physics_hz is not None and hasattr(cfg, "camera_hz") and not cfg.camera_hz <= physics_hz:
        raise ConfigError(source, prefix + "camera_hz", f"a rate <= physics_hz ({physics_hz:g} Hz)", cfg.camera_hz)



@dataclass
class FlightSettings:
    """The settings every flying job shares, declared once: collection (:class:`CollectConfig`),
    evaluation (:class:`EvalConfig`) and DAgger (:class:`DaggerConfig`) are subclasses (each may
    change a default: the evaluation's starts are perturbed, a collection's are not) and validate
    them with :func:`check_flight_settings`, one set of limits.

    ``track``: a track name under ``worlds/`` or a YAML path; ``laps_dir``: its laps folder (None:
    next to the track file); ``perturb_pos`` / ``perturb_vel``: uniform ± start perturbation on each
    axis (m, m/s); ``seed``: every flight derives its own from it; ``width`` / ``height`` (px) and
    ``camera_hz`` (Hz): the FPV camera; ``state_source``: what the flying policy sees, the
    simulator's ``ground_truth`` or the on-board EKF's ``estimate``.
    """

    track: str = "flat"
    laps_dir: str | None = None
    perturb_pos: float = 0.0
    perturb_vel: float = 0.0
    seed: int = 0
    width: int = 400
    height: int = 300
    camera_hz: float = 15.0
    state_source: str = "ground_truth"

    def validate_flight(self, source: str, prefix: str = "") -> None:
        """ConfigError naming ``source`` and the field for the first shared setting out of its limit."""
        check_flight_settings(self, source, prefix)
