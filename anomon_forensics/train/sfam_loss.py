"""SFAM's stage-1 loss as one module's ``forward``, so that DistributedDataParallel can wrap it.

The loss runs the predictor through ``observe``, ``top_down`` (twice with the ranking hinge)
and ``predict_frame``, not through one ``forward``; DDP averages the gradients of whatever its
module's ``forward`` computed, so the whole loss lives here. Random draws (the noisy past
commands and the rival command of the hinge) come in as inputs: the trainer makes them from
its own stream.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from anomon_forensics.models.sfam import PredNet, mean_error
from anomon_forensics.scoring.ssim import ssim


class PredictionLoss(nn.Module):
    """``0.1 * mean(E) - SSIM(pred, x_{t+1}) + c * SSIM(pred, x_t)`` per sequence, plus the
    ranking hinge ``relu(margin * |wrong - u| - (SSIM(pred) - SSIM(pred_wrong)))`` when a rival
    command is given."""

    def __init__(
        self, model: PredNet, copy_penalty: float, ranking: float, ranking_margin: float
    ) -> None:
        super().__init__()
        self.model = model
        self.copy_penalty = copy_penalty
        self.ranking = ranking
        self.ranking_margin = ranking_margin

    def forward(
        self, frames: Tensor, actions: Tensor, target: Tensor, last: Tensor, wrong: Tensor
    ) -> tuple[Tensor, Tensor, Tensor]:
        """``frames (B, T, 3, H, W)``, ``actions (B, T + 1)`` normalised (the last one
        ``u_{t+1}``), ``target``/``last (B, 3, H, W)``, ``wrong (B,)`` rival commands (unused
        when the ranking weight is 0) -> ``loss (B,)``, ``prediction (B, 3, H, W)``,
        ``hinge (B,)`` (zeros without the ranking)."""
        history = frames.shape[1]
        state, errors = self.model.observe(frames, actions[:, :history])
        r, _ = self.model.top_down(state, actions[:, history])
        prediction = self.model.predict_frame(r[0])
        match = ssim(prediction, target)
        loss = 0.1 * mean_error(errors) - match + self.copy_penalty * ssim(prediction, last)
        hinge = torch.zeros_like(loss)
        if self.ranking > 0:
            r_wrong, _ = self.model.top_down(state, wrong)
            wrong_match = ssim(self.model.predict_frame(r_wrong[0]), target)
            margin = self.ranking_margin * (wrong - actions[:, history]).abs()
            hinge = torch.relu(margin - (match - wrong_match))
            loss = loss + self.ranking * hinge
        return loss, prediction, hinge
