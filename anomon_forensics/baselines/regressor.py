"""The steering-regressor baseline: a small CNN that predicts the command from one frame.

Trained by least squares on the same nominal frames as CFAM (same size, same augmentation);
its residual ``|u - f(x)|`` is the anomaly score, calibrated and triggered like CFAM's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from anomon_forensics.detection.calibrate import calibrate_monitor, stored_rule
from anomon_forensics.drive import DriveOptions, open_drive
from anomon_forensics.errors import UsageError
from anomon_forensics.models.checkpoint import check_model_output, load_model
from anomon_forensics.models.steering import SteeringScale
from anomon_forensics.scoring.images import images_to_tensor
from anomon_forensics.train.cfam import augment
from anomon_forensics.train.common import common_fields, keep_if_best, restore_best
from anomon_forensics.train.data import FrameSet, load_frames
from anomon_forensics.train.loop import SingleStage, TrainOptions, finish, run_epochs
from anomon_forensics.train.progress import TrainingProgress

SIZE = 128


class SteeringRegressor(nn.Module):
    """``(B, 3, 128, 128)`` frames in [0, 1] -> ``(B,)`` normalised commands."""

    def __init__(self, channels: tuple[int, ...] = (16, 32, 48, 64)) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        previous = 3
        for width in channels:  # 128 -> 64 -> 32 -> 16 -> 8
            layers += [nn.Conv2d(previous, width, 3, stride=2, padding=1), nn.ReLU()]
            previous = width
        self.features = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(previous * 8 * 8, 64), nn.ReLU())
        self.out = nn.Linear(64, 1)

    def forward(self, images: Tensor) -> Tensor:
        return self.out(self.head(self.features(images))).squeeze(1)


@dataclass(frozen=True)
class RegressorOptions(TrainOptions):
    pass


def _predict(model: SteeringRegressor, images: npt.NDArray[np.uint8]) -> npt.NDArray[np.float64]:
    """Normalised predictions ``(F,)`` for ``images (F, 128, 128, 3)``, in chunks."""
    model.eval()
    out = []
    with torch.inference_mode():
        for start in range(0, images.shape[0], 256):
            out.append(model(images_to_tensor(images[start : start + 256])).double().numpy())
    return np.concatenate(out) if out else np.zeros(0)


class RegressorTrainer(SingleStage):
    """Least squares on the training frames; the held-back frames pick the best epoch."""

    def __init__(self, frames: FrameSet, options: RegressorOptions) -> None:
        torch.manual_seed(options.seed)
        self.frames = frames
        self.options = options
        self.generator = torch.Generator().manual_seed(options.seed)
        self.train = np.flatnonzero(~frames.held_back)
        self.held = np.flatnonzero(frames.held_back)
        if self.train.size < 2 or self.held.size < 2:
            raise UsageError("too few frames to train the steering regressor")
        self.scale = SteeringScale.fit(frames.steering[self.train])
        self.target = self.scale.normalise(torch.from_numpy(frames.steering).float())
        self.model = SteeringRegressor()
        self.optimiser = torch.optim.Adam(self.model.parameters(), lr=options.lr)
        self.epoch = 0
        self.history: list[dict[str, float]] = []
        self.best: dict[str, Any] | None = None

    def batches_per_epoch(self) -> int:
        return int(np.ceil(self.train.size / self.options.batch_size))

    def run_epoch(self, progress: TrainingProgress) -> dict[str, float]:
        self.model.train()
        order = np.random.default_rng(self.options.seed + self.epoch).permutation(self.train)
        total = 0.0
        for start in range(0, order.size, self.options.batch_size):
            index = order[start : start + self.options.batch_size]
            x = augment(images_to_tensor(self.frames.images[index]), self.generator)
            loss = F.mse_loss(self.model(x), self.target[index])
            self.optimiser.zero_grad(set_to_none=True)
            loss.backward()
            self.optimiser.step()
            total += float(loss.detach())
            progress.step({"loss": float(loss.detach())})
        held = self.held
        predicted = _predict(self.model, self.frames.images[held])
        residual = np.abs(predicted - self.target[held].double().numpy())
        self.epoch += 1
        summary = {
            "loss": total / self.batches_per_epoch(),
            "val_median_deviation": float(np.median(residual)) / 2,  # share of the range
        }
        self.history.append(summary)
        self.best = keep_if_best(self.best, summary["val_median_deviation"], self.epoch, self.model)
        return summary

    def state(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optimiser": self.optimiser.state_dict(),
            "epoch": self.epoch,
            "history": self.history,
            "best": self.best,
            "generator": self.generator.get_state(),
        }

    def restore(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.epoch = int(state["epoch"])
        self.history = list(state["history"])
        self.best = state.get("best")
        self.generator.set_state(state["generator"])

    def use_best(self) -> None:
        restore_best(self.best, self.model)


def train_regressor(
    paths: list[Path], out: Path, options: RegressorOptions, drive: DriveOptions | None = None
) -> dict[str, Any]:
    """Train on the training part of ``paths``, calibrate on the held-back part, save."""
    if options.epochs < 1:
        raise UsageError("--epochs must be at least 1")
    check_model_output(out)
    frames = load_frames(
        paths, (SIZE, SIZE), options.held_back_fraction, drive, camera_detail=False
    )
    trainer = RegressorTrainer(frames, options)
    run_epochs(trainer, "regressor", options.epochs, out, frames, options)
    model, scale, held, history = trainer.model, trainer.scale, trainer.held, trainer.history
    predicted = scale.low + (_predict(model, frames.images[held]) + 1) / 2 * scale.span
    residual = np.abs(frames.steering[held] - predicted)
    detection = calibrate_monitor(
        [residual[frames.log_index[held] == log] for log in np.unique(frames.log_index[held])],
        None,
        frames.frame_interval_ns,
        options.false_alarms_per_hour,
        window=options.window,
    )
    payload = common_fields(
        frames,
        detection,
        options,
        image_size=[SIZE, SIZE],
        frame_interval_ns=frames.frame_interval_ns,
        steering={"low": scale.low, "high": scale.high},
    )
    payload["state_dict"] = model.state_dict()
    payload["provenance"]["history"] = history
    finish(out, "regressor", payload)
    return payload


class RegressorMonitor:
    """A trained steering regressor; ``score_drive(path)`` gives per-frame residuals."""

    name = "regressor"

    def __init__(self, record: dict[str, Any]) -> None:
        self.record = record
        self.model = SteeringRegressor()
        self.model.load_state_dict(record["state_dict"])
        self.scale = SteeringScale(
            float(record["steering"]["low"]), float(record["steering"]["high"])
        )
        self.frame_interval_ns = int(record["frame_interval_ns"])
        self.rule = stored_rule(record)

    @classmethod
    def load(cls, path: Path) -> RegressorMonitor:
        return cls(load_model(path, "regressor"))

    def predict(self, images: npt.NDArray[np.uint8]) -> npt.NDArray[np.float64]:
        """Predicted commands ``(F,)`` in recorded units for ``images (F, 128, 128, 3)``."""
        return self.scale.low + (_predict(self.model, images) + 1) / 2 * self.scale.span

    def score(
        self, images: npt.NDArray[np.uint8], steering: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        return np.abs(steering - self.predict(images))

    def score_drive(
        self, path: Path, drive: DriveOptions | None = None
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """Frame stamps ``(F,)`` of the log and the residual on each."""
        with open_drive(path, drive) as opened:
            stamps, scores = [], []
            for batch in opened.batches((SIZE, SIZE), 256):
                stamps.append(batch.stamp_ns)
                scores.append(self.score(batch.images, batch.steering))
        if not scores:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        return np.concatenate(stamps), np.concatenate(scores)
