"""What one drive's analysis holds, handed from the pipeline to the report and to evaluate:
the aligned frame plan, every alarm channel, the incidents and their evidence."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .detection.channels import Channel, DetectionOptions, DeviationChannel, SensorChannel
from .detection.incidents import Incident
from .drive import DriveOptions, FramePlan
from .evidence import IncidentEvidence


@dataclass(frozen=True)
class AnalyzeOptions:
    """How ``analyze`` reads a drive (topics, field, time source), scores it and detects.
    ``slice_s``: where an executor can score parts of a log on several workers, a log
    longer than this is scored in slices of about this many seconds (None: in one piece)."""

    drive: DriveOptions = field(default_factory=DriveOptions)
    detection: DetectionOptions = field(default_factory=DetectionOptions)
    batch_size: int = 64
    slice_s: float | None = None


#: The share of a drive's camera frames the monitors must score for a "pass".
MIN_EXAMINED_SHARE = 0.8


@dataclass(frozen=True)
class Examination:
    """How much of the drive the monitors actually looked at."""

    #: Camera messages in the log, less those skipped on purpose to match the model's rate.
    camera_frames: int
    #: Frames at least one monitor scored.
    scored_frames: int
    #: What kept frames from being scored, one phrase each.
    losses: list[str]
    #: Frames where the vehicle stood still: nothing to judge, so not counted in
    #: ``camera_frames`` either.
    standing_frames: int = 0

    @property
    def share(self) -> float:
        return self.scored_frames / self.camera_frames if self.camera_frames else 0.0

    @property
    def enough(self) -> bool:
        return self.scored_frames > 0 and self.share >= MIN_EXAMINED_SHARE

    def sentence(self) -> str:
        text = (
            f"{self.scored_frames} of {self.camera_frames} camera frames examined "
            f"({100 * self.share:.1f} %; a pass needs {100 * MIN_EXAMINED_SHARE:.0f} %)"
        )
        text += f": {', '.join(self.losses)}" if self.losses else ""
        if self.standing_frames:
            text += f"; {self.standing_frames} more with the vehicle standing still, not judged"
        return text

    def as_dict(self) -> dict[str, object]:
        return {
            "camera_frames": self.camera_frames,
            "scored_frames": self.scored_frames,
            "share": round(self.share, 6),
            "required_share": MIN_EXAMINED_SHARE,
            "enough": self.enough,
            "losses": list(self.losses),
            "standing_frames": self.standing_frames,
            "text": self.sentence(),
        }


@dataclass
class Analysis:
    path: Path
    plan: FramePlan
    monitors: dict[str, DeviationChannel]
    incidents: list[Incident]
    #: The sensor-health channel (None: no monitor of this analysis has one).
    sensor: SensorChannel | None = None
    warnings: list[str] = field(default_factory=list)
    #: The frame interval the log was resampled to for the models (None: not resampled).
    resampled_to_ns: int | None = None
    #: Frames of the read log one SFAM step spans.
    sfam_stride: int = 1
    #: Seconds spent per stage: decode (reading and decoding frames), cfam, sfam, and
    #: evidence where it was gathered.
    timings: dict[str, float] = field(default_factory=dict)
    #: The figures' frames and predictions, by incident id.
    evidence: dict[int, IncidentEvidence] = field(default_factory=dict)
    #: Faults known to lie in the drive (from its simulator truth or labels file beside it),
    #: each with ``kind``, ``fault_class``, ``start_ns``, ``end_ns``; and which file said so.
    known_faults: list[dict[str, Any]] = field(default_factory=list)
    known_faults_source: str | None = None

    @property
    def frame_interval_ns(self) -> int:
        """The spacing of the scored frames: the resampled interval, else the log's own."""
        return self.resampled_to_ns or self.plan.quality.median_frame_interval_ns

    def channels(self) -> dict[str, Channel]:
        """Every channel that can raise an alarm: the monitors' deviations, then sensor."""
        out: dict[str, Channel] = dict(self.monitors)
        if self.sensor is not None:
            out["sensor"] = self.sensor
        return out

    @property
    def t_s(self) -> npt.NDArray[np.float64]:
        stamps = self.plan.stamp_ns
        return (stamps - stamps[0]) / 1e9 if stamps.size else np.zeros(0)

    def examination(self) -> Examination:
        """How many of the log's camera frames the monitors scored, and what lost the rest."""
        quality = self.plan.quality
        scored = np.zeros(len(self.plan), dtype=bool)
        for channel in self.monitors.values():
            scored |= channel.scored
        standing = int(self.plan.standing.sum())
        expected = max(quality.camera_messages - quality.resampled_away, len(self.plan))
        expected -= standing
        counts = (
            (quality.undecodable_frames, "undecodable"),
            (quality.duplicate_stamps, "dropped for a repeated stamp"),
            (quality.backwards_stamps, "dropped for a stamp going backwards"),
            (quality.frames_without_command, "without a steering command"),
        )
        losses = [f"{count} {what}" for count, what in counts if count]
        return Examination(expected, int(scored.sum()), losses, standing)

    def verdict(self) -> str:
        """``incident`` when one was found; else ``pass`` only when enough was examined,
        ``inconclusive`` when not: a drive nobody looked at is never called safe."""
        if self.incidents:
            return "incident"
        return "pass" if self.examination().enough else "inconclusive"
