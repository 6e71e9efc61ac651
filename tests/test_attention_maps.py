"""Tests of the gaze-based attention maps (equation 1 of the paper)."""

from __future__ import annotations

import numpy as np
import pytest

from bulletrace.vision.attention.maps import (
    attention_map,
    attention_map_with_validity,
    attention_maps_for_frames,
    default_sigma_px2,
    gaze_window_indices,
    scale_gaze_px,
)

pytestmark = pytest.mark.unit  # make test-fast

# Tolerances against the direct evaluation below: the module stores float32 (relative
# rounding 6e-8) and cuts each Gaussian off 6 standard deviations from its sample, where it
# is exp(-18) = 1.5e-8 of its peak (so absolute differences up to ~1.5e-8 of the map's peak,
# and the normalising sum changes by less than that fraction).
_RTOL = 1e-6
_ATOL = 1e-7


def _eq1_reference(gaze_uv: np.ndarray, shape: tuple[int, int], var_px2: float) -> np.ndarray:
    """Equation 1 evaluated directly: max over samples of exp(-1/2 d^T Sigma^-1 d), Sigma =
    var * I, at every pixel (pixel [v, u] centred at (u, v)); NaN rows skipped; sum 1."""
    h, w = shape
    v, u = np.mgrid[:h, :w].astype(np.float64)
    sigma_inv = np.linalg.inv(np.diag([var_px2, var_px2]))
    out = np.zeros((h, w))
    for gu, gv in np.asarray(gaze_uv, np.float64):
        if not (np.isfinite(gu) and np.isfinite(gv)):
            continue
        d = np.stack([u - gu, v - gv], axis=-1)  # (h, w, 2)
        maha = np.einsum("hwi,ij,hwj->hw", d, sigma_inv, d)
        out = np.maximum(out, np.exp(-0.5 * maha))
    return out / out.sum()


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


def test_eq1_at_paper_resolution_matches_direct_evaluation():
    # 25 gaze samples at the paper's 800x600: Sigma = diag(200, 200) px^2, no scaling.
    rng = np.random.default_rng(0)
    g = np.c_[rng.uniform(-10, 810, 25), rng.uniform(-10, 610, 25)]
    m, valid = attention_map_with_validity(g, (600, 800))
    assert valid and m.shape == (600, 800)
    ref = _eq1_reference(g, (600, 800), 200.0)
    np.testing.assert_allclose(m, ref, rtol=_RTOL, atol=_ATOL * ref.max())


def test_eq1_at_half_resolution_matches_direct_evaluation():
    # The same 25 samples given in 800x600 pixels, mapped to a 400x300 map. Pixel centres at
    # integers in both images: u' = (u + 0.5) * 400/800 - 0.5 = u/2 - 0.25 (likewise v), and
    # the variance scales with the width squared: 200 * (400/800)**2 = 50 px^2.
    rng = np.random.default_rng(1)
    g800 = np.c_[rng.uniform(-10, 810, 25), rng.uniform(-10, 610, 25)]
    g400 = g800 / 2.0 - 0.25
    m, valid = attention_map_with_validity(scale_gaze_px(g800, (600, 800), (300, 400)), (300, 400))
    assert valid and m.shape == (300, 400)
    ref = _eq1_reference(g400, (300, 400), 50.0)
    np.testing.assert_allclose(m, ref, rtol=_RTOL, atol=_ATOL * ref.max())
    # The default variance is the paper's scaled one: an explicit 50 px^2 gives the same map.
    np.testing.assert_array_equal(m, attention_map(g400, (300, 400), sigma_px2=50.0))


def test_max_not_sum():
    g = np.array([[100.0, 100.0], [112.0, 104.0]])  # 12.6 px apart at sigma^2 = 50
    a = attention_map(g, (300, 400))
    ref = _eq1_reference(g, (300, 400), 50.0)
    np.testing.assert_allclose(a, ref, rtol=_RTOL, atol=_ATOL * ref.max())
    # A sum of the two Gaussians (normalised) is a different map.
    v, u = np.mgrid[:300, :400]
    summed = sum(np.exp(-((u - gu) ** 2 + (v - gv) ** 2) / 100.0) for gu, gv in g)
    summed /= summed.sum()
    assert np.max(np.abs(a - summed)) > 0.05 * summed.max()
    # A repeated sample changes nothing under the max (it would double-weight a sum).
    b = attention_map(np.vstack([g[:1], g]), (300, 400))
    np.testing.assert_allclose(b, ref, rtol=_RTOL, atol=_ATOL * ref.max())
    # Both peaks are equal: the max, unlike a sum, does not pile the overlap up.
    assert a[100, 100] == pytest.approx(a[104, 112], rel=1e-6)


def test_nan_ignored_and_invalid_cases():
    shape = (300, 400)
    g = np.array([[120.0, 80.0], [np.nan, np.nan], [130.0, np.nan]])
    ref = _eq1_reference(g[:1], shape, 50.0)
    np.testing.assert_allclose(attention_map(g, shape), ref, rtol=_RTOL, atol=_ATOL * ref.max())
    for bad in (np.full((25, 2), np.nan), np.zeros((0, 2)), np.array([[-500.0, 150.0]])):
        m, valid = attention_map_with_validity(bad, shape)
        assert not valid
        np.testing.assert_allclose(m, 1.0 / (300 * 400))
    # Just outside the image: its tail still counts, peaking on the border.
    m, valid = attention_map_with_validity(np.array([[-5.0, 150.0]]), shape)
    assert valid and np.unravel_index(np.argmax(m), shape) == (150, 0)
    assert m.sum() == pytest.approx(1.0, abs=1e-5)
    ref = _eq1_reference(np.array([[-5.0, 150.0]]), shape, 50.0)
    np.testing.assert_allclose(m, ref, rtol=_RTOL, atol=_ATOL * ref.max())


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
    ref = _eq1_reference(gaze_px[j - 12 : j + 13], (300, 400), 50.0)
    np.testing.assert_allclose(maps[k], ref, rtol=_RTOL, atol=_ATOL * ref.max())
    # Next to the gap the window holds only the samples on its own side.
    idx = gaze_window_indices(gaze_t, 0.85, rate, 12)
    assert idx.size > 0 and np.all(gaze_t[idx] < 0.8)
