"""The steering-regressor baseline: a small CNN that predicts the command from one frame.

Trained by least squares on the same nominal frames as CFAM (same size, same augmentation);
its residual ``|u - f(x)|`` is the anomaly score, calibrated and triggered like CFAM's.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from anomon_forensics import __version__
from anomon_forensics.detect import calibrate_monitor, legacy_fields, stored_rule
from anomon_forensics.drive import open_drive
from anomon_forensics.errors import UsageError
from anomon_forensics.models.checkpoint import load_model, save_model
from anomon_forensics.models.steering import SteeringScale
from anomon_forensics.scoring.energy import images_to_tensor
from anomon_forensics.train.cfam import augment
from anomon_forensics.train.data import load_frames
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
class RegressorOptions:
    epochs: int = 5
    batch_size: int = 64
    lr: float = 1e-3
    seed: int = 0
    held_back_fraction: float = 0.2
    false_alarms_per_hour: float = 1.0
    window: int = 10
    quiet: bool = False


def _predict(model: SteeringRegressor, images: npt.NDArray[np.uint8]) -> npt.NDArray[np.float64]:
    """Normalised predictions ``(F,)`` for ``images (F, 128, 128, 3)``, in chunks."""
    model.eval()
    out = []
    with torch.inference_mode():
        for start in range(0, images.shape[0], 256):
            out.append(model(images_to_tensor(images[start : start + 256])).double().numpy())
    return np.concatenate(out) if out else np.zeros(0)


def train_regressor(
    paths: list[Path], out: Path, options: RegressorOptions, **drive: Any
) -> dict[str, Any]:
    """Train on the training part of ``paths``, calibrate on the held-back part, save."""
    if options.epochs < 1:
        raise UsageError("--epochs must be at least 1")
    frames = load_frames(paths, (SIZE, SIZE), options.held_back_fraction, **drive)
    torch.manual_seed(options.seed)
    generator = torch.Generator().manual_seed(options.seed)
    train = np.flatnonzero(~frames.held_back)
    held = np.flatnonzero(frames.held_back)
    if train.size < 2 or held.size < 2:
        raise UsageError("too few frames to train the steering regressor")
    scale = SteeringScale.fit(frames.steering[train])
    target = scale.normalise(torch.from_numpy(frames.steering).float())
    model = SteeringRegressor()
    optimiser = torch.optim.Adam(model.parameters(), lr=options.lr)
    rng = np.random.default_rng(options.seed)
    batches = int(np.ceil(train.size / options.batch_size))
    history = []
    with TrainingProgress("regressor", options.epochs, batches, options.quiet) as bar:
        for epoch in range(options.epochs):
            model.train()
            order = rng.permutation(train)
            total = 0.0
            for start in range(0, order.size, options.batch_size):
                index = order[start : start + options.batch_size]
                x = augment(images_to_tensor(frames.images[index]), generator)
                loss = F.mse_loss(model(x), target[index])
                optimiser.zero_grad(set_to_none=True)
                loss.backward()
                optimiser.step()
                total += float(loss.detach())
                bar.step({"loss": float(loss.detach())})
            residual = np.abs(_predict(model, frames.images[held]) - target[held].double().numpy())
            summary = {
                "loss": total / batches,
                "val_median_deviation": float(np.median(residual)) / 2,  # share of the range
            }
            history.append(summary)
            bar.epoch(epoch + 1, summary)
    predicted = scale.low + (_predict(model, frames.images[held]) + 1) / 2 * scale.span
    residual = np.abs(frames.steering[held] - predicted)
    detection = calibrate_monitor(
        [residual[frames.log_index[held] == log] for log in np.unique(frames.log_index[held])],
        None,
        frames.frame_interval_ns,
        options.false_alarms_per_hour,
        window=options.window,
    )
    payload = {
        "tool_version": __version__,
        "state_dict": model.state_dict(),
        "steering": {
            "low": scale.low,
            "high": scale.high,
            "field": frames.logs[0]["steering_field"],
        },
        "image_size": [SIZE, SIZE],
        "frame_interval_ns": frames.frame_interval_ns,
        **legacy_fields(detection),
        "detection": detection,
        "provenance": {"logs": frames.logs, "options": asdict(options), "history": history},
    }
    save_model(out, "regressor", payload)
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
        self, path: Path, **drive: Any
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """Frame stamps ``(F,)`` of the log and the residual on each."""
        with open_drive(path, **drive) as opened:
            stamps, scores = [], []
            for batch in opened.batches((SIZE, SIZE), 256):
                stamps.append(batch.stamp_ns)
                scores.append(self.score(batch.images, batch.steering))
        if not scores:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        return np.concatenate(stamps), np.concatenate(scores)
