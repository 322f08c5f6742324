"""Training SFAM (paper III-B): error-representation minimisation, then adversarial training.

Stage 1: ``0.1 * mean(E) - SSIM(pred, x_{t+1}) + 0.5 * SSIM(pred, x_t)`` under Adam at 1e-3;
the last term keeps the predictor from copying the last frame. Stage 2: a spectrally
normalised critic with 15 steering classes + "generated" (the semi-supervised K + 1 loss of
Salimans et al. 2016); the predictor minimises a weighted sum, with weights drawn in [0, 1] at
every step, of the real/fake cross entropy, the action cross entropy and KL(U || p(s | G)) on
the 15-class softmax (Lee et al. 2018), plus the stage-1 loss that anchors it to the frames.

Two additions make the predictor follow the command, which is what the monitor reads (an
argmin over candidates): a ranking hinge asks the prediction under the recorded ``u_{t+1}`` to
match the real next frame better than the prediction under a random command, by a margin that
grows with their distance; and the past commands ``u_{t-3..t}`` of the training sequences are
replaced by random ones, because with the recorded ones the easiest way to win the ranking is
to prefer the ``u_{t+1}`` that continues them, and a monitor trained so agrees with whatever
the controller commanded, a faulty actuator's commands included.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import Tensor

from anomon_forensics.drive import DriveOptions
from anomon_forensics.errors import UsageError
from anomon_forensics.models.checkpoint import check_model_output, load_model
from anomon_forensics.models.sfam import PredNet, SfamConfig
from anomon_forensics.models.sfam_critic import FrameCritic
from anomon_forensics.models.steering import SteeringScale
from anomon_forensics.monitors import from_record
from anomon_forensics.scoring.dssim import DssimScorer
from anomon_forensics.scoring.energy import score_curves
from anomon_forensics.scoring.images import images_to_tensor
from anomon_forensics.scoring.ssim import dssim

from .common import (
    held_back_detection,
    keep_if_best,
    model_payload,
    restore_best,
)
from .data import FrameSet, load_frames
from .distributed import join_process_group
from .loop import TrainOptions, finish, run_epochs
from .mirror import mirrored, mirrored_range
from .progress import TrainingProgress
from .schedule import SCHEDULES, scheduled_rate, set_rate
from .sfam_loss import PredictionLoss

#: The time one SFAM step spans by default when the stride is left to the trainer
#: (``stride=0``): the shipped 20 Hz recipe's 4 frames.
STEP_S = 0.2


def step_frames(step_s: float, frame_interval_ns: int) -> int:
    """The stride, in frames, nearest ``step_s`` seconds at the camera's frame interval."""
    return max(1, round(step_s * 1e9 / frame_interval_ns))


@dataclass(frozen=True)
class SfamTrainOptions(TrainOptions):
    preset: str = "fast"
    epochs: int = 6
    #: From PyTorch's start the predictor learnt to follow the command only in its 4th epoch
    #: (sedan, compact); ``command_gain`` 10 brings that into the first.
    min_epochs: int = 5
    adversarial_epochs: int = 1
    batch_size: int = 16
    grid_size: int = 15
    #: Train at every ``stride``-th frame (a longer interval makes steering's effect larger).
    stride: int = 1
    #: With ``stride`` 0: the stride nearest this many seconds, whatever the camera's rate.
    step_s: float = STEP_S
    #: Weight of the SSIM(pred, x_t) term that discourages copying the last frame (paper: 0.5).
    copy_penalty: float = 0.5
    #: Train on this many randomly drawn sequences per epoch (0: all of them).
    sequences_per_epoch: int = 0
    #: Weight of the ranking hinge on a random command (0: the paper's stage-1 loss only).
    ranking: float = 1.0
    #: SSIM margin per unit of normalised command distance in the ranking hinge.
    ranking_margin: float = 0.05
    #: Share of training sequences whose past commands are replaced by random ones (with the
    #: recorded ones, the ranking is won by agreeing with the past commands).
    history_noise: float = 1.0
    #: An SFAM model file whose predictor weights the run starts from (fine-tuning another
    #: vehicle's monitor); empty: random weights.
    init: str = ""
    #: Train on half the sequences mirrored left to right, their commands negated
    #: (``mirror.py``).
    mirror: bool = False
    #: ``constant`` or ``cosine`` (``schedule.py``): the predictor's rate over each stage's
    #: planned steps.
    lr_schedule: str = "constant"
    #: The top ConvLSTM's weights on the command start this many times PyTorch's default
    #: (``PredNet.scale_command_weights``; 1: the default; unused with ``init``).
    command_gain: float = 1.0


def sequence_ends(frames: FrameSet, stride: int = 1, history: int = 4) -> npt.NDArray[np.int64]:
    """Indices ``t`` whose window ``t - 3 s .. t + s`` (``s`` = stride) lies in one drive, with
    no gap inside and a command at every frame."""
    offsets = np.arange(-history + 1, 2) * stride  # t-3s .. t+s
    candidates = np.arange(-offsets[0], len(frames) - offsets[-1])
    window = candidates[:, None] + offsets[None, :]
    same_log = (frames.log_index[window] == frames.log_index[candidates][:, None]).all(axis=1)
    no_gap = ~frames.after_gap[window[:, 1:]].any(axis=1)
    finite = np.isfinite(frames.steering[window]).all(axis=1)
    return candidates[same_log & no_gap & finite].astype(np.int64)


def initial_weights(path: Path, config: SfamConfig) -> dict[str, Tensor]:
    """The predictor weights of the SFAM model file ``path``, refused unless the file is a
    whole monitor (``monitors.from_record``) whose network has ``config``'s sizes."""
    theirs: PredNet = from_record(load_model(path, "sfam"), path=path).model
    if theirs.config != config:
        raise UsageError(
            f"--init {path}: its network ({theirs.config.width}x{theirs.config.height}, "
            f"channels {list(theirs.config.channels)}) is not the one trained here "
            f"({config.width}x{config.height}, channels {list(config.channels)}); choose the "
            "same --preset"
        )
    return theirs.state_dict()


class SfamTrainer:
    def __init__(self, frames: FrameSet, options: SfamTrainOptions) -> None:
        self.frames = frames
        self.options = options
        self.config = SfamConfig.preset(options.preset)
        self.ranks = join_process_group(options.device)
        self.device = torch.device(self.ranks.device(options.device))
        torch.manual_seed(options.seed)
        # Each rank draws its own noise (rank 0: a one-process run's).
        self.rng = torch.Generator().manual_seed(options.seed + self.ranks.rank)
        self.model = PredNet(self.config)
        if options.init:
            self.model.load_state_dict(initial_weights(Path(options.init), self.config))
        else:
            self.model.scale_command_weights(options.command_gain)
        self.model = self.model.to(self.device)
        # What stage-1 steps run through: the loss around the predictor, its gradients
        # averaged over the ranks when distributed (``distributed.py``).
        self.loss_step = self.ranks.wrap(
            PredictionLoss(
                self.model, options.copy_penalty, options.ranking, options.ranking_margin
            )
        )
        self.critic = FrameCritic(classes=options.grid_size).to(self.device)
        self.opt = torch.optim.Adam(self.model.parameters(), lr=options.lr)
        self.opt_critic = torch.optim.Adam(self.critic.parameters(), lr=2e-4, betas=(0.5, 0.999))
        self.scale = SteeringScale.fit(
            mirrored_range(frames.steering[~frames.held_back], options.mirror)
        )
        ends = sequence_ends(frames, options.stride, self.config.history)
        self.train_ends = ends[~frames.held_back[ends + options.stride]]
        self.val_ends = ends[frames.held_back[ends - (self.config.history - 1) * options.stride]]
        if self.train_ends.size < 4 or self.val_ends.size < 2:
            raise UsageError("too few 5-frame sequences without gaps to train SFAM on")
        self.epoch = 0
        self.history: list[dict[str, float]] = []
        self.best: dict[str, Any] | None = None  # the epoch with the best held-back deviation

    def batch(
        self, ends: npt.NDArray[np.int64], train: bool = False
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``frames (B, 4, 3, H, W)``, ``actions (B, 5)`` normalised, next and last frame
        (``train``: half of them mirrored when the options ask for it)."""
        s = self.options.stride
        offsets = np.arange(-self.config.history + 1, 2) * s
        window = ends[:, None] + offsets[None, :]
        images = images_to_tensor(self.frames.images[window], self.device)  # (B, 5, 3, H, W)
        recorded = self.frames.steering[window]
        if train and self.options.mirror:
            images, recorded = mirrored(images, recorded, self.rng)
        actions = self.scale.normalise(torch.from_numpy(recorded).float()).to(self.device)
        return (
            images[:, : self.config.history],
            actions,
            images[:, self.config.history],
            images[:, self.config.history - 1],
        )

    def uniform(self, *shape: int) -> Tensor:
        """Normalised commands drawn uniformly over [-1, 1]."""
        return (torch.rand(*shape, generator=self.rng) * 2 - 1).to(self.device)

    def noisy_history(self, actions: Tensor) -> Tensor:
        """``actions (B, 5)`` with the past commands of a random share of rows replaced, so
        that the ranking cannot be won by agreeing with the past commands."""
        if self.options.history_noise <= 0:
            return actions
        batch = actions.shape[0]
        replace = torch.rand(batch, generator=self.rng) < self.options.history_noise
        past = torch.where(
            replace[:, None].to(self.device),
            self.uniform(batch, self.config.history),
            actions[:, : self.config.history],
        )
        return torch.cat([past, actions[:, self.config.history :]], dim=1)

    def prediction_loss(
        self, frames: Tensor, actions: Tensor, target: Tensor, last: Tensor
    ) -> tuple[Tensor, Tensor, dict[str, float]]:
        """The stage-1 loss (and the ranking hinge), the prediction ``(B, 3, H, W)``, parts."""
        actions = self.noisy_history(actions)
        batch = actions.shape[0]
        # The hinge's rival commands, drawn only when it is on (the stream stays a plain run's).
        wrong = self.uniform(batch) if self.options.ranking > 0 else actions.new_zeros(batch)
        loss, prediction, hinge = self.loss_step(frames, actions, target, last, wrong)
        parts = {"rank": float(hinge.detach().mean())} if self.options.ranking > 0 else {}
        return loss.mean(), prediction, parts

    def stage1_step(self, ends: npt.NDArray[np.int64]) -> dict[str, float]:
        loss, _, parts = self.prediction_loss(*self.batch(ends, train=True))
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return {"loss": float(loss.detach()), **parts}

    def classes(self, actions: Tensor) -> Tensor:
        """Steering class (0..K-1) of each normalised command ``(B,)``."""
        k = self.options.grid_size
        return torch.clamp(torch.round((actions + 1) / 2 * (k - 1)), 0, k - 1).long()

    def stage2_step(self, ends: npt.NDArray[np.int64]) -> dict[str, float]:
        frames, actions, target, last = self.batch(ends, train=True)
        labels = self.classes(actions[:, self.config.history])
        fake_class = torch.full_like(labels, self.options.grid_size)
        loss_pred, prediction, parts = self.prediction_loss(frames, actions, target, last)
        # The critic: real next frames into their steering class, predictions into "fake".
        logits_real = self.critic(target)
        logits_fake = self.critic(prediction.detach())
        loss_critic = F.cross_entropy(logits_real, labels) + F.cross_entropy(
            logits_fake, fake_class
        )
        self.opt_critic.zero_grad(set_to_none=True)
        loss_critic.backward()
        self.opt_critic.step()
        # The predictor, with loss weights drawn in [0, 1].
        weights = torch.rand(3, generator=self.rng).to(self.device)
        logits = self.critic(prediction)
        log_p = F.log_softmax(logits, dim=1)
        real_vs_fake = -torch.log1p(-log_p[:, -1].exp().clamp(max=1 - 1e-6)).mean()
        action = F.cross_entropy(logits[:, :-1], labels)
        class_log_p = F.log_softmax(logits[:, :-1], dim=1)
        uniform = torch.full_like(class_log_p, 1.0 / self.options.grid_size)
        kl = (uniform * (uniform.log() - class_log_p)).sum(dim=1).mean()
        loss = loss_pred + weights[0] * real_vs_fake + weights[1] * action + weights[2] * kl
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return {"loss": float(loss_pred.detach()), "critic": float(loss_critic.detach()), **parts}

    def run_epoch(self, progress: TrainingProgress) -> dict[str, float]:
        """One epoch of stage 1, or of stage 2 once the stage-1 epochs are done."""
        adversarial = self.epoch >= self.options.epochs
        self.model.train()
        self.critic.train()
        order = np.random.default_rng(self.options.seed + self.epoch).permutation(self.train_ends)
        if self.options.sequences_per_epoch:
            order = order[: self.options.sequences_per_epoch]
        size = self.options.batch_size
        totals: dict[str, float] = {}
        steps = 0
        per_epoch = self.batches_per_epoch()
        stage_epochs = self.options.adversarial_epochs if adversarial else self.options.epochs
        done = (self.epoch - self.stage_start()) * per_epoch
        for number, start in enumerate(range(0, order.size, size)):
            batch = order[start : start + size]
            if batch.size < self.ranks.world:  # every rank needs a sequence of its own
                continue
            rate = scheduled_rate(
                self.options.lr_schedule, self.options.lr, done + number, stage_epochs * per_epoch
            )
            set_rate(self.opt, rate)
            step = self.stage2_step if adversarial else self.stage1_step
            losses = step(self.ranks.shard(batch))
            for key, value in losses.items():
                totals[key] = totals.get(key, 0.0) + value
            steps += 1
            progress.step(losses)
        self.epoch += 1
        summary = {k: v / max(steps, 1) for k, v in totals.items()}
        summary.update(self.validate())
        # Every rank keeps the same best epoch and stops early at the same one.
        summary = self.ranks.mean(summary)
        summary["stage"] = 2.0 if adversarial else 1.0
        self.history.append(summary)
        self.best = keep_if_best(self.best, summary["val_median_deviation"], self.epoch, self.model)
        return summary

    def use_best(self) -> None:
        """Keep the predictor of the epoch with the lowest held-back median deviation."""
        restore_best(self.best, self.model)

    def stage_start(self) -> int:
        return self.options.epochs if self.epoch >= self.options.epochs else 0

    def next_stage(self) -> bool:
        """From a stalled stage 1 on to the adversarial stage, when there is one."""
        if self.epoch >= self.options.epochs or self.options.adversarial_epochs == 0:
            return False
        self.epoch = self.options.epochs
        return True

    def batches_per_epoch(self) -> int:
        count = self.train_ends.size
        if self.options.sequences_per_epoch:
            count = min(count, self.options.sequences_per_epoch)
        return max(1, int(np.ceil(count / self.options.batch_size)))

    def calibration_ends(self) -> npt.NDArray[np.int64]:
        """The held-back sequences at the model's own interval, as analyze reads a log with
        SFAM alone: every stride-th held-back transition (counted from the first)."""
        ends = self.val_ends
        return ends[(ends - ends[0]) % self.options.stride == 0]

    @torch.inference_mode()
    def held_back_curves(
        self, limit: int | None = None, ends: npt.NDArray[np.int64] | None = None
    ) -> dict[str, np.ndarray]:
        """DSSIM curves ``(V, M)`` of held-back sequences (``ends``, or every held-back one;
        ``limit``: about that many of them, evenly spaced), and the copy-last-frame baseline."""
        self.model.eval()
        grid, grid_values = self.scale.grid(self.options.grid_size)
        scorer = DssimScorer(self.model, grid)
        ends = self.val_ends if ends is None else ends
        if limit is not None:
            ends = ends[:: max(1, ends.size // limit)]
        curves, copy, recorded_dssim, recorded = [], [], [], []
        for start in range(0, ends.size, 32):
            chunk = ends[start : start + 32]
            frames, actions, target, last = self.batch(chunk)
            curves.append(
                scorer.curves(frames, actions[:, : self.config.history], target).cpu().numpy()
            )
            copy.append(dssim(last, target).cpu().numpy())
            prediction, _ = self.model(frames, actions)
            recorded_dssim.append(dssim(prediction, target).cpu().numpy())
            recorded.append(self.frames.steering[chunk + self.options.stride])
        self.model.train()
        return {
            "curves": np.concatenate(curves),
            "grid": grid_values,
            "copy_last": np.concatenate(copy),
            "predicted": np.concatenate(recorded_dssim),
            "recorded": np.concatenate(recorded),
            "log_index": self.frames.log_index[ends],
            "ends": ends,
        }

    def validate(self) -> dict[str, float]:
        held = self.held_back_curves(limit=256)
        scores = score_curves(held["curves"], held["grid"], held["recorded"])
        spread = held["curves"].max(axis=1) - held["curves"].min(axis=1)
        return {
            "val_dssim": float(held["predicted"].mean()),
            "val_copy_last_dssim": float(held["copy_last"].mean()),
            "val_dssim_spread": float(spread.mean()),
            "val_median_deviation": float(np.median(scores.deviation)) / self.scale.span,
            "val_p95_deviation": float(np.quantile(scores.deviation, 0.95)) / self.scale.span,
        }

    def state(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "critic": self.critic.state_dict(),
            "opt": self.opt.state_dict(),
            "opt_critic": self.opt_critic.state_dict(),
            "epoch": self.epoch,
            "history": self.history,
            "rng": self.rng.get_state(),
            "best": self.best,
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.critic.load_state_dict(state["critic"])
        self.opt.load_state_dict(state["opt"])
        self.opt_critic.load_state_dict(state["opt_critic"])
        self.epoch = int(state["epoch"])
        self.history = list(state["history"])
        self.rng.set_state(state["rng"])
        self.best = state.get("best")


def train_sfam(
    paths: list[Path], out: Path, options: SfamTrainOptions, drive: DriveOptions | None = None
) -> dict[str, Any]:
    """Both stages on nominal drives, calibration on their held-back part, the model file."""
    if options.epochs < 1 or options.adversarial_epochs < 0:
        raise UsageError("--epochs must be at least 1 and --adversarial-epochs at least 0")
    if options.stride < 0:
        raise UsageError("--stride must be at least 1, or 0 for a step of about --step-s")
    if not 0 < options.step_s <= 2:
        raise UsageError("--step-s must be more than 0 and at most 2 seconds")
    if options.lr_schedule not in SCHEDULES:
        raise UsageError(f"--lr-schedule must be one of {', '.join(SCHEDULES)}")
    if not options.command_gain > 0:
        raise UsageError("--command-gain must be more than 0")
    if join_process_group(options.device).distributed and options.adversarial_epochs:
        raise UsageError(
            "the adversarial stage runs in one process: start train sfam without torchrun, "
            "or with --adversarial-epochs 0"
        )
    config = SfamConfig.preset(options.preset)
    check_model_output(out)
    if options.init:  # refused before the logs are read, not after
        initial_weights(Path(options.init), config)
    frames = load_frames(paths, (config.width, config.height), options.held_back_fraction, drive)
    if options.stride == 0:  # one step of about step_s, whatever the camera's rate
        options = replace(options, stride=step_frames(options.step_s, frames.frame_interval_ns))
    trainer = SfamTrainer(frames, options)
    total = options.epochs + options.adversarial_epochs
    run_epochs(trainer, "sfam", total, out, frames, options, trainer.ranks)
    # Calibrated, and its quality measured, at the model's own interval only: the curves in
    # between would cost stride-1 times as much and are never read.
    held = trainer.held_back_curves(ends=trainer.calibration_ends())
    scores = score_curves(held["curves"], held["grid"], held["recorded"])
    step = float(held["grid"][1] - held["grid"][0])  # a curve's resolution: no threshold under it
    detection = held_back_detection(
        held["log_index"],
        scores.deviation,
        held["curves"],
        frames.frame_interval_ns * options.stride,
        options.false_alarms_per_hour,
        step,
        options.window,
        # Each score sits on the frame it predicts, one stride after its end.
        frames.camera_detail[held["ends"] + options.stride],
        reach=float(held["grid"][-1] - held["grid"][0]),
    )
    payload = model_payload(
        config=config.as_dict(),
        state_dict=trainer.model.cpu().state_dict(),
        scale=trainer.scale,
        grid_size=options.grid_size,
        frames=frames,
        image_size=[config.width, config.height],
        frame_interval_ns=frames.frame_interval_ns * options.stride,
        detection=detection,
        options=options,
        epochs=trainer.epoch,
        history=trainer.history,
        provenance={
            "training_sequences": int(trainer.train_ends.size),
            "held_back_sequences": int(trainer.val_ends.size),
            "best_epoch": trainer.best["epoch"] if trainer.best else trainer.epoch,
        },
        quality={
            "held_back_dssim": float(held["predicted"].mean()),
            "held_back_copy_last_dssim": float(held["copy_last"].mean()),
            "held_back_dssim_spread": float(
                (held["curves"].max(axis=1) - held["curves"].min(axis=1)).mean()
            ),
        },
    )
    finish(out, "sfam", payload, trainer.ranks)
    return payload
