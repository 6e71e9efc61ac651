"""Saliency / attention-map metrics, after the MIT saliency benchmark (Bylinskii et al.).

Every metric takes one map (H, W) or a batch (B, H, W) and returns a float or
a (B,) float64 array respectively. ``gt`` is the ground-truth attention map,
``pred`` the predicted one; maps are non-negative (except where noted) and
need not be normalised. Torch tensors are accepted (converted with
``.detach().cpu().numpy()``). Maps are compared at the resolution given (the
MIT code resizes the prediction to the ground truth first; callers do that
here).

Which benchmark definition each metric follows (MIT = the MATLAB code of the
MIT saliency benchmark, ``code_forMetrics/*.m``; pysaliency = the
``pysaliency`` package):

* :func:`kl_divergence`: MIT ``KLdiv.m`` exactly, including its regulariser
  ``eps`` = MATLAB ``eps`` = ``np.finfo(float).eps`` (the default); pysaliency
  agrees with that eps.
* :func:`cc`: MIT ``CC.m`` / pysaliency (Pearson correlation); NaN for a
  constant map (pysaliency returns 0 when only the first map is constant).
* :func:`nss`: pysaliency (population std, ddof = 0); MIT ``NSS.m`` uses
  MATLAB's ``std`` (ddof = 1), which scales NSS by ``sqrt(1 - 1/n_pixels)``
  (a relative difference of 4.2e-6 at 300x400). NaN for a constant map.
* :func:`sim`: MIT ``similarity.m`` by default (each map min-max normalised,
  then sum-normalised); ``normalise="sum"`` gives pysaliency's SIM (sum
  normalisation only).
* :func:`auc_judd`: MIT ``AUC_Judd.m`` (thresholds at the saliency values of
  the fixated pixels), with ties handled deterministically instead of by the
  MIT code's random jitter; identical to the MIT formula without jitter when
  the fixated pixels' saliency values are distinct.

Fixations for NSS and AUC-Judd: a binary (or non-negative) fixation map of the
same shape as ``pred`` (any value > 0 is a fixated pixel), or, for a single
(H, W) map, a (K, 2) array of fixation pixel coordinates (u, v) with the pixel
(0, 0) centre at (0, 0), rounded to the nearest pixel; points outside the map
are ignored.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: MATLAB's ``eps`` (2**-52), the regulariser of the MIT benchmark's KLdiv.m.
MATLAB_EPS = float(np.finfo(np.float64).eps)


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
    """Each map divided by its sum; a map whose sum is not positive is left as it is."""
    s = a.sum(axis=(1, 2), keepdims=True)
    return a / np.where(s > 0, s, 1.0)


def _constant(a: np.ndarray) -> np.ndarray:
    """(B,) True where a map is constant (max == min exactly)."""
    return np.ptp(a, axis=(1, 2)) == 0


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


def kl_divergence(gt: Any, pred: Any, eps: float = MATLAB_EPS) -> float | np.ndarray:
    """KL divergence of ``pred`` from ``gt`` in nats (lower is better), MIT ``KLdiv.m``.

    Both maps are divided by their sums (an all-zero map stays zero), then
    ``KL = sum_x gt(x) * log(eps + gt(x) / (pred(x) + eps))`` (natural log).
    ``eps`` defaults to MATLAB's ``eps`` = ``np.finfo(float).eps`` = 2.22e-16,
    the value the MIT code uses; it keeps the result finite where ``pred`` is 0
    and ``gt`` is not (each such pixel then costs ``gt(x) * log(gt(x) / eps)``,
    i.e. ``gt(x) * (log gt(x) + 36.04)``, as ``log(1 / eps) = 52 log 2``).

    Because of eps, equal maps do not give exactly 0 but about
    ``-(n_+ - 1) * eps``, where ``n_+`` is the number of pixels with
    ``gt > 0`` (e.g. -2.7e-11 for a 300x400 map positive everywhere).
    """
    g, single = _batch(gt)
    p, _ = _batch(pred)
    g, p = _normalise_sum(g), _normalise_sum(p)
    kl = np.sum(g * np.log(eps + g / (p + eps)), axis=(1, 2))
    return _out(kl, single)


def cc(gt: Any, pred: Any) -> float | np.ndarray:
    """Pearson linear correlation coefficient between the pixels of two maps (MIT ``CC.m``).

    ``CC = cov(gt, pred) / (std(gt) * std(pred))`` in [-1, 1]. NaN when either
    map is constant (max == min; the test is exact, so a constant map whose
    mean is not representable still counts as constant).
    """
    g, single = _batch(gt)
    p, _ = _batch(pred)
    bad = _constant(g) | _constant(p)
    g = g - g.mean(axis=(1, 2), keepdims=True)
    p = p - p.mean(axis=(1, 2), keepdims=True)
    num = np.sum(g * p, axis=(1, 2))
    den = np.sqrt(np.sum(g * g, axis=(1, 2)) * np.sum(p * p, axis=(1, 2)))
    ok = ~bad & (den > 0)
    r = np.full(num.shape, np.nan)
    r[ok] = num[ok] / den[ok]
    return _out(r, single)


def nss(fixations: Any, pred: Any) -> float | np.ndarray:
    """Normalised scanpath saliency: mean of the standardised ``pred`` at fixations.

    ``pred`` is standardised per map to zero mean and unit *population*
    (ddof = 0) standard deviation, as pysaliency does; NSS is its mean over
    the fixated pixels. The MIT ``NSS.m`` divides by MATLAB's ``std``
    (ddof = 1) instead, which gives ``sqrt(1 - 1/n_pixels)`` times this value
    (smaller by a relative 1 - sqrt(1 - 1/n) ~ 1/(2n): 4.2e-6 at 300x400).
    NaN for a constant map (max == min; exact, whatever rounding does to the
    float std) or no fixations.
    """
    p, single = _batch(pred)
    mask = _fixation_mask(fixations, p.shape)
    n = mask.sum(axis=(1, 2))
    ok = (n > 0) & ~_constant(p)
    r = np.full(p.shape[0], np.nan)
    if np.any(ok):
        q = p[ok]
        z = (q - q.mean(axis=(1, 2), keepdims=True)) / q.std(axis=(1, 2), keepdims=True)
        r[ok] = np.sum(np.where(mask[ok], z, 0.0), axis=(1, 2)) / n[ok]
    return _out(r, single)


def _normalise_range(a: np.ndarray) -> np.ndarray:
    """MIT similarity.m: ``(m - min) / (max - min)`` then ``/ sum``; zero maps stay zero,
    other constant maps become NaN (0 / 0 in the MATLAB code).
    """
    out = np.array(a, dtype=np.float64, copy=True)
    for b in range(out.shape[0]):
        m = out[b]
        if not np.any(m != 0):
            continue
        lo, hi = m.min(), m.max()
        if not hi > lo:
            m[...] = np.nan
            continue
        m -= lo
        m /= hi - lo
        m /= m.sum()
    return out


def sim(gt: Any, pred: Any, normalise: str = "range") -> float | np.ndarray:
    """Similarity (histogram intersection) ``sum_x min(gt'(x), pred'(x))`` of normalised maps.

    ``normalise="range"`` (default) is the MIT benchmark's ``similarity.m``:
    each map is first min-max normalised, ``(m - min) / (max - min)``, then
    divided by its sum, so adding a constant to a map does not change SIM. An
    all-zero map stays zero (SIM 0); any other constant map gives NaN (as the
    MIT code's 0 / 0 does).

    ``normalise="sum"`` is pysaliency's SIM for non-negative maps: each map only
    divided by its sum (here an all-zero map stays zero, where pysaliency
    would make it uniform).

    In both cases 1 for maps equal after normalisation, 0 for disjoint ones.
    """
    if normalise not in ("range", "sum"):
        raise ValueError(f"normalise must be 'range' or 'sum', got {normalise!r}")
    g, single = _batch(gt)
    p, _ = _batch(pred)
    norm = _normalise_range if normalise == "range" else _normalise_sum
    s = np.sum(np.minimum(norm(g), norm(p)), axis=(1, 2))
    return _out(s, single)


def auc_judd_curve(fixations: Any, pred: Any) -> tuple[np.ndarray, np.ndarray]:
    """The ROC points (FPR, TPR) behind :func:`auc_judd` for one (H, W) map.

    Thresholds are the distinct saliency values at the fixated pixels, in
    descending order; at a threshold ``th`` the true-positive rate is
    (#fixated pixels with s >= th) / N_fix and the false-positive rate is
    (#non-fixated pixels with s >= th) / N_nonfix, so both lie in [0, 1]. The
    points are preceded by (0, 0) and followed by (1, 1). Empty arrays when
    there are no fixations, every pixel is fixated, or ``pred`` is not finite.
    """
    p, single = _batch(pred)
    if not single and p.shape[0] != 1:
        raise ValueError("auc_judd_curve takes a single (H, W) map")
    mask = _fixation_mask(fixations, p.shape)
    return _judd_curve(p[0].reshape(-1), mask[0].reshape(-1))


def _judd_curve(s: np.ndarray, fix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s_fix = np.sort(s[fix])
    s_non = np.sort(s[~fix])
    if s_fix.size == 0 or s_non.size == 0 or not np.all(np.isfinite(s)):
        return np.zeros(0), np.zeros(0)
    th = np.unique(s_fix)[::-1]  # distinct fixated values, descending
    tp = s_fix.size - np.searchsorted(s_fix, th, side="left")  # fixated pixels >= th
    fp = s_non.size - np.searchsorted(s_non, th, side="left")  # non-fixated pixels >= th
    tpr = np.concatenate([[0.0], tp / s_fix.size, [1.0]])
    fpr = np.concatenate([[0.0], fp / s_non.size, [1.0]])
    return fpr, tpr


def auc_judd(fixations: Any, pred: Any) -> float | np.ndarray:
    """AUC-Judd: area under the ROC of ``pred`` as a classifier of fixated pixels.

    The MIT benchmark's ``AUC_Judd.m`` definition, with ties counted
    deterministically: the ROC points are those of :func:`auc_judd_curve`
    (one per distinct saliency value at the fixated pixels; all pixels tied at
    a threshold count as above it, fixated and non-fixated alike), integrated
    with the trapezoid rule. A constant map gives 0.5.

    Relation to the MIT code: when the saliency values at the fixated pixels
    are distinct this is exactly its formula without jitter
    (``fp = (#pixels >= th - i) / (#pixels - N)``). With fixated pixels tied,
    that formula assumes only i of them lie at or above the i-th threshold
    and can give false-positive rates above 1; the MIT code avoids ties by
    adding uniform noise in [0, 1e-7) to the map (``jitter``, on by default,
    which also reorders any values closer than 1e-7). That jittered score is
    random and is *not* on average the value here: e.g. for a constant map
    with N fixations its mean is 0.5 + 1 / (2 (N + 1)), here 0.5.

    Like the MIT definition it joins only the thresholds at fixated values, so
    it is >= the full tie-aware ROC area, the Mann-Whitney statistic
    P(s_fix > s_non) + P(s_fix = s_non) / 2, with equality when every distinct
    saliency value of the map occurs at some fixated pixel.

    NaN with no fixations, all pixels fixated, or a non-finite ``pred``.
    """
    p, single = _batch(pred)
    mask = _fixation_mask(fixations, p.shape)
    r = np.full(p.shape[0], np.nan)
    for b in range(p.shape[0]):
        fpr, tpr = _judd_curve(p[b].reshape(-1), mask[b].reshape(-1))
        if fpr.size:
            r[b] = np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) * 0.5)
    return _out(r, single)
