"""The image-motion baseline: does the camera turn the way the command says?

The horizontal shift between frames ``t - s`` and ``t`` (OpenCV phase correlation over the
band around the horizon, where yaw moves the whole picture and forward motion little) is
regressed on the command at ``t`` by least squares over nominal drives; the residual
``|u_t - (a * shift + b)|`` is the anomaly score, on the same frame SFAM scores.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from anomon_forensics.detection.calibrate import calibrate_monitor, stored_rule
from anomon_forensics.drive import DriveOptions, open_drive
from anomon_forensics.errors import UsageError
from anomon_forensics.models.checkpoint import check_model_output, load_model
from anomon_forensics.train.common import common_fields
from anomon_forensics.train.data import load_frames
from anomon_forensics.train.loop import finish

#: Rows of the frame (as shares of its height) that phase correlation looks at.
BAND = (0.2, 0.65)
SIZE = (160, 120)


def horizontal_shifts(images: npt.NDArray[np.uint8], stride: int) -> npt.NDArray[np.float64]:
    """``images (F, H, W, 3)`` -> ``(F,)`` pixel shift from frame ``t - stride`` to ``t``
    (positive: the scene moved right, the camera turned left); NaN for the first frames."""
    frames, height = images.shape[0], images.shape[1]
    top, bottom = int(BAND[0] * height), int(BAND[1] * height)
    gray = [
        cv2.cvtColor(image[top:bottom], cv2.COLOR_RGB2GRAY).astype(np.float32) for image in images
    ]
    window = cv2.createHanningWindow((images.shape[2], bottom - top), cv2.CV_32F)
    shifts = np.full(frames, np.nan)
    for t in range(stride, frames):
        (dx, _), _ = cv2.phaseCorrelate(gray[t - stride], gray[t], window)
        shifts[t] = dx
    return shifts


@dataclass(frozen=True)
class MotionOptions:
    #: Frames between the two images compared (4 at 20 Hz: SFAM's 0.2 s).
    stride: int = 4
    held_back_fraction: float = 0.2
    false_alarms_per_hour: float = 1.0
    window: int = 10
    seed: int = 0


def _drive_shifts(
    images: npt.NDArray[np.uint8], log_index: npt.NDArray[np.int64], stride: int
) -> npt.NDArray[np.float64]:
    shifts = np.full(log_index.size, np.nan)
    for log in np.unique(log_index):
        rows = np.flatnonzero(log_index == log)
        shifts[rows] = horizontal_shifts(images[rows], stride)
    return shifts


def train_motion(
    paths: list[Path], out: Path, options: MotionOptions, drive: DriveOptions | None = None
) -> dict[str, Any]:
    """Fit ``u = a * shift + b`` on the training part, calibrate on the held-back part."""
    if options.stride < 1:
        raise UsageError("--stride must be at least 1")
    check_model_output(out)
    frames = load_frames(paths, SIZE, options.held_back_fraction, drive, camera_detail=False)
    shifts = _drive_shifts(frames.images, frames.log_index, options.stride)
    ok = np.isfinite(shifts) & np.isfinite(frames.steering)
    fit = ok & ~frames.held_back
    if fit.sum() < 10:
        raise UsageError("too few frames to fit the image-motion baseline")
    slope, intercept = np.polyfit(shifts[fit], frames.steering[fit], 1)
    residual = np.abs(frames.steering - (slope * shifts + intercept))  # NaN where unscored
    logs = np.unique(frames.log_index)
    detection = calibrate_monitor(
        [residual[frames.held_back & (frames.log_index == log)] for log in logs],
        None,
        frames.frame_interval_ns,
        options.false_alarms_per_hour,
        window=options.window,
    )
    payload = common_fields(
        frames,
        detection,
        options,
        image_size=list(SIZE),
        frame_interval_ns=frames.frame_interval_ns,
        steering={},
    )
    payload.update(
        slope=float(slope), intercept=float(intercept), stride=options.stride, band=list(BAND)
    )
    finish(out, "motion", payload)
    return payload


class MotionMonitor:
    """A fitted image-motion baseline; ``score_drive(path)`` gives per-frame residuals."""

    name = "motion"

    def __init__(self, record: dict[str, Any]) -> None:
        self.record = record
        self.slope = float(record["slope"])
        self.intercept = float(record["intercept"])
        self.stride = int(record["stride"])
        self.frame_interval_ns = int(record["frame_interval_ns"])
        self.rule = stored_rule(record)

    @classmethod
    def load(cls, path: Path) -> MotionMonitor:
        return cls(load_model(path, "motion"))

    def score(
        self, images: npt.NDArray[np.uint8], steering: npt.NDArray[np.float64]
    ) -> npt.NDArray[np.float64]:
        """``images (F, 120, 160, 3)`` of one drive in order, ``steering (F,)`` ->
        ``(F,)`` residuals (NaN where there is no earlier frame or command)."""
        shifts = horizontal_shifts(images, self.stride)
        return np.abs(steering - (self.slope * shifts + self.intercept))

    def score_drive(
        self, path: Path, drive: DriveOptions | None = None
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """Frame stamps ``(F,)`` of the log and the residual on each."""
        with open_drive(path, drive) as opened:
            median = opened.plan.quality.median_frame_interval_ns
            if median and abs(median - self.frame_interval_ns) > 0.25 * self.frame_interval_ns:
                raise UsageError(
                    f"{path}: camera frames are {median / 1e6:.0f} ms apart, but the motion "
                    f"baseline was fitted at {self.frame_interval_ns / 1e6:.0f} ms"
                )
            images = np.concatenate([b.images for b in opened.batches(SIZE, 256)])
            return opened.plan.stamp_ns, self.score(images, opened.plan.steering)
