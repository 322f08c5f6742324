"""Frames as the networks take them."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor


def images_to_tensor(images: npt.NDArray[np.uint8], device: torch.device | str = "cpu") -> Tensor:
    """``(..., H, W, 3)`` uint8 RGB -> ``(..., 3, H, W)`` float32 in [0, 1]."""
    tensor = torch.from_numpy(np.ascontiguousarray(images)).to(device)
    return tensor.movedim(-1, -3).float().div_(255.0)


def image_detail(images: npt.NDArray[np.uint8]) -> npt.NDArray[np.float64]:
    """``(B, H, W, 3)`` uint8 RGB -> ``(B,)`` the mean absolute difference of neighbouring
    grey levels, across and down: how much fine structure a frame has. Pixel noise raises it
    far above a rendered or real road scene."""
    grey = images.astype(np.float32).mean(axis=-1)  # (B, H, W)
    across = np.abs(np.diff(grey, axis=2)).mean(axis=(1, 2))
    down = np.abs(np.diff(grey, axis=1)).mean(axis=(1, 2))
    return ((across + down) / 2.0).astype(np.float64)
