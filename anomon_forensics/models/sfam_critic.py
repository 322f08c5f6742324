"""SFAM's stage-2 discriminator: spectrally normalised, K + 1 outputs (paper III-B).

Nine convolutions alternating 3x3 stride 1 and 4x4 stride 2, LeakyReLU(0.1), global average
pooling and a spectrally normalised linear layer to ``classes + 1`` logits: one per steering
class of the command that produced the frame, and one for "generated".
"""

from __future__ import annotations

from torch import Tensor, nn
from torch.nn.utils.parametrizations import spectral_norm


class FrameCritic(nn.Module):
    """``frames: (B, 3, H, W)`` in [0, 1] -> logits ``(B, classes + 1)``; the last is fake."""

    def __init__(self, classes: int = 15, base: int = 16) -> None:
        super().__init__()
        self.classes = classes
        widths = [
            base,
            2 * base,
            2 * base,
            4 * base,
            4 * base,
            8 * base,
            8 * base,
            16 * base,
            16 * base,
        ]
        layers: list[nn.Module] = []
        previous = 3
        for index, width in enumerate(widths):
            if index % 2 == 0:
                conv = nn.Conv2d(previous, width, 3, stride=1, padding=1)
            else:
                conv = nn.Conv2d(previous, width, 4, stride=2, padding=1)
            layers += [spectral_norm(conv), nn.LeakyReLU(0.1)]
            previous = width
        self.features = nn.Sequential(*layers)
        self.head = spectral_norm(nn.Linear(previous, classes + 1))

    def forward(self, frames: Tensor) -> Tensor:
        pooled: Tensor = self.features(frames).mean(dim=(2, 3))
        logits: Tensor = self.head(pooled)
        return logits
