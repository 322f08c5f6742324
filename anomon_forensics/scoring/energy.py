"""CFAM energy curves: the discriminator's energy for every candidate command of every frame.

Fast path (exact, eval mode only). The discriminator computes
``out = w_o . act(W_h (f(x) + c(u)) + b_h) + b_o`` with the command branch ``c(u)`` independent
of the image. Since ``W_h`` is linear, ``W_h (f + c_i) = W_h f + W_h c_i``: the image tower and
``W_h f`` run once per frame, ``W_h c_i`` once per model and grid, and each candidate costs an
add, an activation and a dot product.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import torch
from torch import Tensor

from anomon_forensics.models.cfam import Discriminator

from .images import images_to_tensor


class EnergyScorer:
    """Energy curves of one discriminator over one grid of normalised commands ``(N,)``."""

    def __init__(self, model: Discriminator, grid: Tensor, chunk: int = 256) -> None:
        self.model = model.eval()
        self.chunk = chunk
        weight = model.output.weight
        self.grid = grid.to(device=weight.device, dtype=weight.dtype)
        with torch.inference_mode():
            branch = model.command_branch(self.grid)  # (N, feature)
            self.grid_hidden = branch @ model.hidden.weight.T  # (N, hidden), W_h c_i

    @torch.inference_mode()
    def curves(self, images: Tensor) -> Tensor:
        """``images: (F, 3, S, S)`` -> ``energy: (F, N)``."""
        model = self.model
        frame_hidden = model.hidden(model.tower(images))  # (F, hidden), W_h f + b_h
        w_out = model.output.weight[0]  # (hidden,)
        b_out = model.output.bias[0]
        energies = []
        for start in range(0, self.grid.numel(), self.chunk):
            grid_hidden = self.grid_hidden[start : start + self.chunk]  # (n, hidden)
            hidden = model.act(frame_hidden[:, None, :] + grid_hidden[None, :, :])  # (F, n, hidden)
            out = hidden @ w_out + b_out  # (F, n)
            energies.append((self.grid[start : start + self.chunk][None, :] - out) ** 2)
        return torch.cat(energies, dim=1)


@torch.inference_mode()
def naive_energy_curves(model: Discriminator, images: Tensor, grid: Tensor) -> Tensor:
    """Reference path: one full discriminator forward per candidate, ``(F, N)``."""
    model.eval()
    columns = []
    for u in grid.to(images.dtype):
        batch = u.expand(images.shape[0]).to(images.device)
        columns.append(model(batch, images))
    return torch.stack(columns, dim=1)


@dataclass
class CurveScores:
    """Per frame: the best candidate (recorded units) and its deviation from the recorded one."""

    best: npt.NDArray[np.float64]
    deviation: npt.NDArray[np.float64]


def curve_minimum(
    curves: npt.NDArray[np.floating], grid: npt.NDArray[np.float64]
) -> npt.NDArray[np.float64]:
    """The minimum of each curve ``(F, N)`` over an equally spaced ``grid: (N,)``, refined
    between grid points by the parabola through the lowest sample and its neighbours (at the
    ends of the grid, or next to a value that is not finite, the grid point)."""
    values = np.asarray(curves, dtype=np.float64)
    index = np.argmin(values, axis=1)
    best = grid[index].astype(np.float64)
    inner = (index > 0) & (index < grid.size - 1)
    if grid.size >= 3 and inner.any():
        rows = np.flatnonzero(inner)
        k = index[inner]
        left, mid, right = values[rows, k - 1], values[rows, k], values[rows, k + 1]
        # A neighbour that is not finite (no sample there) leaves the grid point as it is.
        with np.errstate(invalid="ignore"):
            curvature = left - 2 * mid + right
            bends = np.isfinite(curvature) & (curvature > 0)
            shift = np.where(bends, 0.5 * (left - right) / np.where(bends, curvature, 1), 0)
        best[rows] += np.clip(shift, -0.5, 0.5) * (grid[1] - grid[0])
    return best


def score_curves(
    curves: npt.NDArray[np.floating],
    grid: npt.NDArray[np.float64],
    recorded: npt.NDArray[np.float64],
) -> CurveScores:
    """``curves: (F, N)`` (lower is better), ``grid: (N,)`` and ``recorded: (F,)`` in recorded
    units -> the curve's minimum and ``|recorded - minimum|`` (NaN where the recorded one is)."""
    best = curve_minimum(curves, grid)
    return CurveScores(best=best, deviation=np.abs(recorded - best))


class CfamMonitor:
    """A trained CFAM model file, ready to score frames.

    ``score(images, recorded)`` with ``images: (B, S, S, 3)`` uint8 at :attr:`image_size` and
    ``recorded: (B,)`` commands returns ``energy (B, N)`` and the per-frame scores.
    """

    name = "cfam"

    def __init__(self, record: dict[str, object], device: str = "cpu") -> None:
        from anomon_forensics.models.cfam import CfamConfig
        from anomon_forensics.models.steering import SteeringScale

        config = CfamConfig.from_dict(dict(record["config"]))  # type: ignore[call-overload]
        self.record = record
        self.device = torch.device(device)
        self.model = Discriminator(config)
        self.model.load_state_dict(record["state_dict"])  # type: ignore[arg-type]
        self.model.to(self.device).eval()
        steering: dict[str, float] = record["steering"]  # type: ignore[assignment]
        self.scale = SteeringScale(float(steering["low"]), float(steering["high"]))
        self.image_size = (config.image_size, config.image_size)
        self.frame_interval_ns = int(record["frame_interval_ns"])  # type: ignore[call-overload]
        self.set_grid(int(steering["grid_size"]))

    @classmethod
    def load(cls, path: str | object, device: str = "cpu") -> CfamMonitor:
        from pathlib import Path

        from anomon_forensics.models.checkpoint import load_model

        return cls(load_model(Path(str(path)), "cfam"), device)

    def set_grid(self, size: int) -> None:
        """Use ``size`` equally spaced candidates over the training range."""
        normalised, self.grid = self.scale.grid(size)
        self.scorer = EnergyScorer(self.model, normalised)

    def score(
        self, images: npt.NDArray[np.uint8], recorded: npt.NDArray[np.float64]
    ) -> tuple[npt.NDArray[np.float32], CurveScores]:
        energy = self.scorer.curves(images_to_tensor(images, self.device)).cpu().numpy()
        return energy, score_curves(energy, self.grid, recorded)
