"""Tests of the VINS-style feature tracker and the 40x5 track sampler."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from bulletrace.vision.features import (
    VINS_FOCAL_LENGTH_PX,
    FeatureTracker,
    TrackerConfig,
    reject_outliers,
    sample_tracks,
)

pytestmark = pytest.mark.unit  # make test-fast

W, H = 400, 300
RATE_HZ = 15.0
F_PX = (W / 2) / np.tan(np.radians(40.0))  # 80 deg horizontal FOV
K = np.array([[F_PX, 0.0, (W - 1) / 2], [0.0, F_PX, (H - 1) / 2], [0.0, 0.0, 1.0]])


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    """Blurred noise plus random rectangles, uint8."""
    img = rng.normal(128.0, 40.0, (h, w)).astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), 2.0)
    for _ in range(150):
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        x1, y1 = x0 + int(rng.integers(5, 60)), y0 + int(rng.integers(5, 60))
        cv2.rectangle(img, (x0, y0), (x1, y1), float(rng.uniform(0, 255)), -1)
    img = cv2.GaussianBlur(img, (0, 0), 1.0)
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.fixture(scope="module")
def big_texture() -> np.ndarray:
    return _texture(np.random.default_rng(0), 500, 600)


def _shifted_frames(big: np.ndarray, dx: float, dy: float, n: int) -> list[np.ndarray]:
    """Frames whose content moves by (dx, dy) px per frame."""
    frames = []
    for k in range(n):
        m = np.float32([[1, 0, -100 + k * dx], [0, 1, -100 + k * dy]])
        frames.append(cv2.warpAffine(big, m, (W, H), flags=cv2.INTER_LINEAR))
    return frames


def _velocity_errors(frames, dx, dy, config=None):
    tr = FeatureTracker(K, config=config)
    truth = np.array([dx / F_PX * RATE_HZ, dy / F_PX * RATE_HZ])
    errs, means = [], []
    for k, fr in enumerate(frames):
        res = tr.track(fr, k / RATE_HZ)
        if k == 0:
            assert np.all(res.tracks[:, 2:4] == 0.0)
            continue
        old = res.counts > 1
        assert old.sum() > 50
        v = res.tracks[old, 2:4].astype(np.float64)
        errs.append(np.linalg.norm(v - truth, axis=1) / np.linalg.norm(truth))
        means.append(v.mean(axis=0))
    return np.concatenate(errs), np.array(means), truth


@pytest.mark.parametrize("dx,dy", [(3.0, -2.0), (2.5, 1.5)])
def test_velocity_of_shifted_texture(big_texture, dx, dy):
    frames = _shifted_frames(big_texture, dx, dy, 12)
    # Default pipeline (CLAHE on): CLAHE's tile grid is fixed to the image, so
    # it is not shift-equivariant and adds per-feature error; the typical
    # feature and the mean flow are still within 5 %.
    errs, means, truth = _velocity_errors(frames, dx, dy)
    assert np.median(errs) < 0.05
    rel_mean = np.linalg.norm(means - truth, axis=1) / np.linalg.norm(truth)
    assert rel_mean.max() < 0.05
    # Without CLAHE the tracker itself is accurate for nearly every feature.
    errs, _, _ = _velocity_errors(frames, dx, dy, TrackerConfig(clahe=False))
    assert np.mean(errs < 0.05) >= 0.95


def test_track_counts_ids_and_coordinates(big_texture):
    frames = _shifted_frames(big_texture, 3.0, -2.0, 10)
    cfg = TrackerConfig()
    tr = FeatureTracker(K, config=cfg)
    prev = None
    max_id = -1
    for k, fr in enumerate(frames):
        res = tr.track(fr, 1.0 + k / RATE_HZ)
        m = res.ids.shape[0]
        assert res.tracks.shape == (m, 5) and res.tracks.dtype == np.float32
        assert res.pixels.shape == (m, 2) and res.counts.shape == (m,)
        assert res.ids.dtype == np.int64
        assert 0 < m <= cfg.max_features
        assert len(np.unique(res.ids)) == m
        norm = (res.pixels.astype(np.float64) - K[:2, 2]) / F_PX
        np.testing.assert_allclose(res.tracks[:, :2], norm, atol=1e-6)
        np.testing.assert_allclose(
            res.tracks[:, 4], np.minimum(res.counts, 10) / 10.0, atol=1e-7
        )
        if prev is None:
            assert np.all(res.counts == 1)
        else:
            prev_count = dict(zip(prev.ids.tolist(), prev.counts.tolist()))
            survived = np.array([i in prev_count for i in res.ids.tolist()])
            assert survived.sum() > 0.8 * prev.ids.shape[0]
            for i, c in zip(res.ids[survived].tolist(), res.counts[survived].tolist()):
                assert c == prev_count[i] + 1
            assert np.all(res.counts[~survived] == 1)
            # New ids are fresh and larger than every id handed out before.
            assert np.all(res.ids[~survived] > max_id)
            assert np.all(res.tracks[~survived, 2:4] == 0.0)
        max_id = max(max_id, int(res.ids.max()))
        prev = res
    # Tracks seen from the first frame are now 10 frames old (term saturates).
    assert res.counts.max() == 10
    assert np.isclose(res.tracks[:, 4].max(), 1.0)


def test_features_are_spread(big_texture):
    tr = FeatureTracker(K)
    frames = _shifted_frames(big_texture, 3.0, -2.0, 4)
    min_dist = TrackerConfig().min_distance_for_width(W)
    assert min_dist == pytest.approx(30.0 * 400 / 752)
    for k, fr in enumerate(frames):
        res = tr.track(fr, k / RATE_HZ)
    d = np.linalg.norm(res.pixels[:, None] - res.pixels[None], axis=-1)
    d[np.diag_indices_from(d)] = np.inf
    # The mask works on rounded pixels, hence the 1.5 px slack.
    assert d.min() >= min_dist - 1.5


def test_reset_rgb_and_timestamps(big_texture):
    frames = _shifted_frames(big_texture, 2.0, 1.0, 3)
    tr_gray = FeatureTracker(K)
    tr_rgb = FeatureTracker(K)
    for k, fr in enumerate(frames):
        a = tr_gray.track(fr, k / RATE_HZ)
        b = tr_rgb.track(np.repeat(fr[:, :, None], 3, axis=2), k / RATE_HZ)
        np.testing.assert_array_equal(a.ids, b.ids)
        np.testing.assert_allclose(a.tracks, b.tracks)
    with pytest.raises(ValueError):
        tr_gray.track(frames[0], 0.0)  # time went backwards
    last_id = int(a.ids.max())
    tr_gray.reset()
    res = tr_gray.track(frames[0], 0.0)
    assert np.all(res.counts == 1) and np.all(res.tracks[:, 2:4] == 0.0)
    assert res.ids.min() > last_id


def test_blank_image_gives_no_tracks():
    tr = FeatureTracker(K)
    for k in range(2):
        res = tr.track(np.full((H, W), 90, np.uint8), k / RATE_HZ)
        assert res.tracks.shape == (0, 5) and res.ids.shape == (0,)


def test_normalise_undoes_distortion():
    dist = np.array([-0.25, 0.08, 0.001, -0.0005, 0.0])
    tr = FeatureTracker(K, dist=dist)
    rng = np.random.default_rng(3)
    xn = np.c_[rng.uniform(-0.6, 0.6, 50), rng.uniform(-0.45, 0.45, 50)]
    obj = np.c_[xn, np.ones(50)]
    px, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), K, dist)
    np.testing.assert_allclose(tr.normalise(px.reshape(-1, 2)), xn, atol=1e-5)


_SCENE_ROT = cv2.Rodrigues(np.array([0.03, -0.05, 0.02]))[0]
_SCENE_T = np.array([0.4, -0.2, 0.3])


def _epipolar_scene(rng: np.random.Generator, n: int = 150, noise_px: float = 0.05):
    """Correspondences from a known 3D scene and camera motion, 20 % outliers."""
    uv = np.c_[rng.uniform(0, W, n), rng.uniform(0, H, n)]
    z = rng.uniform(4.0, 20.0, n)
    p0 = np.c_[(uv - K[:2, 2]) / F_PX * z[:, None], z]
    p1 = p0 @ _SCENE_ROT.T + _SCENE_T
    n0, n1 = p0[:, :2] / p0[:, 2:], p1[:, :2] / p1[:, 2:]
    noise = noise_px / F_PX
    m0 = n0 + rng.normal(0.0, noise, n0.shape)
    m1 = n1 + rng.normal(0.0, noise, n1.shape)
    out = np.zeros(n, bool)
    out[rng.choice(n, n // 5, replace=False)] = True
    # Outliers move against the true image motion.
    m1[out] = n0[out] - (n1[out] - n0[out])
    return m0, m1, out


def _true_epipolar_distance_px(m0: np.ndarray, m1: np.ndarray) -> np.ndarray:
    """Distance of each pair from the true epipolar lines (larger of the two images), in
    pixels of reject_outliers' virtual camera (focal 460 px), from E = [t]x R of the scene."""
    tx = np.array([[0, -_SCENE_T[2], _SCENE_T[1]], [_SCENE_T[2], 0, -_SCENE_T[0]],
                   [-_SCENE_T[1], _SCENE_T[0], 0]])
    e = tx @ _SCENE_ROT  # x1ᵀ E x0 = 0
    x0, x1 = np.c_[m0, np.ones(len(m0))], np.c_[m1, np.ones(len(m1))]
    l1, l0 = x0 @ e.T, x1 @ e
    d1 = np.abs(np.sum(l1 * x1, axis=1)) / np.hypot(l1[:, 0], l1[:, 1])
    d0 = np.abs(np.sum(l0 * x0, axis=1)) / np.hypot(l0[:, 0], l0[:, 1])
    return VINS_FOCAL_LENGTH_PX * np.maximum(d0, d1)


@pytest.mark.parametrize("method", ["usac", "ransac"])
def test_reject_outliers_on_known_geometry(method):
    """Behaviour, not OpenCV's statistics: what the true geometry calls an outlier is rejected,
    what it calls an inlier is kept. The injected outliers lie >= 18 px from their true epipolar
    lines (18x the threshold), the inliers < 0.5 px; any sampler that finds the geometry
    separates them. Measured with OpenCV 5.1: all outliers rejected, inliers kept 100 % (usac)
    and 98 % (ransac). RANSAC at 0.99 confidence may stop early on an unlucky draw, and the draws
    depend on the OpenCV version, so the rates are judged over 10 scenes."""
    rejected, kept = [], []
    for seed in range(10):
        m0, m1, out = _epipolar_scene(np.random.default_rng(seed))
        d = _true_epipolar_distance_px(m0, m1)
        assert d[out].min() > 10.0 and d[~out].max() < 0.6  # the scene is what the test claims
        keep = reject_outliers(m0, m1, threshold_px=1.0, confidence=0.99, method=method)
        assert keep.shape == out.shape and keep.dtype == bool
        rejected.append(~keep[out])
        kept.append(keep[~out])
    assert np.mean(np.concatenate(rejected)) >= 0.95
    assert np.mean(np.concatenate(kept)) >= 0.95


def test_reject_outliers_method_is_validated():
    m0, m1, _ = _epipolar_scene(np.random.default_rng(0))
    with pytest.raises(ValueError, match="ransac method"):
        reject_outliers(m0, m1, method="lmeds")


def test_reject_outliers_needs_eight_points():
    rng = np.random.default_rng(0)
    keep = reject_outliers(rng.normal(size=(7, 2)), rng.normal(size=(7, 2)))
    assert keep.shape == (7,) and keep.all()


@pytest.mark.parametrize("m", [0, 1, 39, 40, 500])
def test_sample_tracks_shapes(m):
    rng = np.random.default_rng(1)
    tracks = np.c_[np.arange(m, dtype=np.float32), rng.normal(size=(m, 4))].astype(np.float32)
    out, valid = sample_tracks(tracks, 40, rng=rng)
    assert out.shape == (40, 5) and out.dtype == np.float32
    assert valid == (m > 0)
    if m == 0:
        assert np.all(out == 0.0)
        return
    rows = out[:, 0].astype(int)
    assert np.all((rows >= 0) & (rows < m))
    np.testing.assert_array_equal(out, tracks[rows])
    if m >= 40:
        assert len(np.unique(rows)) == 40
    else:
        assert set(rows.tolist()) == set(range(m))


def test_sample_tracks_empty_without_shape():
    out, valid = sample_tracks(np.zeros((0,)), rng=np.random.default_rng(0))
    assert out.shape == (40, 5) and not valid


def test_sample_tracks_is_seeded():
    tracks = np.random.default_rng(0).normal(size=(100, 5)).astype(np.float32)
    a, _ = sample_tracks(tracks, rng=np.random.default_rng(7))
    b, _ = sample_tracks(tracks, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


def test_usac_failure_falls_back_to_ransac(monkeypatch):
    """OpenCV 5.1's USAC can raise on degenerate sets; the check then uses RANSAC (or keeps all)."""
    import cv2

    from bulletrace.vision import features

    rng = np.random.default_rng(0)
    points = np.c_[rng.uniform(-3, 3, (60, 2)), rng.uniform(4, 10, 60)]  # a 3-D scene, two views
    rot = cv2.Rodrigues(np.array([0.0, 0.05, 0.0]))[0]
    prev = points[:, :2] / points[:, 2:]
    moved = points @ rot.T + [0.3, 0.1, 0.2]
    cur = moved[:, :2] / moved[:, 2:]
    cur[:6, 1] += 0.05  # six outliers, 23 virtual px (focal 460) off the true match
    real = cv2.findFundamentalMat
    methods = []

    def flaky(a, b, method, *args):
        methods.append(method)
        if method == cv2.USAC_FAST:
            raise cv2.error("(-215:Assertion failed) !model.empty() in function 'setModelParameters'")
        return real(a, b, method, *args)

    monkeypatch.setattr(features.cv2, "findFundamentalMat", flaky)
    keep = features.reject_outliers(prev, cur, method="usac")
    assert methods == [cv2.USAC_FAST, cv2.FM_RANSAC]
    assert not keep[:6].any() and keep[6:].mean() > 0.9
    monkeypatch.setattr(features.cv2, "findFundamentalMat",
                        lambda *a: (_ for _ in ()).throw(cv2.error("always")))
    assert features.reject_outliers(prev, cur).all()  # no model at all: keep everything
