"""Saliency / attention-map metrics (after the MIT saliency benchmark, Bylinskii et al.).

Every metric takes one map (H, W) or a batch (B, H, W) and returns a float or
a (B,) float64 array respectively. ``gt`` is the ground-truth attention map,
``pred`` the predicted one; maps are non-negative (except where noted) and
need not be normalised. Torch tensors are accepted (converted with
``.detach().cpu().numpy()``).

Fixations for NSS and AUC-Judd: a binary (or non-negative) fixation map of the
same shape as ``pred`` (any value > 0 is a fixated pixel), or, for a single
(H, W) map, a (K, 2) array of fixation pixel coordinates (u, v) with the pixel
(0, 0) centre at (0, 0), rounded to the nearest pixel; points outside the map
are ignored.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def _np(x: Any) -> np.ndarray:
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _batch(x: Any) -> tuple[np.ndarray, bool]:
    a = _np(x)
    if a.ndim == 2:
        return a[None], True
    if a.ndim == 3:
        return a, False
    raise ValueError(f"expected an (H, W) or (B, H, W) map, got shape {a.shape}")


def _out(values: np.ndarray, single: bool) -> float | np.ndarray:
    return float(values[0]) if single else values


def _normalise_sum(a: np.ndarray) -> np.ndarray:
    s = a.sum(axis=(1, 2), keepdims=True)
    return a / np.where(s > 0, s, 1.0)


def _fixation_mask(fixations: Any, pred_shape: tuple[int, ...]) -> np.ndarray:
    f = _np(fixations)
    if f.shape == pred_shape or (f.ndim == 2 and (1,) + f.shape == pred_shape):
        return (f > 0).reshape(pred_shape)
    if len(pred_shape) == 3 and pred_shape[0] == 1 and f.ndim == 2 and f.shape[1] == 2:
        h, w = pred_shape[1:]
        mask = np.zeros(pred_shape, dtype=bool)
        uv = np.round(f[np.all(np.isfinite(f), axis=1)]).astype(np.int64)
        ok = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        mask[0, uv[ok, 1], uv[ok, 0]] = True
        return mask
    raise ValueError(
        f"fixations of shape {f.shape} match neither the map {pred_shape} nor (K, 2) points"
    )


def kl_divergence(gt: Any, pred: Any, eps: float = 1e-7) -> float | np.ndarray:
    """KL divergence of ``pred`` from ``gt`` (lower is better, 0 for equal maps).

    Both maps are normalised to sum 1, then
    ``KL = sum_x gt(x) * log(eps + gt(x) / (pred(x) + eps))`` (natural log,
    nats), the MIT saliency benchmark's definition; eps keeps zeros finite.
    """
    g, single = _batch(gt)
    p, _ = _batch(pred)
    g, p = _normalise_sum(g), _normalise_sum(p)
    kl = np.sum(g * np.log(eps + g / (p + eps)), axis=(1, 2))
    return _out(kl, single)


def cc(gt: Any, pred: Any) -> float | np.ndarray:
    """Pearson linear correlation coefficient between the pixels of two maps.

    ``CC = cov(gt, pred) / (std(gt) * std(pred))`` in [-1, 1]; NaN when a map
    is constant.
    """
    g, single = _batch(gt)
    p, _ = _batch(pred)
    g = g - g.mean(axis=(1, 2), keepdims=True)
    p = p - p.mean(axis=(1, 2), keepdims=True)
    num = np.sum(g * p, axis=(1, 2))
    den = np.sqrt(np.sum(g * g, axis=(1, 2)) * np.sum(p * p, axis=(1, 2)))
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)
    return _out(r, single)


def nss(fixations: Any, pred: Any) -> float | np.ndarray:
    """Normalised scanpath saliency: mean of the standardised ``pred`` at fixations.

    ``pred`` is standardised per map to zero mean and unit (population,
    ddof = 0) standard deviation; NSS is its mean over the fixated pixels.
    NaN for a constant map or no fixations.
    """
    p, single = _batch(pred)
    mask = _fixation_mask(fixations, p.shape)
    mu = p.mean(axis=(1, 2), keepdims=True)
    sd = p.std(axis=(1, 2), keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = (p - mu) / sd
        n = mask.sum(axis=(1, 2))
        r = np.where(
            (n > 0) & (sd[:, 0, 0] > 0), np.sum(np.where(mask, z, 0.0), axis=(1, 2)) / n, np.nan
        )
    return _out(r, single)


def sim(gt: Any, pred: Any) -> float | np.ndarray:
    """Similarity (histogram intersection): ``sum_x min(gt(x), pred(x))``.

    Both maps normalised to sum 1 first; 1 for equal maps, 0 for disjoint ones.
    """
    g, single = _batch(gt)
    p, _ = _batch(pred)
    s = np.sum(np.minimum(_normalise_sum(g), _normalise_sum(p)), axis=(1, 2))
    return _out(s, single)


def _auc_judd_one(s: np.ndarray, fix: np.ndarray) -> float:
    s = s.reshape(-1)
    th = np.sort(s[fix.reshape(-1)])[::-1]
    n_fix, n_pix = th.size, s.size
    if n_fix == 0 or n_fix == n_pix:
        return float("nan")
    # Number of pixels with saliency >= each threshold.
    s_sorted = np.sort(s)
    above = n_pix - np.searchsorted(s_sorted, th, side="left")
    i = np.arange(1, n_fix + 1)
    tp = np.concatenate([[0.0], i / n_fix, [1.0]])
    fp = np.concatenate([[0.0], (above - i) / (n_pix - n_fix), [1.0]])
    return float(np.sum(np.diff(fp) * (tp[1:] + tp[:-1]) * 0.5))


def auc_judd(fixations: Any, pred: Any) -> float | np.ndarray:
    """AUC-Judd: area under the ROC of ``pred`` as a classifier of fixated pixels.

    Thresholds are the saliency values at the N fixated pixels, in descending
    order; at the i-th threshold the true-positive rate is i / N and the
    false-positive rate is (#pixels >= threshold - i) / (#pixels - N); the
    curve is closed with (0, 0) and (1, 1) and integrated with the trapezoid
    rule (MIT benchmark definition, without its random jitter: ties are
    counted as above the threshold). NaN with no fixations or all fixated.
    """
    p, single = _batch(pred)
    mask = _fixation_mask(fixations, p.shape)
    r = np.array([_auc_judd_one(p[b], mask[b]) for b in range(p.shape[0])])
    return _out(r, single)
