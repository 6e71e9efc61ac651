"""MP4 writing for FPV views (H.264 through imageio-ffmpeg's bundled ffmpeg)."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any, cast

import cv2
import imageio.v2 as imageio
import numpy as np

from bulletrace.files import atomic_output


def hud(frame: np.ndarray, lines: list[str]) -> np.ndarray:
    """Copy of an RGB frame with text lines in the top-left corner, white on a dark band.

    (An outline drawn with a thicker stroke advances differently from the text and ghosts
    it, so the text sits on a translucent box instead.)
    """
    out = frame.copy()
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.45
    if lines:
        width = max(cv2.getTextSize(t, font, scale, 1)[0][0] for t in lines)
        h = 16 * len(lines) + 6
        box = out[:h, : width + 12].astype(np.float32)
        out[:h, : width + 12] = (0.45 * box).astype(np.uint8)
    for i, text in enumerate(lines):
        cv2.putText(out, text, (6, 16 + 16 * i), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def write_mp4(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> Path:
    """Write RGB uint8 frames (H, W, 3) to an MP4, atomically (temporary name, then rename)."""
    path = Path(path)
    with atomic_output(path, ".mp4") as tmp, imageio.get_writer(
            str(tmp), fps=fps, codec="libx264", quality=7, macro_block_size=2, ffmpeg_log_level="error") as w:
        for f in frames:
            cast(Any, w).append_data(np.ascontiguousarray(f))  # the ffmpeg writer has it; older stubs lack it
    return path
