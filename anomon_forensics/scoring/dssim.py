"""SFAM dissimilarity curves: DSSIM of the next frame predicted under each candidate command.

Fast path (exact). The recurrent state after ``x_{t-3..t}`` does not depend on the candidate,
so it is computed once per frame; only the last, top-down-only pass is replicated. Inside it,
every ConvLSTM gate convolution over ``[E_l, down, R_l]`` is split by linearity into the part
over ``E_l`` and ``R_l`` (shared, once per frame) and the part over ``down`` (per candidate);
at the top layer ``down`` is the tiled command, whose convolution is ``u`` times a map
computed once per model. The observed steps use the same split: the part over the upsampled
upper layer is computed at the upper layer's resolution, and the first step, whose ``E``,
``R`` and cells are zero, needs only that part. The hard sigmoid's ``0.2 x + 0.5`` is folded
into the gate weights, so each gate costs one clamp; the real next frame's SSIM statistics
are filtered once per frame, not once per candidate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from anomon_forensics.detect import stored_trigger
from anomon_forensics.models.sfam import PredNet, PredNetState

from .ssim import dssim, ssim_candidates


def _phase_kernels(weight: Tensor) -> Tensor:
    """A 3x3 kernel applied to a nearest-x2-upsampled input, rewritten as four 2x2 kernels
    on the input itself (one per output phase), ``(4, out, in, 2, 2)`` in phase order
    (0,0), (0,1), (1,0), (1,1)."""
    w = weight
    # Along one axis, phase 0 sees input offsets (-1, 0) with taps (w0, w1 + w2); phase 1 sees
    # (0, +1) with taps (w0 + w1, w2).
    rows = [
        torch.stack([w[:, :, 0], w[:, :, 1] + w[:, :, 2]], dim=2),
        torch.stack([w[:, :, 0] + w[:, :, 1], w[:, :, 2]], dim=2),
    ]  # each (out, in, 2, 3)
    kernels = []
    for r in rows:
        kernels.append(torch.stack([r[..., 0], r[..., 1] + r[..., 2]], dim=3))
        kernels.append(torch.stack([r[..., 0] + r[..., 1], r[..., 2]], dim=3))
    return torch.stack(kernels)


def conv_of_upsampled(x: Tensor, phases: Tensor) -> Tensor:
    """``conv3x3(nearest_up2(x), padding=1)`` computed at ``x``'s resolution (exact).

    ``x: (B, C, h, w)``, ``phases`` from :func:`_phase_kernels` -> ``(B, out, 2h, 2w)``.
    """
    batch, _, h, w = x.shape
    out = x.new_empty(batch, phases.shape[1], 2 * h, 2 * w)
    padded = F.pad(x, (1, 1, 1, 1))  # once; each phase reads the 2x2 windows it needs
    for phase, kernel in enumerate(phases):
        a, b = divmod(phase, 2)  # phase a sees input rows (-1, 0) when 0, (0, +1) when 1
        window = padded[:, :, a : a + h + 1, b : b + w + 1]
        out[:, :, a::2, b::2] = F.conv2d(window, kernel)
    return out


@dataclass
class _SplitConv:
    """A gate convolution split by input channels into shared and per-candidate parts, with
    the input, forget and output gates' hard sigmoid ``0.2 x + 0.5`` folded in (those gates
    then need only a clamp to [0, 1])."""

    shared_weight: Tensor  # over [E_l, R_l]
    down_weight: Tensor  # over up(R_{l+1}) or the tiled command
    bias: Tensor
    down_phases: Tensor | None = None  # down_weight as phase kernels on R_{l+1} itself


class DssimScorer:
    """DSSIM curves of one PredNet over a grid of normalised commands ``(M,)``."""

    #: Frames scored together (8 was fastest per frame on a 2-core CPU for the fast preset).
    CHUNK = 8

    def __init__(self, model: PredNet, grid: Tensor) -> None:
        self.model = model.eval()
        config = model.config
        convs = [cast(nn.Conv2d, conv) for conv in model.lstm]
        weight = convs[0].weight
        self.grid = grid.to(device=weight.device, dtype=weight.dtype)
        self.splits = []
        for layer, conv in enumerate(convs):
            e_channels = 2 * config.channels[layer]
            td = model.td_channels[layer]
            units = config.channels[layer]
            # Gates are chunked i, f, o, g: scale the first three by 0.2 and shift them by 0.5.
            scale = torch.ones(4 * units, dtype=weight.dtype, device=weight.device)
            scale[: 3 * units] = 0.2
            shift = torch.zeros_like(scale)
            shift[: 3 * units] = 0.5
            w = conv.weight.detach() * scale[:, None, None, None]
            shared = torch.cat([w[:, :e_channels], w[:, e_channels + td :]], dim=1)
            assert conv.bias is not None
            bias = conv.bias.detach() * scale + shift
            down = w[:, e_channels : e_channels + td]
            phases = _phase_kernels(down) if layer + 1 < config.layers else None
            self.splits.append(_SplitConv(shared, down, bias, phases))
        top = config.layers - 1
        h, w_ = config.size_at(top)
        ones = torch.ones(1, 1, h, w_, device=weight.device, dtype=weight.dtype)
        with torch.inference_mode():
            # Convolution of a tiled command u is u times the convolution of ones (zero padding
            # makes it a map, not a constant).
            self.command_map = F.conv2d(ones, self.splits[top].down_weight, padding=1)[0]

    @staticmethod
    def _lstm_update(gates: Tensor, c: Tensor) -> tuple[Tensor, Tensor]:
        """:meth:`PredNet.lstm_update` on pre-activations with the hard sigmoid folded in;
        ``gates`` is overwritten."""
        units = gates.shape[-3] // 4
        gates[..., : 3 * units, :, :].clamp_(0.0, 1.0)
        i, f, o, g = gates.chunk(4, dim=-3)
        c_new = torch.addcmul(f * c, i, torch.tanh(g))
        return o * torch.tanh(c_new), c_new

    @torch.inference_mode()
    def predictions(self, frames: Tensor, actions: Tensor) -> Tensor:
        """``frames: (B, 4, 3, H, W)``, ``actions: (B, 4)`` -> predicted next frames under every
        candidate, ``(B, M, 3, H, W)``."""
        return self._last_pass(self.observe(frames, actions))

    def _down_part(self, layer: int, upper: Tensor | None, u: Tensor | None) -> Tensor:
        """The gate pre-activations' part over ``down`` plus the bias: ``u (B,)`` times the
        command map at the top, else the convolution over ``up(upper)``."""
        split = self.splits[layer]
        if upper is None:
            assert u is not None
            part = u.reshape(-1, 1, 1, 1) * self.command_map
        else:
            assert split.down_phases is not None
            part = conv_of_upsampled(upper, split.down_phases)
        return part + split.bias[:, None, None]

    def observe(self, frames: Tensor, actions: Tensor) -> PredNetState:
        """:meth:`PredNet.observe` (the same numbers) through the split convolutions."""
        model = self.model
        count = model.config.layers
        state: PredNetState | None = None
        for step in range(frames.shape[1]):
            r_new: list[Tensor] = [torch.empty(0)] * count
            c_new: list[Tensor] = [torch.empty(0)] * count
            for layer in reversed(range(count)):
                upper = r_new[layer + 1] if layer + 1 < count else None
                gates = self._down_part(layer, upper, actions[:, step])
                if state is None:  # zero E, R and cells: only the part over down remains
                    cell = gates.new_zeros(())
                else:
                    inputs = torch.cat([state.e[layer], state.r[layer]], dim=1)
                    gates = gates + F.conv2d(inputs, self.splits[layer].shared_weight, padding=1)
                    cell = state.c[layer]
                r_new[layer], c_new[layer] = self._lstm_update(gates, cell)
            errors, _ = model.bottom_up(r_new, frames[:, step])
            state = PredNetState(r=r_new, c=c_new, e=errors)
        assert state is not None
        return state

    def _last_pass(self, state: PredNetState) -> Tensor:
        model = self.model
        batch, count = state.r[0].shape[0], self.grid.numel()
        r_down: Tensor | None = None
        for layer in reversed(range(model.config.layers)):
            split = self.splits[layer]
            shared = F.conv2d(
                torch.cat([state.e[layer], state.r[layer]], dim=1),
                split.shared_weight,
                split.bias,
                padding=1,
            )  # (B, 4R, h, w)
            if r_down is None:  # the top layer: the command's part is u_i * map
                per_candidate = self.grid.reshape(1, count, 1, 1, 1) * self.command_map
            else:  # conv over up(R_{l+1}), computed at R_{l+1}'s resolution
                assert split.down_phases is not None
                per_candidate = conv_of_upsampled(r_down, split.down_phases).unflatten(
                    0, (batch, count)
                )
            gates = per_candidate + shared[:, None]  # (B, M, 4R, h, w)
            r, _ = self._lstm_update(gates, state.c[layer][:, None])
            r_down = r.flatten(0, 1)  # (B * M, R, h, w)
        assert r_down is not None
        return model.predict_frame(r_down).unflatten(0, (batch, count))

    def curves(self, frames: Tensor, actions: Tensor, target: Tensor) -> Tensor:
        """DSSIM ``(B, M)`` of every candidate's prediction against ``target: (B, 3, H, W)``.

        On a CPU frames go through in chunks of :attr:`CHUNK`: the per-candidate tensors of a
        larger batch outgrow the caches, and the whole pass gets slower per frame."""
        chunk = self.CHUNK if frames.device.type == "cpu" else max(1, frames.shape[0])
        out = []
        for start in range(0, frames.shape[0], chunk):
            part = slice(start, start + chunk)
            predicted = self.predictions(frames[part], actions[part])
            with torch.inference_mode():
                out.append((1 - ssim_candidates(predicted, target[part])) / 2)
        return torch.cat(out) if out else frames.new_zeros(0, self.grid.numel())


@torch.inference_mode()
def naive_predictions(model: PredNet, frames: Tensor, actions: Tensor, grid: Tensor) -> Tensor:
    """Reference path: the whole model run once per candidate, ``(B, M, 3, H, W)``."""
    model.eval()
    outputs = []
    for u in grid.to(frames.dtype):
        full = torch.cat([actions, u.expand(actions.shape[0], 1)], dim=1)
        outputs.append(model(frames, full)[0])
    return torch.stack(outputs, dim=1)


@torch.inference_mode()
def naive_dssim_curves(
    model: PredNet, frames: Tensor, actions: Tensor, grid: Tensor, target: Tensor
) -> Tensor:
    predicted = naive_predictions(model, frames, actions, grid)
    expanded = target[:, None].expand_as(predicted)
    return dssim(predicted.flatten(0, 1), expanded.flatten(0, 1)).reshape(predicted.shape[:2])


def frames_to_tensor(images: npt.NDArray[np.uint8], device: torch.device | str = "cpu") -> Tensor:
    """``(..., H, W, 3)`` uint8 -> ``(..., 3, H, W)`` float32 in [0, 1]."""
    tensor = torch.from_numpy(np.ascontiguousarray(images)).to(device)
    return tensor.movedim(-1, -3).float().div_(255.0)


class SfamMonitor:
    """A trained SFAM model file, ready to score frame windows.

    ``score(history, actions, target, recorded)``: ``history: (B, 4, H, W, 3)`` uint8 frames
    ``x_{t-3..t}``, ``actions: (B, 4)`` their recorded commands, ``target: (B, H, W, 3)`` the real
    ``x_{t+1}`` and ``recorded: (B,)`` the command for the transition, ``u_{t+1}``. Returns
    ``dssim (B, M)`` and the per-frame scores.
    """

    def __init__(self, record: dict[str, object], device: str = "cpu") -> None:
        from anomon_forensics.models.sfam import SfamConfig
        from anomon_forensics.models.steering import SteeringScale

        config = SfamConfig.from_dict(dict(record["config"]))  # type: ignore[call-overload]
        self.record = record
        self.config = config
        self.device = torch.device(device)
        self.model = PredNet(config)
        self.model.load_state_dict(record["state_dict"])  # type: ignore[arg-type]
        self.model.to(self.device).eval()
        steering: dict[str, float] = record["steering"]  # type: ignore[assignment]
        self.scale = SteeringScale(float(steering["low"]), float(steering["high"]))
        self.image_size = (config.width, config.height)
        self.frame_interval_ns = int(record["frame_interval_ns"])  # type: ignore[call-overload]
        self.set_grid(int(steering["grid_size"]))
        self.threshold, self.k, self.n = stored_trigger(record)

    @classmethod
    def load(cls, path: str | object, device: str = "cpu") -> SfamMonitor:
        from pathlib import Path

        from anomon_forensics.models.checkpoint import load_model

        return cls(load_model(Path(str(path)), "sfam"), device)

    def set_grid(self, size: int) -> None:
        normalised, self.grid = self.scale.grid(size)
        self.scorer = DssimScorer(self.model, normalised)

    def score(
        self,
        history: npt.NDArray[np.uint8],
        actions: npt.NDArray[np.float64],
        target: npt.NDArray[np.uint8],
        recorded: npt.NDArray[np.float64],
    ) -> tuple[npt.NDArray[np.float32], object]:
        from .energy import score_curves

        frames = frames_to_tensor(history, self.device)
        normalised = self.scale.normalise(torch.from_numpy(actions).float()).to(self.device)
        curves = self.scorer.curves(frames, normalised, frames_to_tensor(target, self.device))
        values = curves.cpu().numpy()
        return values, score_curves(values, self.grid, recorded)

    @torch.inference_mode()
    def predict(
        self, history: npt.NDArray[np.uint8], actions: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.uint8]:
        """The predicted next frame under ``actions: (B, 5)`` (the last is u_{t+1}),
        ``(B, H, W, 3)`` uint8."""
        frames = frames_to_tensor(history, self.device)
        normalised = self.scale.normalise(torch.from_numpy(actions).float()).to(self.device)
        prediction, _ = self.model(frames, normalised)
        return (prediction.movedim(1, -1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
