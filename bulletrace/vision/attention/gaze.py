"""Where pilots look: a gaze model along a reference lap, and a reader for real gaze logs.

No human gaze is available offline, so bulletrace models it after what the paper and
its reference on human-piloted drone racing (Pfeiffer et al. 2021) describe: pilots
fixate the upcoming gate, keep it fixated while flying towards it, and move their
gaze to the next gate shortly before passing the current one. Output: gaze points in
pixels at 60 Hz (the eye tracker's rate in the paper's dataset) in the FPV image of a
:class:`bulletrace.sim.camera.CameraModel`.

The model, per lap (every random draw from the generator passed in):

1. Target: the next gate whose crossing time lies more than ``saccade_lead_s`` ahead;
   the fixated point is the gate centre plus a per-lap bias in the gate plane. With
   no gate in view (behind the camera or off the image) the target is the direction of
   flight, ``lookahead_m`` ahead along the velocity.
2. Pursuit: the gaze direction (world frame) follows the target direction with a
   first-order lag ``pursuit_tau_s``. Head (camera) rotation is compensated, as the
   vestibulo-ocular reflex does, because the lag acts on the world direction, which is
   projected with the current camera pose.
3. Saccade: when the target changes, the gaze turns to the new target along the great
   circle within ``saccade_s``.
4. Fixational noise: Gaussian angular noise ``noise_deg`` on each sample (drift,
   microsaccades and eye-tracker error together).
5. The screen: gaze is recorded on the FPV screen, so a direction off the image is
   clamped to the image border (pilots look at the edge nearest the target).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bulletrace.sim.camera import CameraModel
from bulletrace.sim.track import Track

GAZE_RATE_HZ = 60.0


@dataclass
class GazeConfig:
    """Gaze model parameters; each documents its source or reason."""

    rate_hz: float = GAZE_RATE_HZ  # eye-tracker rate of the paper's dataset (25 frames = t-12..t+12 at 60 Hz)
    # The reference study reports the gaze moving on to the next gate before the current one is
    # passed; 0.25 s is our choice for that lead (about one gate-to-gate time in 10 here).
    saccade_lead_s: float = 0.25
    # Smooth-pursuit latency of humans is ~80-130 ms; the lower end suits trained pilots.
    pursuit_tau_s: float = 0.08
    # Saccades of 10-30 degrees last ~40-80 ms (main-sequence relation).
    saccade_s: float = 0.05
    # Fixational eye movements (~0.1-0.3 deg) plus eye-tracker accuracy (~0.5 deg).
    noise_deg: float = 0.4
    # Per-lap aim point inside the opening: pilots aim at a point, not the exact centre (m, std).
    bias_m: float = 0.2
    # Fallback target along the velocity when no gate is in view (m ahead).
    lookahead_m: float = 10.0
    # A gate counts as in view when its centre projects inside the image grown by this margin (px).
    view_margin_px: float = 0.0


@dataclass
class GazeTrace:
    """Gaze at ``rate_hz``: t (N,) s, px (N, 2) pixel (u, v) in the camera image, target (N,) the
    fixated gate (-1: direction of flight / unknown), in_image (N,) whether px lies in the image.
    """

    t: np.ndarray
    px: np.ndarray
    target: np.ndarray
    in_image: np.ndarray
    width: int
    height: int


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _slerp(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    cos = float(np.clip(a @ b, -1.0, 1.0))
    ang = math.acos(cos)
    if ang < 1e-6:
        return b.copy()
    return (math.sin((1 - s) * ang) * a + math.sin(s * ang) * b) / math.sin(ang)


def model_gaze(lap, track: Track, camera: CameraModel, rng: np.random.Generator,
               config: GazeConfig | None = None) -> GazeTrace:
    """Model a pilot's gaze along reference ``lap`` (``sample(t)``, ``t0``, ``t_end``, ``gate_times``)."""
    cfg = config or GazeConfig()
    t = np.arange(lap.t0, lap.t_end + 1e-9, 1.0 / cfg.rate_hz)
    ref = lap.sample(t)
    gate_times = np.asarray(lap.gate_times, dtype=float)
    bias = rng.normal(0.0, cfg.bias_m, 2)
    aim = track.positions + bias[0] * track.laterals + bias[1] * np.array([0.0, 0.0, 1.0])
    # Gate targeted at each sample: the first not crossed within the saccade lead.
    gate = np.searchsorted(gate_times, t + cfg.saccade_lead_s, side="right")

    n = len(t)
    px = np.zeros((n, 2))
    target = np.full(n, -1, dtype=int)
    alpha = 1.0 - math.exp(-1.0 / (cfg.rate_hz * cfg.pursuit_tau_s))
    gaze_dir = None
    saccade_from, saccade_left, last_target = None, 0.0, None
    noise_rad = math.radians(cfg.noise_deg)
    w, h = camera.cfg.width, camera.cfg.height
    for k in range(n):
        p, q, v = ref.p[k], ref.q[k], ref.v[k]
        centre, r_wc = camera.pose(p, q)
        tgt_id = -1
        if gate[k] < track.n_gates:
            uv, front = camera.project(aim[gate[k]][None], p, q)
            m = cfg.view_margin_px
            if front[0] and -m <= uv[0, 0] <= w - 1 + m and -m <= uv[0, 1] <= h - 1 + m:
                tgt_id = int(gate[k])
        point = aim[tgt_id] if tgt_id >= 0 else centre + cfg.lookahead_m * _normalize(v if v @ v > 1e-6
                                                                                       else r_wc[:, 2])
        want = _normalize(point - centre)
        if gaze_dir is None:
            gaze_dir = want
        elif tgt_id != last_target:
            saccade_from, saccade_left = gaze_dir, cfg.saccade_s
        if saccade_left > 0:
            saccade_left -= 1.0 / cfg.rate_hz
            s = 1.0 - max(saccade_left, 0.0) / cfg.saccade_s
            gaze_dir = _normalize(_slerp(saccade_from if saccade_from is not None else want, want, s))
        else:
            gaze_dir = _normalize(gaze_dir + alpha * (want - gaze_dir))
        last_target = tgt_id
        target[k] = tgt_id
        # Angular noise: perturb the direction by a small random rotation.
        d = gaze_dir + noise_rad * rng.normal(size=3)
        xc = _normalize(d) @ r_wc  # direction in the camera frame
        if xc[2] <= 1e-3:
            px[k] = np.nan
            continue
        u, v = camera.K[0, 0] * xc[0] / xc[2] + camera.K[0, 2], camera.K[1, 1] * xc[1] / xc[2] + camera.K[1, 2]
        # The pilot looks at the screen: a target off the image is looked at from its edge.
        px[k] = min(max(u, 0.0), w - 1.0), min(max(v, 0.0), h - 1.0)
    inside = np.isfinite(px[:, 0]) & camera.in_image(np.nan_to_num(px, nan=-1e9))
    return GazeTrace(t=t, px=px, target=target, in_image=inside, width=w, height=h)


def load_gaze_log(path: str | Path, width: int, height: int, rate_hz: float = GAZE_RATE_HZ,
                  origin: str = "top-left", columns: tuple[str, str, str] = ("t", "x", "y")) -> GazeTrace:
    """Read a real eye-tracking log: CSV with timestamps (s) and normalised screen coordinates.

    ``x``, ``y`` in [0, 1] over the FPV image (``origin`` "top-left" or "bottom-left"); rows with
    empty or non-finite values are gaps. The trace is resampled to ``rate_hz`` by linear
    interpolation inside runs of valid samples (gaps stay NaN) and converted to pixels of a
    ``width`` × ``height`` image, the same output as :func:`model_gaze`.
    """
    tc, xc, yc = columns
    rows = []
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in columns if c not in (reader.fieldnames or [])]
        if missing:
            raise ValueError(f"{path}: gaze log lacks column(s) {missing}; has {reader.fieldnames}")
        for r in reader:
            try:
                rows.append((float(r[tc]), float(r[xc] or "nan"), float(r[yc] or "nan")))
            except ValueError as e:
                raise ValueError(f"{path}: bad row {r}: {e}") from None
    if not rows:
        raise ValueError(f"{path}: no gaze samples")
    a = np.array(sorted(rows))
    ts, xs, ys = a[:, 0], a[:, 1], a[:, 2]
    if origin == "bottom-left":
        ys = 1.0 - ys
    elif origin != "top-left":
        raise ValueError(f"origin must be 'top-left' or 'bottom-left', got {origin!r}")
    t = np.arange(ts[0], ts[-1] + 1e-9, 1.0 / rate_hz)
    valid = np.isfinite(xs) & np.isfinite(ys)
    px = np.full((len(t), 2), np.nan)
    if valid.sum() >= 2:
        px[:, 0] = np.interp(t, ts[valid], xs[valid] * width - 0.5)
        px[:, 1] = np.interp(t, ts[valid], ys[valid] * height - 0.5)
        # Samples in a gap (nearest raw sample invalid) stay NaN.
        nearest = np.clip(np.searchsorted(ts, t), 0, len(ts) - 1)
        prev = np.clip(nearest - 1, 0, len(ts) - 1)
        near = np.where(np.abs(ts[prev] - t) < np.abs(ts[nearest] - t), prev, nearest)
        px[~valid[near]] = np.nan
    inside = np.isfinite(px[:, 0]) & (px[:, 0] >= -0.5) & (px[:, 0] <= width - 0.5) & (px[:, 1] >= -0.5) & (
        px[:, 1] <= height - 0.5)
    return GazeTrace(t=t, px=px, target=np.full(len(t), -1), in_image=inside, width=width, height=height)
