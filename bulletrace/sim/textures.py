"""Procedural scenery textures, cached as PNG files (PyBullet loads textures only from disk).

Textures are non-repeating (multi-scale noise plus random marks, so a corner detector
finds distinct, trackable corners everywhere) and drawn from a generator seeded by the
track's ``scenery.seed``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from bulletrace.files import atomic_output, cache_root

TEXTURE_VERSION = 3


def cache_dir() -> Path:
    """Where generated assets go: ``$BULLETRACE_CACHE`` or ``~/.cache/bulletrace``."""
    d = cache_root() / "textures"
    d.mkdir(parents=True, exist_ok=True)
    return d


def not_gate_colored(rgb: np.ndarray) -> np.ndarray:
    """Colour(s) (..., 3) in [0, 255] moved out of the gates' orange hue band, so gates stay unique."""
    rgb = np.asarray(rgb, dtype=np.uint8).reshape(-1, 1, 3)
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    orange = (hsv[..., 0] <= 30) & (hsv[..., 1] >= 80)
    hsv[..., 0] = np.where(orange, (hsv[..., 0].astype(int) + 60) % 180, hsv[..., 0])
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).reshape(-1, 3)


def make_texture(rng: np.random.Generator, width: int, height: int, palette: str = "floor") -> np.ndarray:
    """A non-repeating RGB texture (H, W, 3) uint8: smooth noise at three scales plus marks."""
    img = np.zeros((height, width), dtype=np.float32)
    for cells, amp in ((8, 0.5), (32, 0.3), (128, 0.2)):
        small = rng.random((max(2, cells * height // width), cells)).astype(np.float32)
        img += amp * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    base = {"floor": (0.35, 0.42, 0.30), "wall": (0.55, 0.55, 0.60)}[palette]
    rgb = np.stack([img * 0.6 + b for b in base], axis=-1)
    rgb = np.clip(rgb * 255, 0, 255).astype(np.uint8)
    n_marks = width * height // 1200
    for _ in range(n_marks):
        color = tuple(int(v) for v in not_gate_colored(rng.integers(0, 256, 3))[0])
        kind = rng.integers(0, 3)
        x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
        s = int(rng.integers(4, max(5, width // 40)))
        if kind == 0:
            cv2.rectangle(rgb, (x, y), (x + s, y + int(rng.integers(4, s + 1))), color, -1)
        elif kind == 1:
            cv2.circle(rgb, (x, y), s // 2, color, -1)
        else:
            x2, y2 = x + int(rng.integers(-2 * s, 2 * s)), y + int(rng.integers(-2 * s, 2 * s))
            cv2.line(rgb, (x, y), (x2, y2), color, int(rng.integers(1, 4)))
    return rgb


def texture_file(seed: int, name: str, width: int, height: int, palette: str) -> Path:
    """Path of a cached texture, generated on first use (written atomically)."""
    path = cache_dir() / f"{name}_v{TEXTURE_VERSION}_s{seed}_{width}x{height}.png"
    if not path.exists():
        rng = np.random.default_rng([seed, sum(map(ord, name))])
        img = make_texture(rng, width, height, palette)

        with atomic_output(path, ".png") as tmp:
            cv2.imwrite(str(tmp), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
    return path


def load_texture_rgb(path: Path) -> np.ndarray:
    """An RGB (H, W, 3) uint8 texture read from ``path``."""
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise OSError(f"{path}: cannot read the texture (delete it to have it regenerated)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
