"""Tests of the saliency metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from bulletrace.vision.metrics import auc_judd, cc, kl_divergence, nss, sim


def test_identical_maps():
    rng = np.random.default_rng(0)
    a = rng.random((30, 40))
    # With eps = 1e-7 the MIT formula gives about -(n_pixels - 1) * eps here.
    assert kl_divergence(a, a) == pytest.approx(0.0, abs=a.size * 1e-7)
    assert kl_divergence(a, a, eps=1e-12) == pytest.approx(0.0, abs=1e-8)
    assert cc(a, a) == pytest.approx(1.0)
    assert cc(a, 2.0 * a + 3.0) == pytest.approx(1.0)
    assert cc(a, -a) == pytest.approx(-1.0)
    assert sim(a, 5.0 * a) == pytest.approx(1.0)


def test_cc_independent_noise():
    rng = np.random.default_rng(1)
    assert abs(cc(rng.random((100, 100)), rng.random((100, 100)))) < 0.05


def test_kl_hand_computed():
    gt = np.array([[1.0, 1.0], [0.0, 0.0]])  # -> 0.5, 0.5, 0, 0
    pred = np.ones((2, 2))  # -> 0.25 each
    assert kl_divergence(gt, pred) == pytest.approx(np.log(2.0), rel=1e-5)
    gt = np.array([[3.0, 0.0], [0.0, 0.0]])
    assert kl_divergence(gt, pred) == pytest.approx(np.log(4.0), rel=1e-5)
    # Not symmetric: pred mass where gt has none costs nothing.
    assert kl_divergence(pred, pred) == pytest.approx(0.0, abs=1e-6)


def test_sim_hand_computed():
    gt = np.array([[1.0, 1.0], [0.0, 0.0]])
    pred = np.ones((2, 2))
    assert sim(gt, pred) == pytest.approx(0.5)
    assert sim(gt, np.array([[0.0, 0.0], [1.0, 1.0]])) == pytest.approx(0.0)


def test_nss_hand_computed():
    pred = np.array([[1.0, 2.0], [3.0, 4.0]])  # mean 2.5, std sqrt(1.25)
    mask = np.array([[0, 0], [0, 1]])
    assert nss(mask, pred) == pytest.approx(1.5 / np.sqrt(1.25))
    mask = np.array([[1, 0], [0, 1]])
    assert nss(mask, pred) == pytest.approx(0.0, abs=1e-12)
    # Points (u, v) mean the same pixels.
    assert nss(np.array([[1.0, 1.0]]), pred) == pytest.approx(1.5 / np.sqrt(1.25))
    # Rounded to pixels (0, 0) and (1, 1); the point outside the map is ignored.
    pts = np.array([[0.2, -0.1], [1.1, 0.9], [5.0, 5.0]])
    assert nss(pts, pred) == pytest.approx(0.0, abs=1e-12)


def test_auc_judd_hand_computed():
    pred = np.array([[1.0, 2.0], [3.0, 4.0]])
    # Fixation on the top pixel only: perfect ranking.
    assert auc_judd(np.array([[0, 0], [0, 1]]), pred) == pytest.approx(1.0)
    # Fixations on 4 and 1: ROC points (0,0), (0,0.5), (1,1), (1,1) -> 0.75.
    assert auc_judd(np.array([[1, 0], [0, 1]]), pred) == pytest.approx(0.75)
    # Fixation on the lowest pixel: (0,0), (1,1), (1,1) -> 0.5.
    assert auc_judd(np.array([[1, 0], [0, 0]]), pred) == pytest.approx(0.5)


def test_auc_judd_ranks_gaussian_map_high():
    v, u = np.mgrid[:60, :80]
    pred = np.exp(-((u - 40) ** 2 + (v - 30) ** 2) / 50.0)
    fix = np.zeros((60, 80))
    fix[30, 40] = fix[31, 42] = fix[28, 38] = 1
    assert auc_judd(fix, pred) > 0.99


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


def test_torch_tensors():
    torch = pytest.importorskip("torch")
    a = np.random.default_rng(3).random((8, 8))
    assert cc(torch.tensor(a), torch.tensor(a)) == pytest.approx(1.0)
    assert kl_divergence(torch.tensor(a), a) == pytest.approx(0.0, abs=a.size * 1e-7)
