"""SFAM: the action-conditioned PredNet video predictor of the paper's section III-B.

Four layers with A/R channels 3, 32, 48, 64 (the ``paper`` preset). Per time step the
top-down pass runs first: each ConvLSTM ``R_l`` (hard-sigmoid gates, no peepholes) updates from
``[E_l(t-1), up(R_{l+1}(t)), R_l(t-1)]``, where the top layer takes the steering command tiled
to its size instead of ``up(R_{l+1})``. Then the bottom-up pass: ``Ahat_l = ReLU(conv R_l)``
(clamped to [0, 1] at layer 0, SatLU), ``E_l = [ReLU(Ahat - A), ReLU(A - Ahat)]`` and
``A_{l+1} = maxpool(ReLU(conv E_l))``. States start at zero.

Given frames ``x_{t-3..t}`` and commands ``u_{t-3..t+1}`` (the first is unused by a zero
state), four full steps read the frames and a fifth, top-down-only step with ``u_{t+1}``
yields the prediction of ``x_{t+1}``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from .config import ChannelsConfig


@dataclass(frozen=True)
class SfamConfig(ChannelsConfig):
    height: int = 120
    width: int = 160
    channels: tuple[int, ...] = (3, 32, 48, 64)
    history: int = 4

    @property
    def layers(self) -> int:
        return len(self.channels)

    def size_at(self, layer: int) -> tuple[int, int]:
        return self.height >> layer, self.width >> layer

    @classmethod
    def preset(cls, name: str) -> SfamConfig:
        presets = {
            "paper": cls(),
            "fast": cls(height=48, width=64, channels=(3, 16, 24, 32)),
            "small": cls(height=16, width=24, channels=(3, 4, 6, 8)),
        }
        if name not in presets:
            raise ValueError(f"unknown SFAM preset {name!r}; choose one of {', '.join(presets)}")
        return presets[name]


def hard_sigmoid(x: Tensor) -> Tensor:
    """Keras' hard sigmoid, ``clamp(0.2 x + 0.5, 0, 1)``."""
    return torch.clamp(0.2 * x + 0.5, 0.0, 1.0)


def max_pool2x2(x: Tensor) -> Tensor:
    """``F.max_pool2d(x, 2)`` for even sizes, the same values, as the maximum of strided
    views: on a CPU faster than the pooling kernel (``bench/sfam.py`` times both)."""
    rows = torch.maximum(x[..., 0::2, :], x[..., 1::2, :])
    return torch.maximum(rows[..., 0::2], rows[..., 1::2])


@dataclass
class PredNetState:
    """Per layer: ``r``, ``c`` ``(B, R_l, h_l, w_l)`` and ``e`` ``(B, 2 A_l, h_l, w_l)``."""

    r: list[Tensor]
    c: list[Tensor]
    e: list[Tensor]


class PredNet(nn.Module):
    def __init__(self, config: SfamConfig) -> None:
        super().__init__()
        self.config = config
        ch = config.channels
        count = config.layers
        for layer in range(count):
            if (config.height >> layer) << layer != config.height or (
                config.width >> layer
            ) << layer != config.width:
                raise ValueError(f"{config.width}x{config.height} does not halve {count - 1} times")
        # Input channels of each ConvLSTM: [E_l, up(R_{l+1}) or the tiled command, R_l].
        self.td_channels = [ch[i + 1] if i + 1 < count else 1 for i in range(count)]
        self.lstm = nn.ModuleList(
            nn.Conv2d(2 * ch[i] + self.td_channels[i] + ch[i], 4 * ch[i], 3, padding=1)
            for i in range(count)
        )
        self.ahat = nn.ModuleList(nn.Conv2d(ch[i], ch[i], 3, padding=1) for i in range(count))
        self.target = nn.ModuleList(
            nn.Conv2d(2 * ch[i - 1], ch[i], 3, padding=1) for i in range(1, count)
        )

    def scale_command_weights(self, gain: float) -> None:
        """Multiply the top ConvLSTM's weights on the tiled command by ``gain``.

        The command is one of ``3 R_3 + 1`` input channels of that convolution, and its effect
        on the frame passes through every layer below: at PyTorch's fan-in-scaled start it is
        too small for the gradient to find for the first epochs of training."""
        top = self.config.layers - 1
        command = 2 * self.config.channels[top]  # inputs: [E_3 (2 R_3), tiled u (1), R_3]
        convolution = self.lstm[top]
        assert isinstance(convolution, nn.Conv2d)
        weight = convolution.weight
        with torch.no_grad():
            weight[:, command] *= gain

    def initial_state(self, batch: int, like: Tensor) -> PredNetState:
        shapes = [(batch, c, *self.config.size_at(i)) for i, c in enumerate(self.config.channels)]
        zeros = [like.new_zeros(s) for s in shapes]
        errors = [like.new_zeros((s[0], 2 * s[1], s[2], s[3])) for s in shapes]
        return PredNetState(r=zeros, c=[z.clone() for z in zeros], e=errors)

    def lstm_update(self, layer: int, gates: Tensor, c: Tensor) -> tuple[Tensor, Tensor]:
        """ConvLSTM update from the gate pre-activations ``(..., 4 R_l, h, w)``."""
        i, f, o, g = gates.chunk(4, dim=-3)
        c_new = hard_sigmoid(f) * c + hard_sigmoid(i) * torch.tanh(g)
        return hard_sigmoid(o) * torch.tanh(c_new), c_new

    def top_down(self, state: PredNetState, u: Tensor) -> tuple[list[Tensor], list[Tensor]]:
        """New ``R_l`` and cells for every layer, top first, under command ``u: (B,)``."""
        count = self.config.layers
        r_new: list[Tensor] = [torch.empty(0)] * count
        c_new: list[Tensor] = [torch.empty(0)] * count
        for layer in reversed(range(count)):
            if layer == count - 1:
                h, w = self.config.size_at(layer)
                down = u.reshape(-1, 1, 1, 1).expand(-1, 1, h, w).to(state.e[layer])
            else:
                down = F.interpolate(r_new[layer + 1], scale_factor=2, mode="nearest")
            gates = self.lstm[layer](torch.cat([state.e[layer], down, state.r[layer]], dim=1))
            r_new[layer], c_new[layer] = self.lstm_update(layer, gates, state.c[layer])
        return r_new, c_new

    def predict_frame(self, r0: Tensor) -> Tensor:
        """``Ahat_0``: the predicted frame in [0, 1] (SatLU)."""
        prediction: Tensor = self.ahat[0](r0)
        return prediction.clamp(0.0, 1.0)

    def bottom_up(self, r: list[Tensor], x: Tensor) -> tuple[list[Tensor], Tensor]:
        """Errors ``E_l`` of every layer for frame ``x: (B, 3, H, W)``, and the prediction."""
        errors = []
        target = x
        prediction = self.predict_frame(r[0])
        for layer in range(self.config.layers):
            ahat = prediction if layer == 0 else torch.relu(self.ahat[layer](r[layer]))
            errors.append(torch.cat([torch.relu(ahat - target), torch.relu(target - ahat)], 1))
            if layer + 1 < self.config.layers:
                target = max_pool2x2(torch.relu(self.target[layer](errors[-1])))
        return errors, prediction

    def observe(self, frames: Tensor, actions: Tensor) -> tuple[PredNetState, list[list[Tensor]]]:
        """Read ``frames: (B, T, 3, H, W)`` under ``actions: (B, T)``; the state after them and
        each step's errors."""
        state = self.initial_state(frames.shape[0], frames)
        all_errors = []
        for step in range(frames.shape[1]):
            r, c = self.top_down(state, actions[:, step])
            errors, _ = self.bottom_up(r, frames[:, step])
            state = PredNetState(r=r, c=c, e=errors)
            all_errors.append(errors)
        return state, all_errors

    def forward(self, frames: Tensor, actions: Tensor) -> tuple[Tensor, list[list[Tensor]]]:
        """``frames: (B, 4, 3, H, W)``, ``actions: (B, 5)`` -> prediction of the next frame
        ``(B, 3, H, W)`` and the per-step error maps of the four observed steps."""
        history = frames.shape[1]
        state, errors = self.observe(frames, actions[:, :history])
        r, _ = self.top_down(state, actions[:, history])
        return self.predict_frame(r[0]), errors


def mean_error(errors: list[list[Tensor]]) -> Tensor:
    """Mean error representation over layers and steps (step 0, from a zero state, excluded)."""
    terms = [e.mean(dim=(1, 2, 3)) for step in errors[1:] for e in step]
    return torch.stack(terms).mean(dim=0)
