"""Photometric augmentation of training images for the attention network (maps stay aligned)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F


@dataclass
class AugmentConfig:
    """Photometric augmentation ranges (maps stay aligned: nothing moves).

    Each transform is applied to an image with probability ``p``:
    brightness factor in [1 - b, 1 + b]; contrast factor in [1 - c, 1 + c] about the
    image's mean grey; saturation factor in [1 - s, 1 + s] about the pixel's grey; hue
    rotation in [-hue, hue] turns (of 360 deg) in the YIQ chroma plane; Gaussian noise of
    std in [0, noise_std] (in [0, 1] intensity units); Gaussian blur of sigma in
    ``blur_sigma`` px; random erasing of a rectangle of area fraction ``erase_area`` and
    aspect ratio ``erase_ratio`` filled with uniform noise.
    """

    p: float = 0.5
    brightness: float = 0.3
    contrast: float = 0.3
    saturation: float = 0.3
    hue: float = 0.05
    noise_std: float = 0.04
    blur_sigma: tuple[float, float] = (0.3, 1.5)
    erase_area: tuple[float, float] = (0.02, 0.15)
    erase_ratio: tuple[float, float] = (0.3, 3.3)


_GREY = (0.299, 0.587, 0.114)
_RGB2YIQ = torch.tensor([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])


def _grey(x: torch.Tensor) -> torch.Tensor:
    w = torch.tensor(_GREY, dtype=x.dtype, device=x.device).view(1, 3, 1, 1)
    return (x * w).sum(dim=1, keepdim=True)


def _uniform(n: int, lo: float, hi: float, g: torch.Generator) -> torch.Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=g)


def _hue_rotate(x: torch.Tensor, angle: torch.Tensor) -> torch.Tensor:
    """Rotate the (I, Q) chroma of (B, 3, H, W) RGB by ``angle`` (B,) radians (YIQ approximation of a hue shift)."""
    m = _RGB2YIQ.to(x)
    minv = torch.linalg.inv(m)
    c, s = torch.cos(angle).to(x), torch.sin(angle).to(x)
    rot = torch.zeros(len(angle), 3, 3, dtype=x.dtype, device=x.device)
    rot[:, 0, 0] = 1
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = c, -s, s, c
    t = minv @ rot @ m  # (B, 3, 3) in RGB
    return torch.einsum("bij,bjhw->bihw", t, x)


def _gaussian_blur(x: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """Separable Gaussian blur of (B, C, H, W) with a per-image ``sigma`` (B,) px, reflect padding."""
    b, c, h, w = x.shape
    radius = max(int(math.ceil(3.0 * float(sigma.max()))), 1)
    k = torch.arange(-radius, radius + 1, dtype=x.dtype, device=x.device)
    ker = torch.exp(-0.5 * (k[None, :] / sigma.to(x)[:, None]) ** 2)
    ker = ker / ker.sum(dim=1, keepdim=True)  # (B, K)
    ker = ker.repeat_interleave(c, dim=0)  # (B*C, K)
    y = x.reshape(1, b * c, h, w)
    y = F.conv2d(F.pad(y, (radius, radius, 0, 0), mode="reflect"), ker.view(b * c, 1, 1, -1), groups=b * c)
    y = F.conv2d(F.pad(y, (0, 0, radius, radius), mode="reflect"), ker.view(b * c, 1, -1, 1), groups=b * c)
    return y.reshape(b, c, h, w)


def augment_batch(x: torch.Tensor, cfg: AugmentConfig, generator: torch.Generator) -> torch.Tensor:
    """Randomly augmented copy of (B, 3, H, W) RGB images in [0, 1] (photometric only), in [0, 1].

    Every random draw comes from ``generator`` (a CPU generator); per-pixel noise for images on
    another device is drawn there, from a generator seeded by ``generator``.
    """
    b = x.shape[0]
    g = generator
    x = x.clone()
    if x.device.type == "cpu":
        pg = g
    else:
        pg = torch.Generator(device=x.device).manual_seed(int(torch.randint(0, 2**62, (1,), generator=g)))

    def pick() -> torch.Tensor:
        return torch.rand(b, generator=g) < cfg.p

    def factor(sel: torch.Tensor, r: float) -> torch.Tensor:
        # Unselected images get factor 1: whole-batch arithmetic is cheaper than indexing.
        f = _uniform(b, 1 - r, 1 + r, g)
        return torch.where(sel, f, torch.ones_like(f)).to(x).view(-1, 1, 1, 1)

    if (sel := pick()).any():
        x.mul_(factor(sel, cfg.brightness)).clamp_(0, 1)
    if (sel := pick()).any():
        m = _grey(x).mean(dim=(2, 3), keepdim=True)
        x.sub_(m).mul_(factor(sel, cfg.contrast)).add_(m).clamp_(0, 1)
    if (sel := pick()).any():
        gr = _grey(x)
        x.sub_(gr).mul_(factor(sel, cfg.saturation)).add_(gr).clamp_(0, 1)
    if (i := torch.nonzero(pick()).flatten()).numel():
        x[i] = _hue_rotate(x[i], _uniform(len(i), -cfg.hue, cfg.hue, g) * 2 * math.pi).clamp_(0, 1)
    if (i := torch.nonzero(pick()).flatten()).numel():
        std = _uniform(len(i), 0.0, cfg.noise_std, g).to(x).view(-1, 1, 1, 1)
        noise = torch.randn((len(i), *x.shape[1:]), generator=pg, device=x.device, dtype=x.dtype)
        x[i] = (x[i] + std * noise).clamp_(0, 1)
    if (i := torch.nonzero(pick()).flatten()).numel():
        x[i] = _gaussian_blur(x[i], _uniform(len(i), *cfg.blur_sigma, g)).clamp_(0, 1)
    if (i := torch.nonzero(pick()).flatten()).numel():
        h, w = x.shape[-2:]
        area = _uniform(len(i), *cfg.erase_area, g) * h * w
        log_r = _uniform(len(i), math.log(cfg.erase_ratio[0]), math.log(cfg.erase_ratio[1]), g)
        eh = (area * log_r.exp()).sqrt().round().clamp(1, h).long().tolist()
        ew = (area / log_r.exp()).sqrt().round().clamp(1, w).long().tolist()
        for n, k in enumerate(i.tolist()):
            y0 = int(torch.randint(0, h - eh[n] + 1, (1,), generator=g))
            x0 = int(torch.randint(0, w - ew[n] + 1, (1,), generator=g))
            x[k, :, y0:y0 + eh[n], x0:x0 + ew[n]] = torch.rand(3, eh[n], ew[n], generator=pg, device=x.device,
                                                                dtype=x.dtype)
    return x
