"""The training skeleton every monitor and baseline plugs its epoch into: resume from the
last finished epoch, run the epochs with a progress bar, keep the best epoch, write the
model file atomically and remove the resume file."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import torch

from anomon_forensics.errors import UsageError
from anomon_forensics.models.checkpoint import save_model

from .common import fingerprint, load_resume, resume_path
from .data import FrameSet
from .distributed import Ranks
from .progress import TrainingProgress


@dataclass(frozen=True)
class TrainOptions:
    """What every training run takes; each trainer's options add their own fields."""

    epochs: int = 5
    batch_size: int = 64
    lr: float = 1e-3
    seed: int = 0
    device: str = "cpu"
    #: The last share of each drive (by time) held back for validation and calibration.
    held_back_fraction: float = 0.2
    false_alarms_per_hour: float = 1.0
    #: ``n`` of the k-of-n rule calibrated beside CUSUM.
    window: int = 10
    #: Stop once this many epochs in a row bring no better held-back median deviation
    #: (0: run every epoch) ...
    patience: int = 2
    #: ... but never before this many epochs of a stage: a predictor's first epochs can
    #: ignore the command, and their scores are then noise around chance.
    min_epochs: int = 3
    quiet: bool = False


class EpochTrainer(Protocol):
    """One training run's networks, optimisers and data."""

    epoch: int
    #: The best epoch so far: ``{"score", "epoch", "weights"}`` (None before any).
    best: dict[str, Any] | None

    def batches_per_epoch(self) -> int: ...

    def run_epoch(self, progress: TrainingProgress) -> dict[str, float]:
        """Train one epoch, validate on the held-back frames, note the best epoch; returns
        the epoch's summary (losses and validation figures)."""
        ...

    def state(self) -> dict[str, Any]: ...

    def restore(self, state: dict[str, Any]) -> None: ...

    def use_best(self) -> None:
        """Load the weights of the best epoch."""
        ...

    def stage_start(self) -> int:
        """How many epochs came before the current training stage."""
        ...

    def next_stage(self) -> bool:
        """Skip the rest of the current stage; False when it is the last one."""
        ...


class SingleStage:
    """For trainers of one stage: early stopping ends the run."""

    def stage_start(self) -> int:
        return 0

    def next_stage(self) -> bool:
        return False


def epochs_without_gain(trainer: EpochTrainer) -> int:
    """Epochs of the current stage since the held-back score last improved."""
    best = trainer.best["epoch"] if trainer.best is not None else 0
    return trainer.epoch - max(best, trainer.stage_start())


def stalled(trainer: EpochTrainer, options: TrainOptions) -> bool:
    """Whether the current stage ends early (see ``TrainOptions.patience``)."""
    if options.patience == 0 or trainer.epoch - trainer.stage_start() < options.min_epochs:
        return False
    return epochs_without_gain(trainer) >= options.patience


def run_epochs(
    trainer: EpochTrainer,
    name: str,
    epochs: int,
    out: Path,
    frames: FrameSet,
    options: TrainOptions,
    ranks: Ranks | None = None,
) -> None:
    """Train ``trainer`` up to ``epochs``, resuming from ``OUT.resume.pt`` when it belongs
    to the same logs and options, saving it after every epoch; then keep the best epoch.
    A stage ends early after ``options.patience`` epochs without a better held-back score,
    once it has run ``options.min_epochs`` (checked before each epoch, so a resumed run stops
    where an uninterrupted one would).
    Of several ranks, only the first prints and saves."""
    if options.patience < 0 or options.min_epochs < 0:
        raise UsageError("--patience and --min-epochs must be 0 or more")
    ranks = ranks or Ranks()
    device = torch.device(ranks.device(options.device))
    resume, expected = resume_path(out), fingerprint(frames, options)
    state = load_resume(out, expected, device)
    if state is not None:
        trainer.restore(state)
    quiet = options.quiet or not ranks.main
    with TrainingProgress(name, epochs, trainer.batches_per_epoch(), quiet) as bar:
        while trainer.epoch < epochs:
            if stalled(trainer, options):
                bar.stopped(trainer.epoch, options.patience)
                if not trainer.next_stage():
                    break
                continue
            summary = trainer.run_epoch(bar)
            bar.epoch(trainer.epoch, summary)
            if ranks.main:
                torch.save({**trainer.state(), "fingerprint": expected}, resume)
    trainer.use_best()


def finish(out: Path, kind: str, payload: dict[str, Any], ranks: Ranks | None = None) -> None:
    """Write the model file atomically and remove the run's resume file (of several ranks,
    the first does, and the others wait for it)."""
    ranks = ranks or Ranks()
    if ranks.main:
        save_model(out, kind, payload)
        resume_path(out).unlink(missing_ok=True)
    if ranks.distributed:
        torch.distributed.barrier()
