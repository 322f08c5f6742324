"""SSIM with a Gaussian window, per sample, differentiable (fp32, data range 1 by default).

Follows the usual definition (Wang et al. 2004) as pytorch-msssim computes it: a separable
Gaussian window applied without padding, K1 = 0.01, K2 = 0.03, the SSIM map averaged over
space and then channels.
"""

from __future__ import annotations

import torch
from torch import Tensor

K1, K2 = 0.01, 0.03


def gaussian_window(size: int = 5, sigma: float = 1.5) -> Tensor:
    """``(size,)`` normalised 1-D Gaussian."""
    coords = torch.arange(size, dtype=torch.float32) - (size - 1) / 2
    weights = torch.exp(-(coords**2) / (2 * sigma**2))
    return weights / weights.sum()


def _band(size: int, window: Tensor) -> Tensor:
    """``(size, size - K + 1)``: valid-mode filtering along an axis of ``size`` samples with
    ``window: (K,)``, as a matrix (column ``j`` holds the window at rows ``j .. j + K - 1``)."""
    k = window.numel()
    columns = torch.arange(size - k + 1, device=window.device)
    band = window.new_zeros(size, size - k + 1)
    for tap in range(k):
        band[columns + tap, columns] = window[tap]
    return band


def _blur(x: Tensor, window: Tensor) -> Tensor:
    """Separable valid-mode filtering of ``(B, C, H, W)`` with ``window: (K,)``.

    Two matrix products with banded matrices, the same sums as depthwise convolutions but
    faster on a CPU (see the DSSIM part of ``bench/sfam.py``)."""
    window = window.to(x)
    rows = _band(x.shape[-2], window)  # (H, H - K + 1)
    columns = _band(x.shape[-1], window)  # (W, W - K + 1)
    return rows.T @ (x @ columns)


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
    ``(B, M)``; the statistics of ``y`` are filtered once, not once per candidate. For
    scoring only: the arithmetic runs in place, so it is not differentiable."""
    window = gaussian_window(window_size, sigma)
    c1, c2 = (K1 * data_range) ** 2, (K2 * data_range) ** 2
    batch, count, channels, h, w = candidates.shape
    mu_y, yy = _blur(torch.cat([y, y * y], dim=1), window).split(channels, dim=1)
    mu_y, yy = mu_y[:, None], yy[:, None]  # (B, 1, C, h', w')
    stats = candidates.new_empty(batch, 3, count, channels, h, w)  # [x, x^2, xy], no cat copy
    stats[:, 0] = candidates
    torch.mul(candidates, candidates, out=stats[:, 1])
    torch.mul(candidates, y[:, None], out=stats[:, 2])
    blurred = _blur(stats.view(-1, channels, h, w), window)
    mu_x, xx, xy = blurred.view(batch, 3, count, *blurred.shape[1:]).unbind(1)
    # _ssim_map, reusing the buffers: (2 mu_x mu_y + c1)(2 sigma_xy + c2) /
    # ((mu_x^2 + mu_y^2 + c1)(sigma_x + sigma_y + c2)).
    mu_xy, mu_xx = mu_x * mu_y, mu_x * mu_x
    structure_num = xy.sub_(mu_xy).mul_(2).add_(c2)
    structure_den = xx.sub_(mu_xx).add_(yy - mu_y * mu_y + c2)
    luminance_num = mu_xy.mul_(2).add_(c1)
    luminance_den = mu_xx.add_(mu_y * mu_y + c1)
    values = luminance_num.mul_(structure_num).div_(luminance_den.mul_(structure_den))
    return values.mean(dim=(3, 4)).mean(dim=2)


def dssim(x: Tensor, y: Tensor, **kwargs: float) -> Tensor:
    """Structural dissimilarity ``(1 - SSIM) / 2``, ``(B,)``."""
    return (1 - ssim(x, y, **kwargs)) / 2  # type: ignore[arg-type]
