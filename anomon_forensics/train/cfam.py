"""Training CFAM (paper III-A): D and G together, then threshold and window calibration.

L_D = D(u, x) + [m - D(G(z, x), x)]^+ and L_G = D(G(z, x), x), per sample, with Adam.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from anomon_forensics.drive import DriveOptions
from anomon_forensics.errors import UsageError
from anomon_forensics.models.cfam import CfamConfig, Discriminator, Generator
from anomon_forensics.models.checkpoint import check_model_output
from anomon_forensics.models.steering import SteeringScale
from anomon_forensics.scoring.energy import EnergyScorer, score_curves
from anomon_forensics.scoring.images import images_to_tensor

from .common import (
    held_back_detection,
    keep_if_best,
    model_payload,
    restore_best,
)
from .data import FrameSet, load_frames
from .distributed import join_process_group
from .loop import SingleStage, TrainOptions, finish, run_epochs
from .mirror import mirrored, mirrored_range
from .progress import TrainingProgress
from .sampling import balanced_order
from .schedule import SCHEDULES, scheduled_rate, set_rate


@dataclass(frozen=True)
class CfamTrainOptions(TrainOptions):
    preset: str = "paper"
    epochs: int = 12
    #: Candidates of the energy curve, as in the paper. Only scoring and the choice of the
    #: kept epoch read the grid; 61 raised ``late-right``'s frame AUROC a little on six
    #: vehicles but no fewer false alarms (``bench/cfam_grid.py``), so it stays at 15.
    grid_size: int = 15
    augment: bool = True
    #: Weight of the contrastive term on uniformly drawn commands (0 turns it off).
    contrastive: float = 1.0
    #: 0 draws each frame once per epoch; above, frames are drawn with weight
    #: ``count(command's bin)^-balance`` (``sampling.py``; off: it raised false alarms on
    #: unseen drives, ``bench/steering_balance.py``).
    balance: float = 0.0
    #: Train on this many randomly drawn frames per epoch (0: every training frame), so an
    #: epoch's time does not grow with the camera's rate (off: the fewer steps trained a
    #: worse monitor on the shuttle and the van, ``bench/results.md``).
    frames_per_epoch: int = 0
    #: Show half the training frames mirrored left to right, their commands negated
    #: (``mirror.py``).
    mirror: bool = False
    #: ``constant`` or ``cosine`` (``schedule.py``): the rate over the run's planned steps
    #: (cosine: lower held-back deviations on three vehicles, ``bench/results.md``).
    lr_schedule: str = "cosine"


def augment(images: Tensor, generator: torch.Generator) -> Tensor:
    """Random brightness and contrast per sample, ``(B, 3, S, S)`` in [0, 1]."""
    batch = images.shape[0]
    contrast = 0.7 + 0.6 * torch.rand(batch, 1, 1, 1, generator=generator)
    brightness = 0.3 * (torch.rand(batch, 1, 1, 1, generator=generator) - 0.5)
    contrast, brightness = contrast.to(images.device), brightness.to(images.device)
    mean = images.mean(dim=(1, 2, 3), keepdim=True)
    return ((images - mean) * contrast + mean + brightness).clamp_(0.0, 1.0)


@contextmanager
def batch_norm_repeated(module: nn.Module, times: int) -> Iterator[None]:
    """Inside, one training pass updates ``module``'s batch-norm running statistics as
    ``times`` passes over the same batch would: momentum ``1 - (1 - m)^times``."""
    layers = [m for m in module.modules() if isinstance(m, nn.modules.batchnorm._BatchNorm)]
    kept = [layer.momentum for layer in layers]
    for layer, momentum in zip(layers, kept, strict=True):
        if momentum is not None:
            layer.momentum = 1.0 - (1.0 - momentum) ** times
    try:
        yield
    finally:
        for layer, momentum in zip(layers, kept, strict=True):
            layer.momentum = momentum
            if module.training and layer.num_batches_tracked is not None:
                layer.num_batches_tracked.add_(times - 1)


@contextmanager
def frozen(module: nn.Module) -> Iterator[None]:
    """Inside, ``module``'s parameters take no gradient (gradients still flow through it to
    its inputs)."""
    wanted = [p.requires_grad for p in module.parameters()]
    for parameter in module.parameters():
        parameter.requires_grad_(False)
    try:
        yield
    finally:
        for parameter, flag in zip(module.parameters(), wanted, strict=True):
            parameter.requires_grad_(flag)


class CfamTrainer(SingleStage):
    """Holds the networks, optimisers and data of one training run."""

    def __init__(self, frames: FrameSet, options: CfamTrainOptions) -> None:
        self.frames = frames
        self.options = options
        self.config = CfamConfig.preset(options.preset)
        self.ranks = join_process_group(options.device)
        self.device = torch.device(self.ranks.device(options.device))
        torch.manual_seed(options.seed)
        # Each rank draws its own noise and augmentations (rank 0: a one-process run's).
        self.generator_rng = torch.Generator().manual_seed(options.seed + self.ranks.rank)
        self.discriminator = Discriminator(self.config).to(self.device)
        self.generator = Generator(self.config).to(self.device)
        # What training steps run through: the same networks, their gradients averaged over
        # the ranks when distributed (``distributed.py``).
        self.d_step = self.ranks.wrap(self.discriminator)
        self.g_step = self.ranks.wrap(self.generator)
        betas = (0.5, 0.999)
        self.opt_d = torch.optim.Adam(self.discriminator.parameters(), lr=options.lr, betas=betas)
        self.opt_g = torch.optim.Adam(self.generator.parameters(), lr=options.lr, betas=betas)
        self.scale = SteeringScale.fit(
            mirrored_range(frames.steering[~frames.held_back], options.mirror)
        )
        self.train_index = np.flatnonzero(~frames.held_back)
        self.val_index = np.flatnonzero(frames.held_back)
        self.epoch = 0
        self.history: list[dict[str, float]] = []
        self.best: dict[str, Any] | None = None  # the epoch with the best held-back deviation

    def _batch(self, index: np.ndarray, train: bool) -> tuple[Tensor, Tensor]:
        x = images_to_tensor(self.frames.images[index], self.device)
        if train:
            # Decoded frames arrive as a channels-last view; training-mode batch norm over
            # the 3 input channels is about 8 times slower on it than on a plain
            # (B, 3, S, S) layout, the step about 1.8x (``bench/cfam.py``). Held-back
            # curves keep the view, so calibration scores frames as ``analyze`` does.
            x = x.contiguous()
        steering = self.frames.steering[index]
        if train and self.options.mirror:
            x, steering = mirrored(x, steering, self.generator_rng)
        if train and self.options.augment:
            x = augment(x, self.generator_rng)
        u = self.scale.normalise(torch.from_numpy(steering).float())
        return u.to(self.device), x

    def train_step(self, u: Tensor, x: Tensor) -> dict[str, float]:
        """One step of D then G on ``u (B,)``, ``x (B, 3, S, S)``.

        D's image tower does not depend on the command, so its energies for the recorded,
        generated and contrastive commands share one tower pass (with the batch-norm
        statistics updated as by one pass per command), and G's step needs no gradient
        through D's tower or weights: the same losses and updates as separate passes
        (:func:`naive_train_step`), for less work (``bench/cfam.py``)."""
        margin = self.config.margin
        z = self.generator.sample_noise(x.shape[0], self.generator_rng)
        with torch.no_grad():
            fake = self.g_step(z, x)
        commands = [u, fake]
        if self.options.contrastive > 0:
            # Commands drawn over the whole range, pushed up by a margin that grows with their
            # distance from the recorded one: the energy is shaped into a bowl around it,
            # including where the generator's samples never go.
            other = (torch.rand(u.shape, generator=self.generator_rng) * 2.4 - 1.2).to(u.device)
            commands.append(other)
        with batch_norm_repeated(self.discriminator, len(commands)):
            energies = self.d_step(torch.stack(commands), x)  # (K, B)
        loss_d = (energies[0] + torch.relu(margin - energies[1])).mean()
        if self.options.contrastive > 0:
            wanted = margin * torch.clamp((other - u).abs() / 0.5, max=1.0)
            loss_d = loss_d + self.options.contrastive * torch.relu(wanted - energies[2]).mean()
        self.opt_d.zero_grad(set_to_none=True)
        loss_d.backward()
        self.opt_d.step()
        z = self.generator.sample_noise(x.shape[0], self.generator_rng)
        with frozen(self.discriminator):
            loss_g = self.discriminator(self.g_step(z, x), x).mean()
        self.opt_g.zero_grad(set_to_none=True)
        loss_g.backward()
        self.opt_g.step()
        return {"loss_d": float(loss_d.detach()), "loss_g": float(loss_g.detach())}

    def run_epoch(self, progress: TrainingProgress) -> dict[str, float]:
        self.discriminator.train()
        self.generator.train()
        order = balanced_order(
            self.train_index,
            self.frames.steering[self.train_index],
            np.random.default_rng(self.options.seed + self.epoch),
            self.options.balance,
        )
        if self.options.frames_per_epoch:
            order = order[: self.options.frames_per_epoch]
        size = self.options.batch_size
        totals: dict[str, float] = {"loss_d": 0.0, "loss_g": 0.0}
        batches = 0
        per_epoch = self.batches_per_epoch()
        for number, start in enumerate(range(0, order.size - 1, size)):
            batch = order[start : start + size]
            if batch.size < 2 * self.ranks.world:  # batch norm needs two samples per rank
                continue
            step = self.epoch * per_epoch + number
            rate = scheduled_rate(
                self.options.lr_schedule, self.options.lr, step, self.options.epochs * per_epoch
            )
            set_rate(self.opt_d, rate)
            set_rate(self.opt_g, rate)
            losses = self.train_step(*self._batch(self.ranks.shard(batch), train=True))
            for key, value in losses.items():
                totals[key] += value
            batches += 1
            progress.step(losses)
        self.epoch += 1
        summary = {k: v / max(batches, 1) for k, v in totals.items()}
        summary.update(self.validate())
        # Ranks keep batch-norm statistics of their own shards, so their held-back scores
        # differ a little: averaged, every rank keeps the same best epoch and stops together.
        summary = self.ranks.mean(summary)
        self.history.append(summary)
        self.best = keep_if_best(
            self.best, summary["val_median_deviation"], self.epoch, self.discriminator
        )
        return summary

    def use_best(self) -> None:
        """Keep the discriminator of the epoch with the lowest held-back median deviation."""
        restore_best(self.best, self.discriminator)

    def batches_per_epoch(self) -> int:
        count = self.train_index.size
        if self.options.frames_per_epoch:
            count = min(count, self.options.frames_per_epoch)
        return max(1, int(np.ceil(count / self.options.batch_size)))

    @torch.inference_mode()
    def held_back_curves(self) -> tuple[np.ndarray, np.ndarray]:
        """Energy curves ``(V, N)`` of the held-back frames and the grid in recorded units."""
        grid, grid_values = self.scale.grid(self.options.grid_size)
        scorer = EnergyScorer(self.discriminator, grid)
        curves = []
        for start in range(0, self.val_index.size, 256):
            index = self.val_index[start : start + 256]
            _, x = self._batch(index, train=False)
            curves.append(scorer.curves(x).cpu().numpy())
        self.discriminator.train()
        return np.concatenate(curves), grid_values

    def validate(self) -> dict[str, float]:
        curves, grid_values = self.held_back_curves()
        recorded = self.frames.steering[self.val_index]
        scores = score_curves(curves, grid_values, recorded)
        return {"val_median_deviation": float(np.median(scores.deviation)) / self.scale.span}

    def state(self) -> dict[str, Any]:
        return {
            "discriminator": self.discriminator.state_dict(),
            "generator": self.generator.state_dict(),
            "opt_d": self.opt_d.state_dict(),
            "opt_g": self.opt_g.state_dict(),
            "epoch": self.epoch,
            "history": self.history,
            "rng": self.generator_rng.get_state(),
            "best": self.best,
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.discriminator.load_state_dict(state["discriminator"])
        self.generator.load_state_dict(state["generator"])
        self.opt_d.load_state_dict(state["opt_d"])
        self.opt_g.load_state_dict(state["opt_g"])
        self.epoch = int(state["epoch"])
        self.history = list(state["history"])
        self.generator_rng.set_state(state["rng"])
        self.best = state.get("best")


def naive_train_step(trainer: CfamTrainer, u: Tensor, x: Tensor) -> dict[str, float]:
    """:meth:`CfamTrainer.train_step` as the losses are written: one discriminator pass per
    command and G's loss through the whole discriminator (one process; the reference the
    fast step is tested and timed against)."""
    margin = trainer.config.margin
    d, g, rng = trainer.discriminator, trainer.generator, trainer.generator_rng
    z = g.sample_noise(x.shape[0], rng)
    fake = g(z, x).detach()
    loss_d = (d(u, x) + torch.relu(margin - d(fake, x))).mean()
    if trainer.options.contrastive > 0:
        other = (torch.rand(u.shape, generator=rng) * 2.4 - 1.2).to(u.device)
        wanted = margin * torch.clamp((other - u).abs() / 0.5, max=1.0)
        loss_d = loss_d + trainer.options.contrastive * torch.relu(wanted - d(other, x)).mean()
    trainer.opt_d.zero_grad(set_to_none=True)
    loss_d.backward()
    trainer.opt_d.step()
    z = g.sample_noise(x.shape[0], rng)
    loss_g = d(g(z, x), x).mean()
    trainer.opt_g.zero_grad(set_to_none=True)
    loss_g.backward()
    trainer.opt_g.step()
    return {"loss_d": float(loss_d.detach()), "loss_g": float(loss_g.detach())}


def train_cfam(
    paths: list[Path], out: Path, options: CfamTrainOptions, drive: DriveOptions | None = None
) -> dict[str, Any]:
    """Train on nominal drives, calibrate on their held-back part, write the model file.

    A resume file ``OUT.resume.pt`` is written after every epoch and picked up by a later run
    with the same logs and options; it is removed when the model is complete.
    """
    if options.epochs < 1:
        raise UsageError("--epochs must be at least 1")
    if options.grid_size < 2:
        raise UsageError("the steering grid needs at least 2 candidates")
    if not options.balance >= 0:
        raise UsageError("--steering-balance must be 0 or more")
    if options.frames_per_epoch < 0:
        raise UsageError("--frames-per-epoch must be 0 (every frame) or more")
    if options.lr_schedule not in SCHEDULES:
        raise UsageError(f"--lr-schedule must be one of {', '.join(SCHEDULES)}")
    config = CfamConfig.preset(options.preset)
    size = (config.image_size, config.image_size)
    check_model_output(out)
    frames = load_frames(paths, size, options.held_back_fraction, drive)
    trainer = CfamTrainer(frames, options)
    run_epochs(trainer, "cfam", options.epochs, out, frames, options, trainer.ranks)
    curves, grid_values = trainer.held_back_curves()
    recorded = frames.steering[trainer.val_index]
    scores = score_curves(curves, grid_values, recorded)
    step = float(grid_values[1] - grid_values[0])  # a curve's resolution: no threshold under it
    detection = held_back_detection(
        frames.log_index[trainer.val_index],
        scores.deviation,
        curves,
        frames.frame_interval_ns,
        options.false_alarms_per_hour,
        step,
        options.window,
        frames.camera_detail[trainer.val_index],
        reach=float(grid_values[-1] - grid_values[0]),
        commands=(recorded, scores.best),
    )
    payload = model_payload(
        config=config.as_dict(),
        state_dict=trainer.discriminator.cpu().state_dict(),
        scale=trainer.scale,
        grid_size=options.grid_size,
        frames=frames,
        image_size=[config.image_size, config.image_size],
        frame_interval_ns=frames.frame_interval_ns,
        detection=detection,
        options=options,
        epochs=trainer.epoch,
        history=trainer.history,
        provenance={
            "best_epoch": trainer.best["epoch"] if trainer.best else trainer.epoch,
            "training_frames": int(trainer.train_index.size),
            "held_back_frames": int(trainer.val_index.size),
        },
    )
    finish(out, "cfam", payload, trainer.ranks)
    return payload
