"""Drawing the front ends on FPV frames: feature tracks with velocities, attention maps, gaze."""

from __future__ import annotations

import cv2
import numpy as np


def draw_tracks(frame: np.ndarray, pixels: np.ndarray, tracks: np.ndarray, K: np.ndarray,
                horizon_s: float = 0.1, counts: np.ndarray | None = None) -> np.ndarray:
    """Copy of RGB ``frame`` with features (dots) and their image velocity (arrows).

    ``pixels`` (M, 2) in px, ``tracks`` (M, 5) as from :class:`bulletrace.vision.features.FeatureTracker`
    (velocity in normalised coordinates per second); each arrow shows the motion over
    ``horizon_s`` seconds. Older tracks are drawn greener, new ones red.
    """
    out = frame.copy()
    fx, fy = K[0, 0], K[1, 1]
    for i, (u, v) in enumerate(pixels):
        age = 1.0 if counts is None else min(float(counts[i]) / 10.0, 1.0)
        color = (int(255 * (1 - age)), int(255 * age), 40)
        end = (u + tracks[i, 2] * fx * horizon_s, v + tracks[i, 3] * fy * horizon_s)
        cv2.arrowedLine(out, (int(round(u)), int(round(v))), (int(round(end[0])), int(round(end[1]))),
                        color, 1, cv2.LINE_AA, tipLength=0.3)
        cv2.circle(out, (int(round(u)), int(round(v))), 2, color, -1, cv2.LINE_AA)
    return out


def draw_attention(frame: np.ndarray, attention: np.ndarray, color: tuple[int, int, int] = (255, 40, 40),
                   alpha: float = 0.6) -> np.ndarray:
    """Copy of RGB ``frame`` tinted with ``color`` where ``attention`` (H', W') is high.

    The map is resized to the frame and scaled to its maximum; the paper's Fig 4 shows
    ground truth in blue and predictions in red.
    """
    h, w = frame.shape[:2]
    a = cv2.resize(attention.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    peak = float(a.max())
    if peak <= 0 or peak - float(a.min()) <= 1e-6 * peak:  # empty or uniform (no gaze): nothing to show
        return frame.copy()
    weight = (alpha * a / peak)[..., None]
    tint = np.asarray(color, dtype=np.float32)[None, None, :]
    return (frame.astype(np.float32) * (1 - weight) + tint * weight).astype(np.uint8)


def draw_gaze(frame: np.ndarray, px: np.ndarray, color: tuple[int, int, int] = (40, 120, 255)) -> np.ndarray:
    """Copy of RGB ``frame`` with a gaze point (2,) in px drawn as a ring (nothing if NaN)."""
    out = frame.copy()
    if np.all(np.isfinite(px)):
        centre = (int(round(px[0])), int(round(px[1])))
        cv2.circle(out, centre, 7, (20, 20, 20), 4, cv2.LINE_AA)  # a dark rim: legible on sky and on wall
        cv2.circle(out, centre, 7, color, 2, cv2.LINE_AA)
    return out
