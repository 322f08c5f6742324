"""SFAM dissimilarity curves: DSSIM of the next frame predicted under each candidate command.

Fast path (exact). The recurrent state after ``x_{t-3..t}`` does not depend on the candidate,
so it is computed once per frame; only the last, top-down-only pass is replicated. Inside it,
every ConvLSTM gate convolution over ``[E_l, down, R_l]`` is split by linearity into the part
over ``E_l`` and ``R_l`` (shared, once per frame) and the part over ``down`` (per candidate);
at the top layer ``down`` is the tiled command, whose convolution is ``u`` times a map
computed once per model. The observed steps use the same split: the part over the upsampled
upper layer is computed at the upper layer's resolution, and the first step, whose ``E``,
``R`` and cells are zero, needs only that part. That part is computed one output phase
(every other row and column) at a time and the LSTM update follows on the phase, so the wide
gate tensors are never interleaved; the shared part and the cells are kept split by phase, so
every elementwise step reads contiguous memory. Each layer's ``R`` is written inside a zero
border that the next layer's windows read without a padded copy. The hard sigmoid's
``0.2 x + 0.5`` is folded into the gate weights, so each gate costs one clamp; the real next
frame's SSIM statistics are filtered once per frame, not once per candidate.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import cast

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from anomon_forensics.models.sfam import PredNet, PredNetState

from .images import images_to_tensor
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


def split_phases(x: Tensor) -> Tensor:
    """``(N, C, h, w)`` -> its four output phases (every other row and column), contiguous,
    ``(N, 4, C, h/2, w/2)`` in phase order (0,0), (0,1), (1,0), (1,1)."""
    n, c, h, w = x.shape
    grid = x.reshape(n, c, h // 2, 2, w // 2, 2)
    return grid.permute(0, 3, 5, 1, 2, 4).reshape(n, 4, c, h // 2, w // 2)


def merge_phases(x: Tensor) -> Tensor:
    """The inverse of :func:`split_phases`: ``(N, 4, C, h/2, w/2)`` -> ``(N, C, h, w)``."""
    n, _, c, half_h, half_w = x.shape
    grid = x.reshape(n, 2, 2, c, half_h, half_w)
    return grid.permute(0, 3, 4, 1, 5, 2).reshape(n, c, 2 * half_h, 2 * half_w)


@dataclass
class PhaseState:
    """The recurrent state as the fast path keeps it: ``r`` and ``e`` as in
    :class:`PredNetState`; the cells of the layers below the top split by output phase,
    ``(B, 4, R_l, h_l/2, w_l/2)`` (:func:`split_phases`), the top layer's ``(B, R, h, w)``.
    The LSTM updates then read and write their cell phases contiguously."""

    r: list[Tensor]
    c: list[Tensor]
    e: list[Tensor]

    def in_model_layout(self) -> PredNetState:
        """The same state as :meth:`PredNet.observe` lays it out."""
        cells = [merge_phases(c) for c in self.c[:-1]] + self.c[-1:]
        return PredNetState(r=self.r, c=cells, e=self.e)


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

    #: Frame pixels scored together on a CPU: 8 frames of the fast preset (48x64), 1 of the
    #: paper preset (120x160); each was the fastest per frame for its preset on a 2-core CPU.
    CHUNK_PIXELS = 8 * 48 * 64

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
    def _lstm_update(gates: Tensor, c: Tensor | None, keep_cell: bool) -> tuple[Tensor, Tensor]:
        """:meth:`PredNet.lstm_update` on pre-activations with the hard sigmoid folded in
        (``c`` None: a zero cell). ``gates`` is overwritten; without ``keep_cell`` the
        returned cell is not the new cell but scratch."""
        units = gates.shape[-3] // 4
        gates[..., : 3 * units, :, :].clamp_(0.0, 1.0)
        gates[..., 3 * units :, :, :].tanh_()
        i, f, o, g = gates.chunk(4, dim=-3)
        c_new = i * g if c is None else torch.addcmul(f * c, i, g)
        squashed = torch.tanh(c_new) if keep_cell else c_new.tanh_()
        return squashed.mul_(o), c_new

    def _update(
        self,
        layer: int,
        shared: Tensor,
        cell: Tensor | None,
        upper: Tensor | None,
        u: Tensor | None,
        keep_cell: bool = True,
    ) -> tuple[Tensor, Tensor]:
        """One ConvLSTM update of ``layer`` for ``M`` candidates of each of ``B`` frames.

        At the top layer ``shared: (B, 4R, h, w)`` is the gate pre-activations' part over
        ``[E_l, R_l]`` plus the bias, ``cell: (B, R, h, w)`` or None (zero) and ``u: (B, M)``
        the commands. Below it both are split by output phase, ``shared: (B, 4, 4R, h/2, w/2)``
        and ``cell: (B, 4, R, h/2, w/2)``, and ``upper: (B M, C, h/2 + 2, w/2 + 2)`` is the
        upper layer's new ``R`` with a zero border. Returns the new ``R`` with a zero border,
        ``(B M, R, h + 2, w + 2)`` (the next layer reads its windows without a padded copy),
        and the new cell in the layout of ``cell``, with ``B M`` rows.

        Below the top, the convolution over ``up(upper)`` is computed at ``upper``'s
        resolution, one output phase (every other row and column) at a time, and the LSTM
        update runs on that phase right away: the wide gate tensors are never interleaved,
        only the four times narrower ``R``; the phase-split ``shared`` and cells keep every
        elementwise operation on contiguous memory."""
        units = shared.shape[-3] // 4
        if upper is None:
            assert u is not None
            h, w = shared.shape[-2:]
            r_out = shared.new_zeros(u.numel(), units, h + 2, w + 2)  # (B M, R, h + 2, w + 2)
            gates = u[:, :, None, None, None] * self.command_map + shared[:, None]
            r, c = self._lstm_update(gates, None if cell is None else cell[:, None], keep_cell)
            r_out[:, :, 1:-1, 1:-1] = r.flatten(0, 1)
            return r_out, c.flatten(0, 1)
        rows = upper.shape[0]
        half_h, half_w = shared.shape[-2:]
        r_out = shared.new_zeros(rows, units, 2 * half_h + 2, 2 * half_w + 2)
        inner = r_out[:, :, 1:-1, 1:-1]
        c_out = shared.new_empty(rows, 4, units, half_h, half_w) if keep_cell else None
        for phase, gates in enumerate(self._phase_gates(layer, upper, shared)):
            a, b = divmod(phase, 2)
            part = None if cell is None else cell[:, None, phase]
            r, c = self._lstm_update(gates, part, keep_cell)
            inner[:, :, a::2, b::2] = r.flatten(0, 1)
            if c_out is not None:
                c_out[:, phase] = c.flatten(0, 1)
        return r_out, inner if c_out is None else c_out

    def _phase_gates(self, layer: int, upper: Tensor, shared: Tensor) -> Iterator[Tensor]:
        """The gate pre-activations of each output phase in turn, contiguous,
        ``(B, M, 4R, h/2, w/2)``: the part over ``up(upper)``, from ``upper: (B M, C, h/2 + 2,
        w/2 + 2)`` with its border, plus the phase's ``shared: (B, 4, 4R, h/2, w/2)``.

        Phase ``(a, b)`` applies its 2x2 kernel to the window from row ``a``, column ``b``.
        All four kernels in one convolution over the whole bordered input give each phase's
        output from row ``a``, column ``b`` on: a row and a column more than the windows need,
        but no copies of the windows, which is worth it while that is under a tenth more."""
        phases = self.splits[layer].down_phases
        assert phases is not None
        batch, (half_h, half_w) = shared.shape[0], shared.shape[-2:]
        if (half_h + 1) * (half_w + 1) < 1.1 * half_h * half_w:
            stacked = F.conv2d(upper, phases.flatten(0, 1)).unflatten(0, (batch, -1))
            for phase, part in enumerate(stacked.chunk(4, dim=2)):
                a, b = divmod(phase, 2)
                yield part[..., a : a + half_h, b : b + half_w] + shared[:, None, phase]
            return
        for phase, kernel in enumerate(phases):
            a, b = divmod(phase, 2)
            window = upper[:, :, a : a + half_h + 1, b : b + half_w + 1]
            gates = F.conv2d(window, kernel).unflatten(0, (batch, -1))
            yield gates.add_(shared[:, None, phase])

    def _shared(self, layer: int, state: PhaseState | None, like: Tensor) -> Tensor:
        """The gate pre-activations' part over ``[E_l, R_l]`` plus the bias: ``(B, 4R, h, w)``
        at the top layer, split by output phase below it, ``(B, 4, 4R, h/2, w/2)``; from a
        zero state only the bias."""
        split = self.splits[layer]
        top = layer == self.model.config.layers - 1
        if state is None:
            h, w = self.model.config.size_at(layer)
            units = split.bias.numel()
            if top:
                return split.bias[:, None, None].expand(like.shape[0], units, h, w)
            return split.bias[:, None, None].expand(like.shape[0], 4, units, h // 2, w // 2)
        inputs = torch.cat([state.e[layer], state.r[layer]], dim=1)
        shared = F.conv2d(inputs, split.shared_weight, split.bias, padding=1)
        return shared if top else split_phases(shared)

    @torch.inference_mode()
    def predictions(self, frames: Tensor, actions: Tensor) -> Tensor:
        """``frames: (B, 4, 3, H, W)``, ``actions: (B, 4)`` -> predicted next frames under every
        candidate, ``(B, M, 3, H, W)``."""
        return self._last_pass(self.observe(frames, actions))

    def observe(self, frames: Tensor, actions: Tensor) -> PhaseState:
        """:meth:`PredNet.observe` (the same numbers) through the split convolutions."""
        count = self.model.config.layers
        state: PhaseState | None = None
        for step in range(frames.shape[1]):
            r_new: list[Tensor] = [torch.empty(0)] * count
            c_new: list[Tensor] = [torch.empty(0)] * count
            upper: Tensor | None = None
            for layer in reversed(range(count)):
                shared = self._shared(layer, state, frames)
                cell = None if state is None else state.c[layer]
                u = actions[:, step, None]  # (B, 1): one "candidate", the recorded command
                upper, c_new[layer] = self._update(layer, shared, cell, upper, u)
                r_new[layer] = upper[:, :, 1:-1, 1:-1]
            errors, _ = self.model.bottom_up(r_new, frames[:, step])
            state = PhaseState(r=r_new, c=c_new, e=errors)
        assert state is not None
        return state

    def _last_pass(self, state: PhaseState) -> Tensor:
        """The top-down pass under every candidate from the shared ``state``: the predicted
        frames ``(B, M, 3, H, W)``."""
        batch = state.r[0].shape[0]
        commands = self.grid.expand(batch, -1)  # (B, M)
        upper: Tensor | None = None
        for layer in reversed(range(self.model.config.layers)):
            shared = self._shared(layer, state, state.r[layer])
            upper, _ = self._update(layer, shared, state.c[layer], upper, commands, keep_cell=False)
        assert upper is not None
        ahat = cast(nn.Conv2d, self.model.ahat[0])  # PredNet.predict_frame on the bordered R_0
        prediction = F.conv2d(upper, ahat.weight, ahat.bias).clamp_(0.0, 1.0)
        return prediction.unflatten(0, (batch, -1))

    def curves(self, frames: Tensor, actions: Tensor, target: Tensor) -> Tensor:
        """DSSIM ``(B, M)`` of every candidate's prediction against ``target: (B, 3, H, W)``.

        On a CPU frames go through in chunks of :attr:`CHUNK_PIXELS`: the per-candidate
        tensors of a larger batch outgrow the caches, and the whole pass gets slower per
        frame."""
        chunk = max(1, frames.shape[0])
        if frames.device.type == "cpu":
            chunk = max(1, self.CHUNK_PIXELS // (frames.shape[-2] * frames.shape[-1]))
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


class SfamMonitor:
    """A trained SFAM model file, ready to score frame windows.

    ``score(history, actions, target, recorded)``: ``history: (B, 4, H, W, 3)`` uint8 frames
    ``x_{t-3..t}``, ``actions: (B, 4)`` their recorded commands, ``target: (B, H, W, 3)`` the real
    ``x_{t+1}`` and ``recorded: (B,)`` the command for the transition, ``u_{t+1}``. Returns
    ``dssim (B, M)`` and the per-frame scores.
    """

    name = "sfam"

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

        frames = images_to_tensor(history, self.device)
        normalised = self.scale.normalise(torch.from_numpy(actions).float()).to(self.device)
        curves = self.scorer.curves(frames, normalised, images_to_tensor(target, self.device))
        values = curves.cpu().numpy()
        return values, score_curves(values, self.grid, recorded)

    @torch.inference_mode()
    def predict(
        self, history: npt.NDArray[np.uint8], actions: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.uint8]:
        """The predicted next frame under ``actions: (B, 5)`` (the last is u_{t+1}),
        ``(B, H, W, 3)`` uint8."""
        frames = images_to_tensor(history, self.device)
        normalised = self.scale.normalise(torch.from_numpy(actions).float()).to(self.device)
        prediction, _ = self.model(frames, normalised)
        return (prediction.movedim(1, -1).cpu().numpy() * 255 + 0.5).astype(np.uint8)
