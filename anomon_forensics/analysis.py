"""What one drive's analysis holds, handed from the pipeline to the report and to evaluate:
the aligned frame plan, every alarm channel, the incidents and their evidence."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from .detection.channels import Channel, DetectionOptions, DeviationChannel, SensorChannel
from .detection.incidents import Incident
from .drive import DriveOptions, FramePlan
from .evidence import IncidentEvidence


@dataclass(frozen=True)
class AnalyzeOptions:
    """How ``analyze`` reads a drive (topics, field, time source), scores it and detects."""

    drive: DriveOptions = field(default_factory=DriveOptions)
    detection: DetectionOptions = field(default_factory=DetectionOptions)
    batch_size: int = 64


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
