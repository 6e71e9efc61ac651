"""VINS-Mono-style sparse feature tracker and the 40x5 feature-track sampler.

Pipeline per frame (after Qin et al., VINS-Mono, ``feature_tracker``):
gray + CLAHE -> pyramidal Lucas-Kanade from the previous frame -> drop lost
points and points on the image border -> epipolar (fundamental-matrix RANSAC)
outlier rejection on undistorted points -> track count + 1 -> spatial mask
(older tracks win) -> new Harris corners in the free area.

Frames and units
----------------
* Pixel coordinates ``(u, v)``: OpenCV convention, u right, v down, the centre
  of pixel (0, 0) at (0, 0).
* Normalised image coordinates ``(x_n, y_n)``: undistorted, on the z = 1 plane
  of the OpenCV camera frame (x right, y down, z forward), i.e.
  ``x_n = (u - cx) / fx`` for a distortion-free camera. Dimensionless.
* Velocities: normalised coordinates per second (1/s), from the frame
  timestamps passed to :meth:`FeatureTracker.track`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# VINS-Mono's MIN_DIST is 30 px for its 752x480 EuRoC images.
_VINS_MIN_DIST_PX = 30.0
_VINS_WIDTH_PX = 752.0
# VINS-Mono's FOCAL_LENGTH: the virtual camera on which the F-matrix RANSAC
# threshold is expressed.
VINS_FOCAL_LENGTH_PX = 460.0


@dataclass
class TrackerConfig:
    """Feature-tracker settings (defaults follow VINS-Mono unless noted).

    Attributes:
        max_features: most features kept per frame (VINS MAX_CNT 150).
        min_distance_px: minimum spacing between features in pixels; ``None``
            scales VINS's 30 px at 752 px width by the image width
            (about 16 px at 400x300).
        harris: Harris corner response (True) or Shi-Tomasi min-eigenvalue.
        harris_k: Harris free parameter k.
        quality_level: corner quality relative to the strongest corner.
        clahe: apply CLAHE before tracking/detection (VINS EQUALIZE).
        clahe_clip: CLAHE clip limit (VINS 3.0).
        clahe_tiles: CLAHE tile grid (VINS 8x8).
        lk_win: Lucas-Kanade window side in pixels (21 -> 21x21).
        lk_levels: OpenCV ``maxLevel`` of the LK pyramid, as in VINS (3), i.e.
            4 pyramid levels counting the full-resolution image.
        ransac_threshold_px: epipolar distance threshold in pixels of the
            virtual camera with focal length ``ransac_focal_px``.
        ransac_confidence: RANSAC confidence.
        ransac_method: ``"usac"`` (OpenCV's USAC_FAST: PROSAC sampling, SPRT
            verification and local optimisation; ~10x faster than plain RANSAC on
            our rendered frames and keeps more true tracks) or ``"ransac"``
            (cv2.FM_RANSAC, as VINS-Mono).
        ransac_focal_px: virtual focal length (VINS FOCAL_LENGTH 460) used to
            express the threshold, so it is the same angle at any resolution.
        border_px: points whose rounded pixel lies closer than this to the
            image edge are dropped (VINS BORDER_SIZE 1).
        max_track_count_norm: track count at which the count term saturates
            at 1 (the fifth feature is ``min(count, norm) / norm``).
    """

    max_features: int = 150
    min_distance_px: float | None = None
    harris: bool = True
    harris_k: float = 0.04
    quality_level: float = 0.01
    clahe: bool = True
    clahe_clip: float = 3.0
    clahe_tiles: tuple[int, int] = (8, 8)
    lk_win: int = 21
    lk_levels: int = 3
    ransac_threshold_px: float = 1.0
    ransac_confidence: float = 0.99
    ransac_method: str = "usac"
    ransac_focal_px: float = VINS_FOCAL_LENGTH_PX
    border_px: int = 1
    max_track_count_norm: float = 10.0

    def min_distance_for_width(self, width_px: int) -> float:
        """Minimum feature spacing in pixels for an image ``width_px`` wide."""
        if self.min_distance_px is not None:
            return float(self.min_distance_px)
        return _VINS_MIN_DIST_PX * width_px / _VINS_WIDTH_PX


@dataclass
class TrackResult:
    """Features of one frame.

    Attributes:
        tracks: (M, 5) float32 ``(x_n, y_n, vx_n, vy_n, count_term)``;
            normalised undistorted coordinates, their velocity in 1/s (0 for
            features new in this frame), and
            ``min(count, max_track_count_norm) / max_track_count_norm``.
        ids: (M,) int64 persistent feature ids (monotonic over the tracker's life).
        pixels: (M, 2) float32 pixel positions (u, v) in the (distorted) image.
        counts: (M,) int64 number of frames each feature has been seen (1 = new).
        t: frame timestamp in seconds.
    """

    tracks: np.ndarray
    ids: np.ndarray
    pixels: np.ndarray
    counts: np.ndarray
    t: float


def reject_outliers(
    prev_norm: np.ndarray,
    cur_norm: np.ndarray,
    threshold_px: float = 1.0,
    confidence: float = 0.99,
    focal_px: float = VINS_FOCAL_LENGTH_PX,
    method: str = "usac",
) -> np.ndarray:
    """Epipolar outlier check on correspondences in normalised coordinates.

    Both (N, 2) point sets (undistorted, normalised image coordinates) are
    mapped to a virtual pinhole camera with focal length ``focal_px`` and
    principal point 0, and a fundamental matrix is fitted with OpenCV's
    RANSAC; a pair is an inlier when its epipolar distance is below
    ``threshold_px`` virtual pixels. Returns an (N,) bool mask, True = keep.
    With fewer than 8 pairs, or when RANSAC finds no model, everything is kept
    (as VINS-Mono does below 8 points). OpenCV's USAC can fail an internal assertion
    on degenerate sets (seen with OpenCV 5.1: ``!model.empty()``); such a frame is
    checked with plain RANSAC instead.
    """
    prev_norm = np.asarray(prev_norm, dtype=np.float64).reshape(-1, 2)
    cur_norm = np.asarray(cur_norm, dtype=np.float64).reshape(-1, 2)
    n = prev_norm.shape[0]
    if n < 8:
        return np.ones(n, dtype=bool)
    flags = {"usac": cv2.USAC_FAST, "ransac": cv2.FM_RANSAC}
    if method not in flags:
        raise ValueError(f"ransac method must be one of {sorted(flags)}, got {method!r}")
    a, b = focal_px * prev_norm, focal_px * cur_norm
    try:
        _, mask = cv2.findFundamentalMat(a, b, flags[method], float(threshold_px), float(confidence))
    except cv2.error:
        try:
            _, mask = cv2.findFundamentalMat(a, b, cv2.FM_RANSAC, float(threshold_px), float(confidence))
        except cv2.error:
            mask = None
    if mask is None or mask.size != n:
        return np.ones(n, dtype=bool)
    return mask.reshape(-1).astype(bool)


class FeatureTracker:
    """VINS-Mono-style KLT feature tracker for one monocular camera.

    Holds the previous frame's image and features between calls; call
    :meth:`reset` at an episode boundary. OpenCV's own thread pool is used as
    configured by the caller (``cv2.setNumThreads``); nothing is set here.
    """

    def __init__(
        self,
        K: np.ndarray,
        dist: np.ndarray | None = None,
        config: TrackerConfig | None = None,
    ) -> None:
        """Create a tracker.

        Args:
            K: (3, 3) intrinsics in pixels for the images passed to ``track``.
            dist: OpenCV distortion coefficients, or None / all zeros for a
                pinhole camera.
            config: tracker settings; defaults to ``TrackerConfig()``.
        """
        self.K = np.asarray(K, dtype=np.float64).reshape(3, 3)
        self.dist = None
        if dist is not None:
            d = np.asarray(dist, dtype=np.float64).reshape(-1)
            if np.any(d != 0.0):
                self.dist = d
        self.config = config if config is not None else TrackerConfig()
        c = self.config
        self._clahe = (
            cv2.createCLAHE(clipLimit=c.clahe_clip, tileGridSize=tuple(c.clahe_tiles))
            if c.clahe
            else None
        )
        self._next_id = 0
        self.reset()

    def reset(self) -> None:
        """Forget the previous frame and all features (ids keep increasing)."""
        self._prev_img: np.ndarray | None = None
        self._prev_t: float | None = None
        self._pts = np.zeros((0, 2), np.float32)
        self._norm = np.zeros((0, 2), np.float64)
        self._ids = np.zeros(0, np.int64)
        self._counts = np.zeros(0, np.int64)

    def normalise(self, pixels: np.ndarray) -> np.ndarray:
        """Pixel (u, v) -> undistorted normalised (x_n, y_n), both (N, 2)."""
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        if pixels.shape[0] == 0:
            return np.zeros((0, 2), np.float64)
        if self.dist is None:
            fx, fy = self.K[0, 0], self.K[1, 1]
            cx, cy = self.K[0, 2], self.K[1, 2]
            skew = self.K[0, 1]
            y = (pixels[:, 1] - cy) / fy
            x = (pixels[:, 0] - cx - skew * y) / fx
            return np.stack([x, y], axis=1)
        src = pixels.reshape(-1, 1, 2)
        # More iterations than OpenCV's default 5, which leaves ~1e-5 error
        # near the corners of strongly distorted images.
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 30, 1e-10)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x spelling
            und = cv2.undistortPointsIter(src, self.K, self.dist, None, None, crit)
        else:
            und = cv2.undistortPoints(src, self.K, self.dist, criteria=crit)
        return und.reshape(-1, 2).astype(np.float64)

    def _to_gray(self, image: np.ndarray) -> np.ndarray:
        img = np.asarray(image)
        if img.dtype != np.uint8:
            raise ValueError(f"expected a uint8 image, got {img.dtype}")
        if img.ndim == 3 and img.shape[2] == 1:
            img = img[:, :, 0]
        if img.ndim == 3 and img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        elif img.ndim != 2:
            raise ValueError(f"expected (H, W) or (H, W, 3) image, got {img.shape}")
        img = np.ascontiguousarray(img)
        if self._clahe is not None:
            img = self._clahe.apply(img)
        return img

    def track(self, image: np.ndarray, t: float) -> TrackResult:
        """Track features into ``image`` taken at time ``t`` (seconds).

        Args:
            image: uint8 (H, W) gray or (H, W, 3) RGB image.
            t: timestamp in seconds; must increase between calls (until reset).

        Returns:
            The frame's features (see :class:`TrackResult`).
        """
        c = self.config
        t = float(t)
        img = self._to_gray(image)
        h, w = img.shape
        if self._prev_img is not None and self._prev_img.shape != img.shape:
            raise ValueError("image size changed; call reset() first")
        if self._prev_t is not None and not t > self._prev_t:
            raise ValueError(f"timestamps must increase: {t} after {self._prev_t}")

        pts, prev_norm, ids, counts = self._flow(img)
        norm = self.normalise(pts)
        if pts.shape[0] > 0:
            inl = reject_outliers(
                prev_norm, norm, c.ransac_threshold_px, c.ransac_confidence, c.ransac_focal_px, c.ransac_method
            )
            pts, norm, prev_norm = pts[inl], norm[inl], prev_norm[inl]
            ids, counts = ids[inl], counts[inl] + 1
        vel = np.zeros_like(norm)
        if pts.shape[0] > 0:
            vel = (norm - prev_norm) / (t - (self._prev_t if self._prev_t is not None else t - 1.0))

        min_dist = c.min_distance_for_width(w)
        sel, mask = _spread(pts, counts, min_dist, (h, w))
        kept = (pts[sel], norm[sel], vel[sel], ids[sel], counts[sel])
        pts, norm, vel, ids, counts = self._replenish(img, kept, min_dist, mask)

        self._prev_img, self._prev_t = img, t
        self._pts, self._norm = pts.astype(np.float32), norm
        self._ids, self._counts = ids.astype(np.int64), counts.astype(np.int64)
        cnorm = float(c.max_track_count_norm)
        count_term = np.minimum(self._counts, cnorm) / cnorm
        tracks = np.concatenate([norm, vel, count_term[:, None]], axis=1).astype(np.float32)
        return TrackResult(tracks=tracks, ids=self._ids.copy(), pixels=self._pts.copy(), counts=self._counts.copy(),
                           t=t)

    def _flow(self, img: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The previous frame's features followed into ``img`` by pyramidal Lucas-Kanade, without the
        lost ones and those on the border: pixels (M, 2) float32, their previous normalised
        coordinates (M, 2), ids and counts (empty on the first frame).
        """
        c = self.config
        empty = (np.zeros((0, 2), np.float32), np.zeros((0, 2), np.float64), np.zeros(0, np.int64),
                 np.zeros(0, np.int64))
        if self._prev_img is None or self._pts.shape[0] == 0:
            return empty
        h, w = img.shape
        nxt, status, _ = cv2.calcOpticalFlowPyrLK(self._prev_img, img, self._pts.reshape(-1, 1, 2), None,
                                                  winSize=(c.lk_win, c.lk_win), maxLevel=c.lk_levels)
        nxt = nxt.reshape(-1, 2)
        keep = status.reshape(-1).astype(bool)
        r = np.round(nxt)  # border check on the rounded pixel, as VINS's inBorder()
        b = c.border_px
        keep &= (r[:, 0] >= b) & (r[:, 0] < w - b) & (r[:, 1] >= b) & (r[:, 1] < h - b)
        keep &= np.all(np.isfinite(nxt), axis=1)
        return nxt[keep].astype(np.float32), self._norm[keep], self._ids[keep], self._counts[keep]

    def _replenish(self, img: np.ndarray, kept: tuple[np.ndarray, ...], min_dist: float, mask: np.ndarray
                   ) -> tuple[np.ndarray, ...]:
        """The kept (pixels, normalised, velocities, ids, counts) plus new corners in the free area
        (``mask``) up to ``max_features``; new features get fresh ids, count 1 and zero velocity.
        """
        pts, norm, vel, ids, counts = kept
        n_new = self.config.max_features - pts.shape[0]
        new = self._detect(img, n_new, min_dist, mask) if n_new > 0 else np.zeros((0, 2), np.float32)
        if new.shape[0] == 0:
            return kept
        m = new.shape[0]
        ids_new = np.arange(self._next_id, self._next_id + m)
        self._next_id += m
        return (np.concatenate([pts, new]), np.concatenate([norm, self.normalise(new)]),
                np.concatenate([vel, np.zeros((m, 2))]), np.concatenate([ids, ids_new]),
                np.concatenate([counts, np.ones(m, np.int64)]))

    def _detect(
        self, img: np.ndarray, n_new: int, min_dist: float, mask: np.ndarray
    ) -> np.ndarray:
        c = self.config
        corners = cv2.goodFeaturesToTrack(
            img,
            maxCorners=int(n_new),
            qualityLevel=c.quality_level,
            minDistance=float(min_dist),
            mask=mask,
            blockSize=3,
            useHarrisDetector=c.harris,
            k=c.harris_k,
        )
        if corners is None:
            return np.zeros((0, 2), np.float32)
        return corners.reshape(-1, 2).astype(np.float32)


def _spread(
    pts: np.ndarray, counts: np.ndarray, min_dist: float, shape: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray]:
    """VINS setMask(): longest-tracked first, drop points too close to kept ones.

    Returns the indices of the kept points (longest-tracked first) and the
    uint8 detection mask (0 within ``min_dist`` of a kept point, 255 elsewhere).
    """
    h, w = shape
    mask = np.full((h, w), 255, np.uint8)
    if pts.shape[0] == 0:
        return np.zeros(0, np.int64), mask
    # Stable sort so that equal counts keep their current (older-first) order.
    order = np.argsort(-counts, kind="stable")
    radius = max(int(round(min_dist)), 0)
    uv = np.round(pts).astype(np.int64)
    kept = []
    for i in order:
        u, v = int(uv[i, 0]), int(uv[i, 1])
        if mask[v, u] == 255:
            kept.append(i)
            cv2.circle(mask, (u, v), radius, 0, -1)
    return np.asarray(kept, dtype=np.int64), mask


def sample_tracks(
    tracks: np.ndarray, n: int = 40, *, rng: np.random.Generator
) -> tuple[np.ndarray, bool]:
    """Exactly ``n`` feature tracks from an (M, D) array (D = 5 normally).

    M >= n: a random subset without replacement. 0 < M < n: all M rows, then
    ``n - M`` rows drawn with replacement from them. M == 0: zeros. Never
    raises for an empty input.

    Returns:
        ((n, D) float32 array, valid) where valid is False only when M == 0.
    """
    arr = np.asarray(tracks, dtype=np.float32)
    d = arr.shape[1] if arr.ndim == 2 else 5
    if arr.ndim != 2 or arr.shape[0] == 0:
        return np.zeros((n, d), np.float32), False
    m = arr.shape[0]
    if m >= n:
        idx = rng.choice(m, size=n, replace=False)
    else:
        idx = np.concatenate([np.arange(m), rng.integers(0, m, size=n - m)])
    return arr[idx].copy(), True
