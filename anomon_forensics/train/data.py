"""Training frames read from nominal drives, split by time into training and held-back parts."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.drive import DriveOptions, open_drive
from anomon_forensics.errors import UsageError
from anomon_forensics.hashing import path_sha256


@dataclass
class FrameSet:
    """Frames of one or more drives in time order per drive.

    ``images: (F, H, W, 3)`` uint8 RGB; ``steering``, ``steering_next``: ``(F,)``;
    ``camera_detail: (F,)`` each held-back frame's fine detail at the camera's size (for the
    sensor channel's calibration, ``ingest.decode.scene_detail``; NaN on training frames, and
    on every frame where it was not asked for);
    ``log_index``: ``(F,)`` which input log each frame came from; ``held_back``: ``(F,)`` True
    for the last part of every log (the validation and calibration frames).
    """

    images: npt.NDArray[np.uint8]
    camera_detail: npt.NDArray[np.float64]
    steering: npt.NDArray[np.float64]
    steering_next: npt.NDArray[np.float64]
    stamp_ns: npt.NDArray[np.int64]
    log_index: npt.NDArray[np.int64]
    held_back: npt.NDArray[np.bool_]
    after_gap: npt.NDArray[np.bool_]
    frame_interval_ns: int
    logs: list[dict[str, Any]]
    #: ``(F,)`` the vehicle's speed at each frame (NaN where its log gives none).
    speed: npt.NDArray[np.float64] | None = None

    def __len__(self) -> int:
        return int(self.steering.size)


def load_frames(
    paths: list[Path],
    size: tuple[int, int],
    held_back_fraction: float = 0.2,
    drive: DriveOptions | None = None,
    camera_detail: bool = True,
) -> FrameSet:
    """Decode every aligned frame of ``paths`` at ``size = (width, height)``.

    Frames without a command are dropped. The last ``held_back_fraction`` of each drive (by
    time) is marked held back, so validation never sees frames next to training ones. With
    ``camera_detail``, the held-back frames' detail is measured (only calibration reads it).
    """
    if not paths:
        raise UsageError("give at least one log to train on")
    if not 0.0 < held_back_fraction < 1.0:
        raise UsageError("the held-back fraction must be between 0 and 1")
    parts: dict[str, list[Any]] = {
        k: []
        for k in (
            "images",
            "camera_detail",
            "steering",
            "steering_next",
            "stamp_ns",
            "log_index",
            "held_back",
            "after_gap",
            "speed",
        )
    }
    intervals = []
    logs = []
    for index, path in enumerate(paths):
        with open_drive(path, drive) as opened:
            plan = opened.plan
            position = np.linspace(0.0, 1.0, len(plan), endpoint=False)
            held_back = position >= 1.0 - held_back_fraction
            first_held = int(np.argmax(held_back)) if held_back.any() else len(plan)
            images = np.empty((len(plan), size[1], size[0], 3), dtype=np.uint8)
            detail = np.full(len(plan), np.nan)
            decoded = np.zeros(len(plan), dtype=bool)
            batches = opened.batches(
                size=size, batch_size=128, detail=camera_detail, detail_from=first_held
            )
            for batch in batches:
                images[batch.index] = batch.images
                detail[batch.index] = batch.detail
                decoded[batch.index] = True
            # A standing vehicle's frames teach nothing of steering: left out, and the
            # first frame after a stand starts a new sequence as after a gap.
            standing = plan.standing
            keep = decoded & np.isfinite(plan.steering) & ~standing
            after_gap = plan.after_gap | np.r_[False, standing][: len(plan)]
            parts["images"].append(images[keep])
            parts["camera_detail"].append(detail[keep])
            parts["steering"].append(plan.steering[keep])
            parts["steering_next"].append(plan.steering_next[keep])
            parts["stamp_ns"].append(plan.stamp_ns[keep])
            parts["log_index"].append(np.full(int(keep.sum()), index, dtype=np.int64))
            parts["held_back"].append(held_back[keep])
            parts["after_gap"].append(after_gap[keep])
            speed = plan.speed if plan.speed is not None else np.full(len(plan), np.nan)
            parts["speed"].append(speed[keep])
            intervals.append(plan.quality.median_frame_interval_ns)
            logs.append(
                {
                    "path": str(path),
                    "sha256": path_sha256(path),
                    "frames": int(keep.sum()),
                    "camera_topic": plan.selection.camera_topic,
                    "steering_topic": plan.selection.steering_topic,
                    "steering_field": plan.selection.steering_field,
                }
            )
    frames = FrameSet(
        images=np.concatenate(parts["images"]),
        camera_detail=np.concatenate(parts["camera_detail"]),
        steering=np.concatenate(parts["steering"]),
        steering_next=np.concatenate(parts["steering_next"]),
        stamp_ns=np.concatenate(parts["stamp_ns"]),
        log_index=np.concatenate(parts["log_index"]),
        held_back=np.concatenate(parts["held_back"]),
        after_gap=np.concatenate(parts["after_gap"]),
        frame_interval_ns=int(np.median(intervals)),
        logs=logs,
        speed=np.concatenate(parts["speed"]),
    )
    if (~frames.held_back).sum() < 8 or frames.held_back.sum() < 4:
        raise UsageError(f"too few frames with a steering command to train on ({len(frames)})")
    return frames
