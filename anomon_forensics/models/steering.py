"""The steering range a monitor was trained on, and its grid of candidate commands."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor


@dataclass(frozen=True)
class SteeringScale:
    """Maps recorded commands in ``[low, high]`` to the networks' [-1, 1] and back."""

    low: float
    high: float

    @classmethod
    def fit(cls, steering: npt.NDArray[np.float64]) -> SteeringScale:
        """The range of the training commands (widened when they are all equal)."""
        low, high = float(np.min(steering)), float(np.max(steering))
        if high - low < 1e-6:
            low, high = low - 0.5, high + 0.5
        return cls(low, high)

    @property
    def span(self) -> float:
        return self.high - self.low

    def normalise(self, u: Tensor) -> Tensor:
        return 2 * (u - self.low) / self.span - 1

    def grid(self, size: int) -> tuple[Tensor, npt.NDArray[np.float64]]:
        """``size`` equally spaced candidates: normalised ``(N,)`` tensor and recorded units."""
        normalised = torch.linspace(-1.0, 1.0, size)
        recorded = self.low + (normalised.double().numpy() + 1) / 2 * self.span
        return normalised, recorded
