"""Incidents: the stretches of a drive where any channel's trigger fired."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.times import utc_iso

from .channels import Channel
from .triggers import alarm_runs


@dataclass
class Incident:
    id: int
    monitors: list[str]
    start_index: int
    end_index: int
    start_ns: int
    end_ns: int
    start_s: float
    end_s: float
    peak_deviation: float
    peak_by_monitor: dict[str, float]
    #: Per monitor, the share of the incident's frames that steer beyond the range it was
    #: trained on (``coverage.py``; only monitors with any).
    beyond_training_range: dict[str, float] = field(default_factory=dict)

    @property
    def frames(self) -> int:
        return self.end_index - self.start_index + 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "monitors": self.monitors,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "start_utc": utc_iso(self.start_ns),
            "end_utc": utc_iso(self.end_ns),
            "start_s": round(self.start_s, 6),
            "end_s": round(self.end_s, 6),
            "duration_s": round(self.end_s - self.start_s, 6),
            "peak_deviation": round(self.peak_deviation, 6),
            "peak_deviation_by_monitor": {k: round(v, 6) for k, v in self.peak_by_monitor.items()},
            "frames": self.frames,
            "beyond_training_range": {
                k: round(v, 4) for k, v in self.beyond_training_range.items()
            },
        }


def find_incidents(
    channels: Mapping[str, Channel], stamp_ns: npt.NDArray[np.int64]
) -> list[Incident]:
    """Maximal runs of triggered frames, per channel, merged across channels where they
    overlap or touch. A run starts where the evidence behind its alarm began
    (``TriggerRule.onset``). ``stamp_ns (F,)``: the frames' stamps."""
    intervals = [
        (start, end, name)
        for name, channel in channels.items()
        for start, end in alarm_runs(channel.trigger, channel.onset)
    ]
    intervals.sort()
    merged: list[list[Any]] = []
    for start, end, name in intervals:
        if merged and start <= merged[-1][1] + 1:
            merged[-1][1] = max(merged[-1][1], end)
            merged[-1][2].add(name)
        else:
            merged.append([start, end, {name}])
    t0 = int(stamp_ns[0]) if stamp_ns.size else 0
    incidents = []
    for number, (start, end, names) in enumerate(merged, start=1):
        peaks = {
            name: float(np.nanmax(channels[name].deviation[start : end + 1]))
            for name in sorted(names)
        }
        incidents.append(
            Incident(
                id=number,
                monitors=sorted(names),
                start_index=int(start),
                end_index=int(end),
                start_ns=int(stamp_ns[start]),
                end_ns=int(stamp_ns[end]),
                start_s=(int(stamp_ns[start]) - t0) / 1e9,
                end_s=(int(stamp_ns[end]) - t0) / 1e9,
                peak_deviation=max(peaks.values()),
                peak_by_monitor=peaks,
            )
        )
    return incidents
