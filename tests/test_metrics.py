"""Tests of the saliency metrics against hand-computed values.

Expected numbers are worked out by hand from the published definitions (the
arithmetic is in the comments) or by an independent plain-numpy reference in
the test, never by calling the code under test.
"""

from __future__ import annotations

import numpy as np
import pytest

from bulletrace.vision.metrics import auc_judd, auc_judd_curve, cc, kl_divergence, nss, sim

pytestmark = pytest.mark.unit  # make test-fast

EPS = 2.220446049250313e-16  # MATLAB eps = 2**-52, the MIT benchmark's KL regulariser


# ----------------------------------------------------------------------------- KL


def test_kl_hand_computed_with_matlab_eps():
    # gt [[1,1],[0,0]] -> [.5, .5, 0, 0]; pred ones -> .25 each.
    # Each gt pixel: .5 * log(eps + .5 / (.25 + eps)); .5 / (.25 + eps) = 2 / (1 + 4 eps)
    # = 2 - 8 eps, + eps = 2 - 7 eps (all exact in float64), log = log 2 - 3.5 eps.
    # Two pixels: 2 * .5 * (log 2 - 3.5 eps) = log 2 - 3.5 eps = 0.69314718055994453 - 7.8e-16.
    gt = np.array([[1.0, 1.0], [0.0, 0.0]])
    pred = np.ones((2, 2))
    assert kl_divergence(gt, pred) == pytest.approx(np.log(2.0) - 3.5 * EPS, abs=2.5e-16)
    # gt -> [1, 0, 0, 0]: log(eps + 1 / (.25 + eps)) = log 4 - ~4 eps.
    gt = np.array([[3.0, 0.0], [0.0, 0.0]])
    assert kl_divergence(gt, pred) == pytest.approx(np.log(4.0), abs=2e-15)
    # Not symmetric: pred mass where gt has none costs nothing; each of the 4 pixels
    # .25 * log(eps + .25 / (.25 + eps)) ~ .25 * (eps - 4 eps) -> total ~ -3 eps.
    assert kl_divergence(pred, pred) == pytest.approx(-3.0 * EPS, abs=2e-16)


def test_kl_default_eps_is_machine_eps():
    # gt -> [1, 0, 0, 0], pred -> [0, 1/3, 1/3, 1/3]: the only term is
    # 1 * log(eps + 1 / (0 + eps)) = log(2**-52 + 2**52) = log(2**52) (the 2**-52 is lost
    # in rounding) = 52 log 2 = 36.04365338911715. With eps = 1e-7 it would be
    # log(1e-7 + 1e7) = 7 log 10 = 16.11809565095832.
    gt = np.array([[1.0, 0.0], [0.0, 0.0]])
    pred = np.array([[0.0, 1.0], [1.0, 1.0]])
    assert kl_divergence(gt, pred) == pytest.approx(52.0 * np.log(2.0), rel=1e-15)
    assert kl_divergence(gt, pred, eps=1e-7) == pytest.approx(7.0 * np.log(10.0), rel=1e-12)


def test_kl_of_equal_maps_is_eps_scale_not_zero():
    # For equal normalised maps g: g * log(eps + g / (g + eps)) ~ g * (eps - eps / g)
    # = g eps - eps per pixel; summed over n pixels with g > 0 (sum g = 1): eps - n eps.
    a = np.random.default_rng(0).random((30, 40)) + 0.1
    assert kl_divergence(a, a) == pytest.approx(-(a.size - 1) * EPS, rel=1e-3)
    assert kl_divergence(a, a, eps=1e-12) == pytest.approx(-(a.size - 1) * 1e-12, rel=1e-3)


# ----------------------------------------------------------------------------- CC


def test_cc_hand_computed():
    # a = [1,2,3,4] -> centred [-1.5,-.5,.5,1.5], sum of squares 5;
    # b = [1,0,0,3] (mean 1) -> centred [0,-1,-1,2], sum of squares 6;
    # sum of products 0 + .5 - .5 + 3 = 3 -> CC = 3 / sqrt(5 * 6) = 0.5477225575051661.
    a = np.array([[1.0, 2.0], [3.0, 4.0]])
    b = np.array([[1.0, 0.0], [0.0, 3.0]])
    assert cc(a, b) == pytest.approx(3.0 / np.sqrt(30.0), rel=1e-14)
    assert cc(b, a) == pytest.approx(3.0 / np.sqrt(30.0), rel=1e-14)


def test_cc_invariances():
    rng = np.random.default_rng(0)
    a = rng.random((30, 40))
    assert cc(a, a) == pytest.approx(1.0, abs=1e-14)
    assert cc(a, 2.0 * a + 3.0) == pytest.approx(1.0, abs=1e-14)
    assert cc(a, -a) == pytest.approx(-1.0, abs=1e-14)
    assert abs(cc(rng.random((100, 100)), rng.random((100, 100)))) < 0.05


def test_cc_constant_map_is_nan():
    rng = np.random.default_rng(1)
    a = rng.random((300, 400))
    # 1/120000 is not exactly representable: the float mean differs from the entries in
    # the last bits, so "centred" values are ~1e-21 rather than 0; still constant.
    c = np.full((300, 400), 1.0 / 120000.0)
    assert np.isnan(cc(c, a)) and np.isnan(cc(a, c)) and np.isnan(cc(c, c))
    assert np.isnan(cc(np.ones((2, 2)), np.array([[1.0, 2.0], [3.0, 4.0]])))
    out = cc(np.stack([c[:10, :10], a[:10, :10]]), np.stack([a[:10, :10], a[:10, :10]]))
    assert np.isnan(out[0]) and out[1] == pytest.approx(1.0)


# ----------------------------------------------------------------------------- NSS


def test_nss_hand_computed():
    # pred [1,2,3,4]: mean 2.5, population variance (2.25+.25+.25+2.25)/4 = 1.25 (ddof = 0;
    # MATLAB's std, ddof = 1, would give 5/3 and NSS 1.5/sqrt(5/3) = 1.1619 instead).
    pred = np.array([[1.0, 2.0], [3.0, 4.0]])
    mask = np.array([[0, 0], [0, 1]])
    assert nss(mask, pred) == pytest.approx(1.5 / np.sqrt(1.25), rel=1e-14)  # 1.3416
    mask = np.array([[1, 0], [0, 1]])  # (-1.5 + 1.5) / 2
    assert nss(mask, pred) == pytest.approx(0.0, abs=1e-12)
    # Points (u, v) mean the same pixels.
    assert nss(np.array([[1.0, 1.0]]), pred) == pytest.approx(1.5 / np.sqrt(1.25), rel=1e-14)
    # Rounded to pixels (0, 0) and (1, 1); the point outside the map is ignored.
    pts = np.array([[0.2, -0.1], [1.1, 0.9], [5.0, 5.0]])
    assert nss(pts, pred) == pytest.approx(0.0, abs=1e-12)


def test_nss_constant_map_and_no_fixations_are_nan():
    fix = np.zeros((300, 400))
    fix[100, 100:120] = 1
    # The float std of this map is ~1.7e-21, not 0; it is still a constant map.
    assert np.isnan(nss(fix, np.full((300, 400), 1.0 / 120000.0)))
    assert np.isnan(nss(fix, np.ones((300, 400))))
    assert np.isnan(nss(np.zeros((2, 2)), np.array([[1.0, 2.0], [3.0, 4.0]])))
    pred = np.stack([np.full((2, 2), 0.1), np.array([[1.0, 2.0], [3.0, 4.0]])])
    out = nss(np.stack([np.eye(2)[::-1], [[0, 0], [0, 1]]]), pred)
    assert np.isnan(out[0]) and out[1] == pytest.approx(1.5 / np.sqrt(1.25), rel=1e-14)


# ----------------------------------------------------------------------------- SIM


def test_sim_mit_range_normalisation_hand_computed():
    a = np.array([[0.0, 1.0], [2.0, 3.0]])
    b = np.array([[1.0, 1.0], [1.0, 4.0]])
    # MIT similarity.m: a -> (a - 0) / 3 = [0, 1/3, 2/3, 1], sum 2 -> [0, 1/6, 1/3, 1/2];
    # b -> (b - 1) / 3 = [0, 0, 0, 1] -> [0, 0, 0, 1]; min -> [0, 0, 0, 1/2]: SIM = 1/2.
    assert sim(a, b) == pytest.approx(0.5, abs=1e-15)
    assert sim(a, b, normalise="range") == pytest.approx(0.5, abs=1e-15)
    # Sum only (pysaliency): a/6 = [0, 1/6, 1/3, 1/2], b/7 = [1/7, 1/7, 1/7, 4/7];
    # min -> [0, 1/7, 1/7, 1/2]: 2/7 + 1/2 = 11/14 = 0.7857.
    assert sim(a, b, normalise="sum") == pytest.approx(11.0 / 14.0, abs=1e-15)
    # Offset maps: range normalisation removes the +10, sum normalisation does not:
    # (a + 10)/46 = [10, 11, 12, 13]/46 vs b/7: min -> [1/7, 1/7, 1/7, 13/46]
    # = 3/7 + 13/46 = 229/322 = 0.7112.
    assert sim(a + 10.0, b) == pytest.approx(0.5, abs=1e-15)
    assert sim(a + 10.0, b, normalise="sum") == pytest.approx(229.0 / 322.0, abs=1e-15)
    # Both maps non-constant and overlapping: c = [5, 4, 3, 1] -> (c - 1)/4 = [1, .75, .5, 0],
    # sum 2.25 -> [4/9, 1/3, 2/9, 0]; min with [0, 1/6, 1/3, 1/2] -> [0, 1/6, 2/9, 0] = 7/18.
    c = np.array([[5.0, 4.0], [3.0, 1.0]])
    assert sim(a, c) == pytest.approx(7.0 / 18.0, abs=1e-15)
    # Sum only: c/13 = [5, 4, 3, 1]/13; min -> [0, 1/6, 3/13, 1/13] = 1/6 + 4/13 = 37/78.
    assert sim(a, c, normalise="sum") == pytest.approx(37.0 / 78.0, abs=1e-15)


def test_sim_edge_cases():
    rng = np.random.default_rng(2)
    a = rng.random((30, 40))
    for mode in ("range", "sum"):
        assert sim(a, 5.0 * a, normalise=mode) == pytest.approx(1.0, abs=1e-12)
        assert sim([[1.0, 1.0], [0.0, 0.0]], [[0.0, 0.0], [1.0, 1.0]], normalise=mode) == 0.0
    # Sum only: [.5, .5, 0, 0] vs [.25] * 4 -> .25 + .25 = .5.
    assert sim([[1.0, 1.0], [0.0, 0.0]], np.ones((2, 2)), normalise="sum") == pytest.approx(0.5)
    # MIT: a constant non-zero map is 0/0 -> NaN; an all-zero map stays zero -> SIM 0.
    assert np.isnan(sim(np.ones((2, 2)), [[1.0, 1.0], [0.0, 0.0]]))
    assert np.isnan(sim(a, np.full((30, 40), 1.0 / 1200.0)))
    assert sim(np.zeros((2, 2)), [[1.0, 2.0], [3.0, 4.0]]) == 0.0
    with pytest.raises(ValueError, match="normalise"):
        sim(a, a, normalise="minmax")


# ----------------------------------------------------------------------------- AUC-Judd


def test_auc_judd_hand_computed_distinct_values():
    pred = np.array([[1.0, 2.0], [3.0, 4.0]])
    # Fixation on the top pixel only: (0,0), (0,1), (1,1) -> 1.
    assert auc_judd(np.array([[0, 0], [0, 1]]), pred) == pytest.approx(1.0)
    # Fixations on 4 and 1: (0,0), (0,.5), (1,1), (1,1) -> (1 - 0) * (.5 + 1) / 2 = 0.75.
    assert auc_judd(np.array([[1, 0], [0, 1]]), pred) == pytest.approx(0.75)
    # Fixation on the lowest pixel: (0,0), (1,1), (1,1) -> 0.5.
    assert auc_judd(np.array([[1, 0], [0, 0]]), pred) == pytest.approx(0.5)


def test_auc_judd_uniform_map_is_half():
    # Single threshold (the constant): TPR = 20/20, FPR = 119980/119980 -> points
    # (0,0), (1,1), (1,1): area 1/2. (The untied formula gave 0.025 here.)
    fix = np.zeros((300, 400))
    fix[100, 100:120] = 1
    assert auc_judd(fix, np.ones((300, 400))) == pytest.approx(0.5, abs=1e-15)
    assert auc_judd(fix, np.full((300, 400), 1.0 / 120000.0)) == pytest.approx(0.5, abs=1e-15)
    fpr, tpr = auc_judd_curve(fix, np.ones((300, 400)))
    np.testing.assert_array_equal(fpr, [0.0, 1.0, 1.0])
    np.testing.assert_array_equal(tpr, [0.0, 1.0, 1.0])


# A 3x4 map with exact zeros and fixated pixels tied at 0 (marked *):
#     0*  0   0   0
#     0   1*  1   0
#     0*  2   3*  0
# N_fix = 4 (values 0, 0, 1, 3); N_non = 8 (values 0 x6, 1, 2).
_S34 = np.array([[0.0, 0, 0, 0], [0, 1, 1, 0], [0, 2, 3, 0]])
_F34 = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, 0, 1, 0]])


def test_auc_judd_ties_hand_computed_3x4():
    # Thresholds = distinct fixated values 3, 1, 0:
    #   th 3: TP 1/4 (the 3), FP 0/8;  th 1: TP 2/4 (3, 1), FP 2/8 (1, 2);  th 0: TP 4/4, FP 8/8.
    # Points (0,0) (0,.25) (.25,.5) (1,1) (1,1); trapezoid:
    #   .25 * (.25 + .5) / 2 + .75 * (.5 + 1) / 2 = .09375 + .5625 = 21/32 = 0.65625.
    fpr, tpr = auc_judd_curve(_F34, _S34)
    np.testing.assert_allclose(fpr, [0.0, 0.0, 0.25, 1.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(tpr, [0.0, 0.25, 0.5, 1.0, 1.0], atol=1e-15)
    assert auc_judd(_F34, _S34) == pytest.approx(21.0 / 32.0, abs=1e-15)
    # The full tie-aware ROC (Mann-Whitney) is lower: over the 32 (fix, non) pairs,
    # 3 beats all 8; 1 beats six 0s and ties the 1 (6.5); each fixated 0 ties six 0s (3 + 3):
    # (8 + 6.5 + 6) / 32 = 20.5 / 32. The Judd curve skips the non-fixated value 2, adding
    # (1/8 gap in FPR) * (1/4 step in TPR) / 2 = 0.5 / 32.
    assert auc_judd(_F34, _S34) - 20.5 / 32 == pytest.approx(0.5 / 32, abs=1e-15)
    # Points (u, v) give the same fixations.
    pts = np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 2.0], [2.0, 2.0]])
    assert auc_judd(pts, _S34) == pytest.approx(21.0 / 32.0, abs=1e-15)


def test_auc_judd_false_positive_rate_never_exceeds_one():
    # On the 3x4 map the untied formula fp = (#pixels >= th - i) / (#pixels - N) gives
    # (12 - 3) / 8 = 9/8 at the third fixation (i = 3, th = 0); the tie-aware one stays <= 1.
    fpr, tpr = auc_judd_curve(_F34, _S34)
    assert fpr.max() <= 1.0 and tpr.max() <= 1.0
    rng = np.random.default_rng(3)
    for _ in range(50):
        s = np.maximum(rng.integers(-6, 4, size=(6, 7)), 0).astype(float)  # mostly zeros
        fix = rng.random((6, 7)) < 0.4
        if not fix.any() or fix.all():
            continue
        fpr, tpr = auc_judd_curve(fix, s)
        assert np.all((fpr >= 0) & (fpr <= 1)) and np.all((tpr >= 0) & (tpr <= 1))
        assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0)
        assert 0.0 <= auc_judd(fix, s) <= 1.0


def _mann_whitney(s: np.ndarray, fix: np.ndarray) -> float:
    """P(s_fix > s_non) + P(s_fix == s_non) / 2 over all (fixated, non-fixated) pixel pairs."""
    sf, sn = s[fix][:, None], s[~fix][None, :]
    return float(np.mean(sf > sn) + 0.5 * np.mean(sf == sn))


def _judd_reference(s: np.ndarray, fix: np.ndarray) -> float:
    """The tie-aware Judd definition written out with a plain loop over thresholds."""
    sf, sn = s[fix].ravel(), s[~fix].ravel()
    pts = [(0.0, 0.0)]
    for th in sorted(set(sf.tolist()), reverse=True):
        pts.append((np.count_nonzero(sn >= th) / sn.size, np.count_nonzero(sf >= th) / sf.size))
    pts.append((1.0, 1.0))
    return sum((x1 - x0) * (y0 + y1) / 2 for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]))


def test_auc_judd_equals_tie_aware_roc_when_every_value_is_fixated():
    rng = np.random.default_rng(4)
    # Integer-valued map, about 60% exact zeros.
    s = np.maximum(rng.integers(-6, 5, size=(40, 50)), 0).astype(float)
    fix = rng.random(s.shape) < 0.1
    for v in np.unique(s):  # make sure every distinct value occurs at some fixated pixel
        fix[tuple(np.argwhere(s == v)[0])] = True
    assert auc_judd(fix, s) == pytest.approx(_mann_whitney(s, fix), abs=1e-12)
    # A smooth map quantised to 3 decimals, so that its tail is exactly 0 and it has few
    # distinct values: fixate one pixel of each distinct value plus a sparse grid.
    v, u = np.mgrid[:60, :80]
    g = np.round(np.exp(-((u - 50.3) ** 2 + (v - 20.6) ** 2) / (2 * 6.0**2)), 3)
    assert np.mean(g == 0) > 0.5
    fix = (u % 7 == 0) & (v % 5 == 0)
    _, first = np.unique(g, return_index=True)
    fix.ravel()[first] = True
    assert fix.mean() < 0.25
    assert auc_judd(fix, g) == pytest.approx(_mann_whitney(g, fix), abs=1e-12)


def test_auc_judd_matches_loop_reference_with_zero_ties():
    # Sparse fixations, several of them in the exact-zero tail: not every value is fixated,
    # so compare with the definition looped out by hand, and check it bounds Mann-Whitney.
    v, u = np.mgrid[:60, :80]
    g = np.exp(-((u - 30.0) ** 2 + (v - 25.0) ** 2) / (2 * 5.0**2))
    g[g < np.exp(-18.0)] = 0.0
    rng = np.random.default_rng(5)
    fix = np.zeros(g.shape, bool)
    fix.ravel()[rng.choice(g.size, 30, replace=False)] = True
    fix[26, 31] = fix[24, 29] = True
    assert np.count_nonzero(g[fix] == 0) >= 5  # ties at zero among the fixations
    ref = _judd_reference(g, fix)
    assert auc_judd(fix, g) == pytest.approx(ref, abs=1e-12)
    assert auc_judd(fix, g) >= _mann_whitney(g, fix) - 1e-12


def test_auc_judd_ranks_gaussian_map_high_and_nan_cases():
    v, u = np.mgrid[:60, :80]
    pred = np.exp(-((u - 40) ** 2 + (v - 30) ** 2) / 50.0)
    fix = np.zeros((60, 80))
    fix[30, 40] = fix[31, 42] = fix[28, 38] = 1
    assert auc_judd(fix, pred) > 0.99
    assert np.isnan(auc_judd(np.zeros((60, 80)), pred))  # no fixations
    assert np.isnan(auc_judd(np.ones((60, 80)), pred))  # no non-fixated pixels
    bad = pred.copy()
    bad[0, 0] = np.nan
    assert np.isnan(auc_judd(fix, bad))


# ----------------------------------------------------------------------------- shapes


def test_batched():
    rng = np.random.default_rng(2)
    gt = rng.random((3, 10, 12))
    pred = rng.random((3, 10, 12))
    fix = rng.random((3, 10, 12)) > 0.9
    for fn, args in [
        (kl_divergence, (gt, pred)),
        (cc, (gt, pred)),
        (sim, (gt, pred)),
        (nss, (fix, pred)),
        (auc_judd, (fix, pred)),
    ]:
        out = fn(*args)
        assert isinstance(out, np.ndarray) and out.shape == (3,)
        single = [fn(args[0][b], args[1][b]) for b in range(3)]
        np.testing.assert_allclose(out, single)
    out = sim(gt, pred, normalise="sum")
    np.testing.assert_allclose(out, [sim(gt[b], pred[b], normalise="sum") for b in range(3)])


def test_torch_tensors():
    torch = pytest.importorskip("torch")
    a = np.random.default_rng(3).random((8, 8)) + 0.1
    assert cc(torch.tensor(a), torch.tensor(a)) == pytest.approx(1.0)
    assert kl_divergence(torch.tensor(a), a) == pytest.approx(-(a.size - 1) * EPS, rel=1e-3)
