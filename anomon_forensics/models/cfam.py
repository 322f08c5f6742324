"""CFAM: the image-conditioned energy-based GAN of the paper's section III-A.

The discriminator maps a steering command ``u`` and an image ``x`` to a steering estimate
``out(u, x)``; its energy is ``D(u, x) = (u - out(u, x))^2`` (EBGAN's autoencoder-style
energy). The generator maps noise ``z ~ U(0, 1)`` and the image to a steering command; it only
exists to produce contrastive samples during training. Commands are normalised to [-1, 1].
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from .config import ChannelsConfig


@dataclass(frozen=True)
class CfamConfig(ChannelsConfig):
    """Network sizes. The default is the paper's; :meth:`small` is for tests."""

    image_size: int = 128
    channels: tuple[int, ...] = (8, 16, 32, 64, 128, 256)
    hidden: int = 256
    noise_dim: int = 16
    leak: float = 0.2
    #: Margin m of the hinge in L_D, in normalised-command energy units.
    margin: float = 0.5

    @property
    def feature_size(self) -> int:
        """Length of the flattened image feature (256 x 2 x 2 = 1024 for the paper)."""
        side = self.image_size >> len(self.channels)
        return self.channels[-1] * side * side

    @classmethod
    def small(cls) -> CfamConfig:
        return cls(image_size=32, channels=(4, 8, 16), hidden=32, noise_dim=4)

    @classmethod
    def preset(cls, name: str) -> CfamConfig:
        presets = {"paper": cls(), "small": cls.small()}
        if name not in presets:
            raise ValueError(f"unknown CFAM preset {name!r}; choose one of {', '.join(presets)}")
        return presets[name]


class ImageTower(nn.Module):
    """Six (by default) 4x4 stride-2 convolutions, batch norm before each.

    ``x: (B, 3, S, S)`` in [0, 1] -> ``feature: (B, C * (S / 2^L)^2)``. LeakyReLU after every
    convolution but the last, which ends in Tanh.
    """

    def __init__(self, config: CfamConfig) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        previous = 3
        for index, width in enumerate(config.channels):
            last = index == len(config.channels) - 1
            layers += [
                nn.BatchNorm2d(previous),
                nn.Conv2d(previous, width, kernel_size=4, stride=2, padding=1),
                nn.Tanh() if last else nn.LeakyReLU(config.leak),
            ]
            previous = width
        self.layers = nn.Sequential(*layers)

    def forward(self, x: Tensor) -> Tensor:
        features: Tensor = self.layers(x)
        return features.flatten(1)


class Discriminator(nn.Module):
    """``out(u, x) = w_o . act(W_h (feature(x) + act(W_u u)) + b_h) + b_o``.

    The command branch ``act(W_u u)`` does not depend on the image, and ``W_h`` is linear, which
    is what makes the batched energy curves of :mod:`anomon_forensics.scoring.energy` exact.
    """

    def __init__(self, config: CfamConfig) -> None:
        super().__init__()
        self.config = config
        self.tower = ImageTower(config)
        self.command = nn.Linear(1, config.feature_size)
        self.hidden = nn.Linear(config.feature_size, config.hidden)
        self.output = nn.Linear(config.hidden, 1)
        self.act = nn.LeakyReLU(config.leak)

    def command_branch(self, u: Tensor) -> Tensor:
        """``u: (N,)`` -> ``(N, feature_size)``."""
        branch: Tensor = self.act(self.command(u.reshape(-1, 1)))
        return branch

    def head(self, summed: Tensor) -> Tensor:
        """``(..., feature_size)`` -> steering estimate ``(...)``."""
        out: Tensor = self.output(self.act(self.hidden(summed)))
        return out.squeeze(-1)

    def estimate(self, u: Tensor, x: Tensor) -> Tensor:
        """``u: (B,)`` or ``(K, B)``, ``x: (B, 3, S, S)`` -> ``out`` shaped as ``u``; the
        image tower runs once for all ``K`` commands of an image."""
        features: Tensor = self.tower(x)  # (B, F)
        return self.head(features + self.command_branch(u).reshape(*u.shape, -1))

    def forward(self, u: Tensor, x: Tensor) -> Tensor:
        """Energy ``D(u, x) = (u - out(u, x))^2``: ``u: (B,)`` -> ``(B,)``, or for ``K``
        commands per image ``u: (K, B)`` -> ``(K, B)``."""
        return (u - self.estimate(u, x)) ** 2


class Generator(nn.Module):
    """``z: (B, noise_dim)``, ``x: (B, 3, S, S)`` -> a steering command ``(B,)`` in [-1, 1]."""

    def __init__(self, config: CfamConfig) -> None:
        super().__init__()
        self.config = config
        self.tower = ImageTower(config)
        self.noise = nn.Linear(config.noise_dim, config.feature_size)
        self.hidden = nn.Linear(config.feature_size, config.hidden)
        self.output = nn.Linear(config.hidden, 1)
        self.act = nn.LeakyReLU(config.leak)

    def forward(self, z: Tensor, x: Tensor) -> Tensor:
        summed = self.tower(x) + self.act(self.noise(z))
        return torch.tanh(self.output(self.act(self.hidden(summed)))).squeeze(-1)

    def sample_noise(self, batch: int, generator: torch.Generator | None = None) -> Tensor:
        device = self.output.weight.device
        return torch.rand(batch, self.config.noise_dim, generator=generator).to(device)
