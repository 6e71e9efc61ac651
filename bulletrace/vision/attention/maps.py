"""Gaze-based ground-truth attention maps (equation 1 of Pfeiffer et al. 2022).

For a frame at time t, ``A_t(u, v) = max_i N((u, v); f_i, Sigma)`` over the 25
gaze samples i = t-12 .. t+12 at 60 Hz, with Sigma = diag(200, 200) px^2 at
800x600, normalised to sum to 1 (after Palazzi et al. 2019).

Pixel coordinates (u, v): u right, v down, the centre of pixel (0, 0) at (0, 0),
in the resolution of the map being built. Maps are (H, W) arrays indexed
``[v, u]``.

Resolution scaling: the Gaussian is defined on the 800 px wide image, so at a
width W its variance is ``200 * (W / 800)**2`` px^2 on both axes (the same
angular spread; the 4:3 aspect ratio is assumed, only W is used).

Gaze outside the image: each Gaussian is truncated at ``truncate`` standard
deviations (6 by default, where it has fallen to exp(-18) ~ 1.5e-8 of its
peak); a gaze sample outside the image still contributes the part of its tail
that lies inside that radius, and one farther away contributes nothing. A map
to which nothing contributes (no samples, all NaN, all too far away) is
returned as the uniform map and flagged invalid.
"""

from __future__ import annotations

import numpy as np

PAPER_SIGMA_PX2 = 200.0
PAPER_WIDTH_PX = 800


def default_sigma_px2(width_px: int) -> float:
    """Gaussian variance in px^2 for a map ``width_px`` wide (200 px^2 at 800 px)."""
    return PAPER_SIGMA_PX2 * (float(width_px) / PAPER_WIDTH_PX) ** 2


def scale_gaze_px(
    gaze_px: np.ndarray, from_shape: tuple[int, int], to_shape: tuple[int, int]
) -> np.ndarray:
    """Rescale (..., 2) pixel coordinates (u, v) from an (H, W) image to another.

    Uses the pixel-centre convention: ``u' = (u + 0.5) * W' / W - 0.5``.
    """
    g = np.asarray(gaze_px, dtype=np.float64)
    sy = to_shape[0] / from_shape[0]
    sx = to_shape[1] / from_shape[1]
    out = np.empty_like(g)
    out[..., 0] = (g[..., 0] + 0.5) * sx - 0.5
    out[..., 1] = (g[..., 1] + 0.5) * sy - 0.5
    return out


def attention_map_with_validity(
    gaze_px: np.ndarray,
    shape: tuple[int, int],
    sigma_px2: float | None = None,
    truncate: float = 6.0,
    dtype: type = np.float32,
) -> tuple[np.ndarray, bool]:
    """Attention map of one frame and whether any gaze contributed to it.

    Args:
        gaze_px: (K, 2) gaze samples (u, v) in pixels of the map; NaN rows ignored.
        shape: map size (H, W) in pixels.
        sigma_px2: Gaussian variance in px^2 (isotropic); None scales the
            paper's 200 px^2 at 800 px width to W (see module docstring).
        truncate: Gaussian support radius in standard deviations.
        dtype: output dtype.

    Returns:
        ((H, W) map summing to 1, valid). When no sample contributes the map is
        uniform and valid is False.
    """
    h, w = int(shape[0]), int(shape[1])
    s2 = default_sigma_px2(w) if sigma_px2 is None else float(sigma_px2)
    g = np.asarray(gaze_px, dtype=np.float64).reshape(-1, 2)
    g = g[np.all(np.isfinite(g), axis=1)]
    out = np.zeros((h, w), dtype=np.float64)
    radius = truncate * np.sqrt(s2)
    inv = -0.5 / s2
    valid = False
    for gu, gv in g:
        # Only the pixels within `radius` of the sample: bounded work per sample.
        u0, u1 = max(int(np.ceil(gu - radius)), 0), min(int(np.floor(gu + radius)), w - 1)
        v0, v1 = max(int(np.ceil(gv - radius)), 0), min(int(np.floor(gv + radius)), h - 1)
        if u0 > u1 or v0 > v1:
            continue
        ex = np.exp(inv * (np.arange(u0, u1 + 1) - gu) ** 2)
        ey = np.exp(inv * (np.arange(v0, v1 + 1) - gv) ** 2)
        patch = out[v0 : v1 + 1, u0 : u1 + 1]
        np.maximum(patch, ey[:, None] * ex[None, :], out=patch)
        valid = True
    total = out.sum()
    if not valid or not total > 0.0:
        return np.full((h, w), 1.0 / (h * w), dtype=dtype), False
    out /= total
    return out.astype(dtype, copy=False), True


def attention_map(
    gaze_px: np.ndarray,
    shape: tuple[int, int],
    sigma_px2: float | None = None,
    truncate: float = 6.0,
    dtype: type = np.float32,
) -> np.ndarray:
    """(H, W) attention map of one frame, summing to 1 (equation 1 of the paper).

    Pixelwise maximum over the (K, 2) gaze samples (u, v) in pixels of
    unnormalised isotropic Gaussians of variance ``sigma_px2`` px^2, then
    normalised. Uniform when no sample contributes; use
    :func:`attention_map_with_validity` to detect that.
    """
    return attention_map_with_validity(gaze_px, shape, sigma_px2, truncate, dtype)[0]


def gaze_window_indices(
    gaze_t: np.ndarray,
    frame_t: float,
    gaze_rate_hz: float = 60.0,
    half_window: int = 12,
) -> np.ndarray:
    """Indices of the gaze samples that form one frame's window.

    The gaze sample nearest to ``frame_t`` and the ``half_window`` samples
    before and after it (25 at the defaults), keeping only those within
    ``(half_window + 1) / gaze_rate_hz`` seconds of the frame, so a gap in the
    gaze record does not pull in samples from far away. ``gaze_t`` is sorted,
    in seconds.
    """
    gaze_t = np.asarray(gaze_t, dtype=np.float64)
    n = gaze_t.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    j = int(np.searchsorted(gaze_t, frame_t))
    if j >= n or (j > 0 and frame_t - gaze_t[j - 1] <= gaze_t[j] - frame_t):
        j -= 1
    idx = np.arange(max(j - half_window, 0), min(j + half_window + 1, n))
    max_dt = (half_window + 1) / gaze_rate_hz
    return idx[np.abs(gaze_t[idx] - frame_t) <= max_dt]


def attention_maps_for_frames(
    gaze_t: np.ndarray,
    gaze_px: np.ndarray,
    frame_t: np.ndarray,
    shape: tuple[int, int],
    gaze_rate_hz: float = 60.0,
    half_window: int = 12,
    sigma_px2: float | None = None,
    truncate: float = 6.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Attention maps for a sequence of frames from a gaze record.

    Args:
        gaze_t: (G,) gaze timestamps in seconds, non-decreasing.
        gaze_px: (G, 2) gaze points (u, v) in pixels of the maps; NaN = no gaze.
        frame_t: (N,) frame timestamps in seconds.
        shape: map size (H, W).
        gaze_rate_hz: nominal gaze rate (sets the time gate of the window).
        half_window: samples on each side of the nearest one (12 -> 25 samples).
        sigma_px2: Gaussian variance in px² (default from the width), as in :func:`attention_map`.
        truncate: Gaussian support in standard deviations, as in :func:`attention_map`.

    Returns:
        (maps (N, H, W) float32 each summing to 1, valid (N,) bool). A frame
        with no finite gaze sample in its window (see
        :func:`gaze_window_indices`) gets a uniform map and valid False.
    """
    gaze_t = np.asarray(gaze_t, dtype=np.float64).reshape(-1)
    gaze_px = np.asarray(gaze_px, dtype=np.float64).reshape(-1, 2)
    frame_t = np.asarray(frame_t, dtype=np.float64).reshape(-1)
    if gaze_t.shape[0] != gaze_px.shape[0]:
        raise ValueError("gaze_t and gaze_px must have the same length")
    if np.any(np.diff(gaze_t) < 0):
        raise ValueError("gaze_t must be non-decreasing")
    h, w = int(shape[0]), int(shape[1])
    maps = np.empty((frame_t.shape[0], h, w), dtype=np.float32)
    valid = np.zeros(frame_t.shape[0], dtype=bool)
    for k, t in enumerate(frame_t):
        idx = gaze_window_indices(gaze_t, float(t), gaze_rate_hz, half_window)
        maps[k], valid[k] = attention_map_with_validity(
            gaze_px[idx], (h, w), sigma_px2, truncate, np.float32
        )
    return maps, valid
