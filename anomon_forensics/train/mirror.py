"""Mirrored training samples: the same road bending the other way.

A frame flipped left to right, with its command negated, is what the vehicle would have seen
and done in the mirror image of its road, so every bend of the training drives is learnt
turning both ways. It assumes a camera on the vehicle's centre line and a recorded zero that
steers straight ahead.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor


def mirrored(
    images: Tensor, steering: npt.NDArray[np.float64], generator: torch.Generator
) -> tuple[Tensor, npt.NDArray[np.float64]]:
    """A random half of the samples mirrored: ``images (B, ..., W)`` flipped along their last
    axis and ``steering (B, ...)`` (recorded units) negated, each sample whole (a SFAM
    sequence's frames and commands all together)."""
    flip = torch.rand(images.shape[0], generator=generator) < 0.5
    shape = (-1,) + (1,) * (images.dim() - 1)
    flipped = torch.where(flip.to(images.device).view(shape), images.flip(-1), images)
    turn = flip.numpy().reshape((-1,) + (1,) * (steering.ndim - 1))
    return flipped, np.where(turn, -steering, steering)


def mirrored_range(steering: npt.NDArray[np.float64], mirror: bool) -> npt.NDArray[np.float64]:
    """The commands a training run's steering range must hold: ``steering (F,)``, and with
    ``mirror`` their negatives too."""
    return np.concatenate([steering, -steering]) if mirror else steering
