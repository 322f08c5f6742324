"""SSIM with a Gaussian window, per sample, differentiable (fp32, data range 1 by default).

Follows the usual definition (Wang et al. 2004) as pytorch-msssim computes it: a separable
Gaussian window applied without padding, K1 = 0.01, K2 = 0.03, the SSIM map averaged over
space and then channels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

K1, K2 = 0.01, 0.03


def gaussian_window(size: int = 5, sigma: float = 1.5) -> Tensor:
    """``(size,)`` normalised 1-D Gaussian."""
    coords = torch.arange(size, dtype=torch.float32) - (size - 1) / 2
    weights = torch.exp(-(coords**2) / (2 * sigma**2))
    return weights / weights.sum()


def _blur(x: Tensor, window: Tensor) -> Tensor:
    """Separable valid-mode filtering of ``(B, C, H, W)`` with ``window: (K,)``."""
    channels = x.shape[1]
    k = window.numel()
    horizontal = window.to(x).reshape(1, 1, 1, k).expand(channels, 1, 1, k)
    vertical = window.to(x).reshape(1, 1, k, 1).expand(channels, 1, k, 1)
    return F.conv2d(F.conv2d(x, horizontal, groups=channels), vertical, groups=channels)


def ssim(
    x: Tensor, y: Tensor, window_size: int = 5, sigma: float = 1.5, data_range: float = 1.0
) -> Tensor:
    """``x, y: (B, C, H, W)`` -> SSIM ``(B,)``."""
    window = gaussian_window(window_size, sigma)
    c1, c2 = (K1 * data_range) ** 2, (K2 * data_range) ** 2
    channels = x.shape[1]
    # All five local statistics in one filtering pass: [x, y, x^2, y^2, xy] as channels.
    blurred = _blur(torch.cat([x, y, x * x, y * y, x * y], dim=1), window)
    mu_x, mu_y, xx, yy, xy = blurred.split(channels, dim=1)
    return _ssim_map(mu_x, mu_y, xx, yy, xy, c1, c2).mean(dim=(2, 3)).mean(dim=1)


def _ssim_map(
    mu_x: Tensor, mu_y: Tensor, xx: Tensor, yy: Tensor, xy: Tensor, c1: float, c2: float
) -> Tensor:
    """The SSIM map from the local means and second moments (any matching shapes)."""
    sigma_x = xx - mu_x**2
    sigma_y = yy - mu_y**2
    sigma_xy = xy - mu_x * mu_y
    luminance = (2 * mu_x * mu_y + c1) / (mu_x**2 + mu_y**2 + c1)
    structure = (2 * sigma_xy + c2) / (sigma_x + sigma_y + c2)
    return luminance * structure


def ssim_candidates(
    candidates: Tensor, y: Tensor, window_size: int = 5, sigma: float = 1.5, data_range: float = 1.0
) -> Tensor:
    """:func:`ssim` of every ``candidates: (B, M, C, H, W)`` against its ``y: (B, C, H, W)``,
    ``(B, M)``; the statistics of ``y`` are filtered once, not once per candidate."""
    window = gaussian_window(window_size, sigma)
    c1, c2 = (K1 * data_range) ** 2, (K2 * data_range) ** 2
    batch, count, channels = candidates.shape[:3]
    mu_y, yy = _blur(torch.cat([y, y * y], dim=1), window).split(channels, dim=1)
    x = candidates.flatten(0, 1)
    y_each = y[:, None].expand_as(candidates).flatten(0, 1)
    mu_x, xx, xy = _blur(torch.cat([x, x * x, x * y_each], dim=1), window).split(channels, dim=1)
    mu_x, xx, xy = (v.unflatten(0, (batch, count)) for v in (mu_x, xx, xy))
    values = _ssim_map(mu_x, mu_y[:, None], xx, yy[:, None], xy, c1, c2)
    return values.mean(dim=(3, 4)).mean(dim=2)


def dssim(x: Tensor, y: Tensor, **kwargs: float) -> Tensor:
    """Structural dissimilarity ``(1 - SSIM) / 2``, ``(B,)``."""
    return (1 - ssim(x, y, **kwargs)) / 2  # type: ignore[arg-type]
