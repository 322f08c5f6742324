"""Early stopping in the shared training loop: a stage ends after ``patience`` epochs without
a better held-back score, SFAM moves on to its adversarial stage, and a resumed run stops
where an uninterrupted one does."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
import torch

from anomon_forensics.errors import UsageError
from anomon_forensics.train.common import keep_if_best, resume_path
from anomon_forensics.train.loop import SingleStage, TrainOptions, epochs_without_gain, run_epochs
from anomon_forensics.train.progress import TrainingProgress


class ScriptedTrainer(SingleStage):
    """A trainer whose held-back score at each epoch is given in advance."""

    def __init__(self, scores: list[float]) -> None:
        self.scores = scores
        self.epoch = 0
        self.best: dict[str, Any] | None = None
        self.module = torch.nn.Linear(1, 1)
        self.ran: list[int] = []  # the epochs trained (0-based), in order
        self.used_best_epoch: int | None = None

    def batches_per_epoch(self) -> int:
        return 1

    def run_epoch(self, progress: TrainingProgress) -> dict[str, float]:
        self.ran.append(self.epoch)
        score = self.scores[self.epoch]
        self.epoch += 1
        self.best = keep_if_best(self.best, score, self.epoch, self.module)
        return {"val_median_deviation": score}

    def state(self) -> dict[str, Any]:
        return {"epoch": self.epoch, "best": self.best, "ran": self.ran}

    def restore(self, state: dict[str, Any]) -> None:
        self.epoch = int(state["epoch"])
        self.best = state["best"]
        self.ran = list(state["ran"])

    def use_best(self) -> None:
        self.used_best_epoch = self.best["epoch"] if self.best else None


class TwoStageTrainer(ScriptedTrainer):
    """Stage 1 for ``first`` epochs, then stage 2, as SFAM's trainer does."""

    def __init__(self, scores: list[float], first: int) -> None:
        super().__init__(scores)
        self.first = first

    def stage_start(self) -> int:
        return self.first if self.epoch >= self.first else 0

    def next_stage(self) -> bool:
        if self.epoch >= self.first:
            return False
        self.epoch = self.first
        return True


FRAMES: Any = SimpleNamespace(logs=[{"sha256": "0" * 64}])


def train(
    trainer: ScriptedTrainer, epochs: int, tmp_path: Path, patience: int, min_epochs: int = 3
) -> None:
    options = TrainOptions(epochs=epochs, patience=patience, min_epochs=min_epochs, quiet=True)
    run_epochs(trainer, "test", epochs, tmp_path / "m.pt", FRAMES, options)


def test_a_stage_stops_after_patience_epochs_without_gain(tmp_path: Path) -> None:
    trainer = ScriptedTrainer([1.0, 0.5, 0.6, 0.7, 0.4, 0.3])
    train(trainer, 6, tmp_path, patience=2)
    assert trainer.ran == [0, 1, 2, 3]  # epochs 3 and 4 did not beat epoch 2
    assert trainer.used_best_epoch == 2
    assert epochs_without_gain(trainer) == 2


def test_a_stage_runs_its_minimum_epochs_before_it_may_stop(tmp_path: Path) -> None:
    # A predictor that learns only in its 5th epoch: its first scores are noise about chance.
    scores = [0.50, 0.52, 0.51, 0.53, 0.07]
    hasty = ScriptedTrainer(scores)
    train(hasty, 5, tmp_path, patience=2, min_epochs=0)
    assert hasty.ran == [0, 1, 2]
    patient = ScriptedTrainer(scores)
    train(patient, 5, tmp_path, patience=2, min_epochs=5)
    assert patient.ran == [0, 1, 2, 3, 4]
    assert patient.used_best_epoch == 5


def test_patience_zero_runs_every_epoch(tmp_path: Path) -> None:
    trainer = ScriptedTrainer([1.0, 0.5, 0.6, 0.7, 0.4, 0.3])
    train(trainer, 6, tmp_path, patience=0)
    assert trainer.ran == [0, 1, 2, 3, 4, 5]
    assert trainer.used_best_epoch == 6


def test_a_stalled_first_stage_moves_on_to_the_second(tmp_path: Path) -> None:
    # Stage 1: epochs 0-4, stalls after epoch 1; stage 2: epochs 5-7, stalls after epoch 5.
    scores = [1.0, 0.5, 0.6, 0.7, 0.1, 0.4, 0.45, 0.46, 0.2]
    trainer = TwoStageTrainer(scores, first=5)
    train(trainer, 9, tmp_path, patience=2)
    assert trainer.ran == [0, 1, 2, 3, 5, 6, 7]
    assert trainer.used_best_epoch == 6  # epoch index 5 (score 0.4) is the 6th epoch


def test_a_resumed_run_stops_where_an_uninterrupted_one_does(tmp_path: Path) -> None:
    scores = [1.0, 0.5, 0.6, 0.7, 0.4]
    (tmp_path / "whole").mkdir()
    whole = ScriptedTrainer(scores)
    train(whole, 5, tmp_path / "whole", patience=2)
    # A run cut off after its fourth epoch leaves its resume file, which says it had stalled.
    out = tmp_path / "m.pt"
    options = TrainOptions(epochs=5, patience=2, quiet=True)
    run_epochs(ScriptedTrainer(scores), "test", 4, out, FRAMES, options)
    assert resume_path(out).is_file()
    resumed = ScriptedTrainer(scores)
    run_epochs(resumed, "test", 5, out, FRAMES, options)
    assert resumed.ran == whole.ran == [0, 1, 2, 3]


def test_the_early_stop_is_said_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    trainer = ScriptedTrainer([1.0, 1.1, 1.2, 0.5])
    options = TrainOptions(epochs=4, patience=2)
    run_epochs(trainer, "cfam", 4, tmp_path / "m.pt", FRAMES, options)
    err = capsys.readouterr().err
    assert err.count("no better held-back score in 2 epochs") == 1
    assert "ends early after epoch 3" in err


def test_a_negative_patience_is_refused(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="--patience"):
        train(ScriptedTrainer([1.0]), 1, tmp_path, patience=-1)
    with pytest.raises(UsageError, match="--min-epochs"):
        train(ScriptedTrainer([1.0]), 1, tmp_path, patience=2, min_epochs=-1)
