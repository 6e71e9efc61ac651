"""Tests of the gaze-based attention maps (equation 1 of the paper)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from bulletrace.vision.attention_maps import (
    attention_map,
    attention_map_with_validity,
    attention_maps_for_frames,
    default_sigma_px2,
    gaze_window_indices,
    scale_gaze_px,
)


def _moments(m: np.ndarray):
    m = m.astype(np.float64)
    v, u = np.mgrid[: m.shape[0], : m.shape[1]]
    mu_u, mu_v = (m * u).sum(), (m * v).sum()
    cov = np.array(
        [
            [(m * (u - mu_u) ** 2).sum(), (m * (u - mu_u) * (v - mu_v)).sum()],
            [(m * (u - mu_u) * (v - mu_v)).sum(), (m * (v - mu_v) ** 2).sum()],
        ]
    )
    return np.array([mu_u, mu_v]), cov


@pytest.mark.parametrize("shape,var", [((300, 400), 50.0), ((600, 800), 200.0)])
def test_single_fixation_peak_sum_covariance(shape, var):
    assert default_sigma_px2(shape[1]) == pytest.approx(var)
    g = np.array([[shape[1] * 0.52 + 0.3, shape[0] * 0.47 - 0.2]])
    m = attention_map(g, shape)
    assert m.shape == shape and m.dtype == np.float32
    assert m.sum() == pytest.approx(1.0, abs=1e-5)
    peak = np.unravel_index(np.argmax(m), m.shape)
    assert peak == (round(g[0, 1]), round(g[0, 0]))
    mu, cov = _moments(m)
    np.testing.assert_allclose(mu, g[0], atol=1e-3)
    np.testing.assert_allclose(np.diag(cov), [var, var], rtol=0.01)
    assert abs(cov[0, 1]) < 1e-3 * var


def test_max_of_gaussians_matches_dense_reference():
    rng = np.random.default_rng(0)
    shape = (300, 400)
    g = np.c_[rng.uniform(-10, 410, 25), rng.uniform(-10, 310, 25)]
    s2 = default_sigma_px2(400)
    v, u = np.mgrid[:300, :400]
    d2 = (u[None] - g[:, 0, None, None]) ** 2 + (v[None] - g[:, 1, None, None]) ** 2
    dense = np.max(np.exp(-d2 / (2 * s2)), axis=0)
    dense /= dense.sum()
    m, valid = attention_map_with_validity(g, shape)
    assert valid
    np.testing.assert_allclose(m, dense, rtol=1e-5, atol=1e-10)


def test_max_not_sum():
    # Two coincident fixations give the same map as one (a sum would not change
    # the normalised map either, so use one coincident plus one distant).
    a = attention_map(np.array([[100.0, 100.0], [300.0, 200.0]]), (300, 400))
    b = attention_map(np.array([[100.0, 100.0], [100.0, 100.0], [300.0, 200.0]]), (300, 400))
    np.testing.assert_allclose(a, b, rtol=1e-6)
    assert a[100, 100] == pytest.approx(a[200, 300], rel=1e-6)


def test_nan_ignored_and_invalid_cases():
    shape = (300, 400)
    g = np.array([[120.0, 80.0], [np.nan, np.nan], [130.0, np.nan]])
    np.testing.assert_array_equal(attention_map(g, shape), attention_map(g[:1], shape))
    for bad in (np.full((25, 2), np.nan), np.zeros((0, 2)), np.array([[-500.0, 150.0]])):
        m, valid = attention_map_with_validity(bad, shape)
        assert not valid
        np.testing.assert_allclose(m, 1.0 / (300 * 400))
    # Just outside the image: its tail still counts, peaking on the border.
    m, valid = attention_map_with_validity(np.array([[-5.0, 150.0]]), shape)
    assert valid and np.unravel_index(np.argmax(m), shape) == (150, 0)
    assert m.sum() == pytest.approx(1.0, abs=1e-5)


def test_scale_gaze_px():
    g = np.array([[399.5, 299.5], [0.0, 0.0], [-0.5, -0.5]])
    np.testing.assert_allclose(
        scale_gaze_px(g, (600, 800), (300, 400)), [[199.5, 149.5], [-0.25, -0.25], [-0.5, -0.5]]
    )


def test_window_and_frame_validity():
    rate = 60.0
    gaze_t = np.arange(0, 120) / rate  # 0 .. 1.983 s
    keep = (gaze_t < 0.8) | (gaze_t > 1.3)  # a gap in the record
    gaze_t = gaze_t[keep]
    rng = np.random.default_rng(0)
    gaze_px = np.c_[rng.uniform(50, 350, gaze_t.size), rng.uniform(50, 250, gaze_t.size)]
    gaze_px[5] = np.nan
    frame_t = np.arange(-0.4, 2.6, 1 / 15.0)
    maps, valid = attention_maps_for_frames(gaze_t, gaze_px, frame_t, (300, 400))
    assert maps.shape == (frame_t.size, 300, 400) and maps.dtype == np.float32
    np.testing.assert_allclose(maps.sum(axis=(1, 2)), 1.0, atol=1e-5)
    reach = 13 / rate
    d = np.min(np.abs(frame_t[:, None] - gaze_t[None]), axis=1)
    np.testing.assert_array_equal(valid, d <= reach)
    assert (~valid).sum() >= 5 and valid.sum() >= 20
    # Before the record, inside the gap and after the record: invalid, uniform.
    for t in (-0.4, 1.0667, 2.4667):
        k = int(np.argmin(np.abs(frame_t - t)))
        assert not valid[k]
        np.testing.assert_allclose(maps[k], 1.0 / (300 * 400))
    # A frame well inside the record uses exactly the nearest sample +- 12.
    k = int(np.argmin(np.abs(frame_t - 0.4)))
    j = int(np.argmin(np.abs(gaze_t - frame_t[k])))
    idx = gaze_window_indices(gaze_t, float(frame_t[k]), rate, 12)
    np.testing.assert_array_equal(idx, np.arange(j - 12, j + 13))
    np.testing.assert_allclose(maps[k], attention_map(gaze_px[j - 12 : j + 13], (300, 400)))
    # Next to the gap the window holds only the samples on its own side.
    idx = gaze_window_indices(gaze_t, 0.85, rate, 12)
    assert idx.size > 0 and np.all(gaze_t[idx] < 0.8)


def test_print_attention_map_timing():
    """Reports the time of one 400x300 map from 25 samples (no assertion on timing)."""
    rng = np.random.default_rng(0)
    g = np.array([200.0, 150.0]) + rng.normal(0.0, 30.0, (25, 2))
    for _ in range(10):
        attention_map(g, (300, 400))
    times = []
    for _ in range(100):
        t0 = time.perf_counter()
        attention_map(g, (300, 400))
        times.append(time.perf_counter() - t0)
    print(f"\nattention_map 400x300, 25 samples: median {1e3 * np.median(times):.3f} ms")
