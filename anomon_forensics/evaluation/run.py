"""Score every drive of an evaluation set with the monitors and the baselines.

A drive belongs to the set when its simulator truth (``<log>.truth.json``) lies beside it.
CFAM and SFAM are scored by the same pass ``analyze`` makes; the baselines read the drive
again and their scores are placed on the analysis frames by stamp.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.analysis import Analysis, AnalyzeOptions
from anomon_forensics.detection.channels import Channel, DeviationChannel, paper_rule_channels
from anomon_forensics.detection.coverage import beyond_range
from anomon_forensics.detection.triggers import TriggerRule, alarm_runs
from anomon_forensics.errors import UsageError
from anomon_forensics.monitors import Baseline, trigger
from anomon_forensics.pipeline import analyze_drive
from anomon_forensics.scoring.dssim import SfamMonitor
from anomon_forensics.scoring.energy import CfamMonitor

from .labels import labels_path, read_labels, read_truth, truth_path

#: Besides each channel's own rule, ``evaluate`` scores the paper's rule under this name.
KOFN_SUFFIX = " (k-of-n)"


@dataclass
class ChannelScores:
    """One channel on one drive under one rule: ``deviation (F,)`` the score its rule triggers
    on (a CFAM deviation on its command scale, a sensor score; NaN: not scored), which
    frames are over its threshold and when it is triggered, both ``(F,)``, and the alarms it
    raised as ``(first, last)`` frame indices (its incidents, ``detection.triggers.alarm_runs``).
    ``rule``: the one rule behind the trigger (None for the sensor channel, whose parts each
    have their own)."""

    deviation: npt.NDArray[np.float64]
    anomalous: npt.NDArray[np.bool_]
    trigger: npt.NDArray[np.bool_]
    runs: list[tuple[int, int]]
    rule: TriggerRule | None = None
    #: ``(F,)`` frames that steer beyond the monitor's training range (``detection.coverage``;
    #: None for the sensor channel and the baselines).
    beyond: npt.NDArray[np.bool_] | None = None

    @property
    def alarms(self) -> int:
        return len(self.runs)

    def fired_at(self, run: tuple[int, int]) -> int:
        """The first triggered frame of one of the alarms (``run`` reaches back to its evidence)."""
        first, last = run
        return first + int(np.argmax(self.trigger[first : last + 1]))

    @classmethod
    def of(cls, deviation: npt.NDArray[np.float64], rule: TriggerRule) -> ChannelScores:
        fired = rule.fires(deviation)
        runs = alarm_runs(fired, partial(rule.onset, deviation))
        return cls(deviation, rule.anomalous(deviation), fired, runs, rule)

    @classmethod
    def of_channel(cls, channel: Channel) -> ChannelScores:
        fired = channel.trigger
        runs = alarm_runs(fired, channel.onset)
        rule = channel.rule if isinstance(channel, DeviationChannel) else None
        return cls(channel.score, channel.anomalous, fired, runs, rule)


@dataclass
class ScoredDrive:
    path: Path
    scenario: str
    #: The truth's fault intervals: ``kind``, ``fault_class``, ``start_ns``, ``end_ns``, ...
    faults: list[dict[str, Any]]
    stamp_ns: npt.NDArray[np.int64]
    scores: dict[str, ChannelScores] = field(default_factory=dict)
    #: The analysis's incidents (every channel's alarms merged, as the report shows them), as
    #: ``(first, last)`` frame indices.
    incidents: list[tuple[int, int]] = field(default_factory=list)
    #: Seconds of the drive the vehicle stood still: no channel judges them, and they are
    #: no driving for a rate of false alarms per hour.
    standing_s: float = 0.0

    @property
    def seconds(self) -> float:
        """The driving the drive holds: its span, less the time the vehicle stood."""
        if self.stamp_ns.size < 2:
            return 0.0
        return max(0.0, float(self.stamp_ns[-1] - self.stamp_ns[0]) / 1e9 - self.standing_s)

    def in_window(self, fault: dict[str, Any]) -> npt.NDArray[np.bool_]:
        return (self.stamp_ns >= int(fault["start_ns"])) & (self.stamp_ns < int(fault["end_ns"]))


@dataclass
class EvaluationSet:
    drives: list[ScoredDrive]
    monitors: list[str]
    skipped: list[str] = field(default_factory=list)

    @property
    def nominal(self) -> list[ScoredDrive]:
        return [d for d in self.drives if d.scenario == "nominal"]

    def nominal_scores(self, monitor: str) -> npt.NDArray[np.float64]:
        """``(V,)`` every scored frame's deviation on the nominal drives: the ROC negatives."""
        values = [d.scores[monitor].deviation for d in self.nominal]
        joined = np.concatenate(values) if values else np.zeros(0)
        return joined[np.isfinite(joined)]

    def fault_scores(self, monitor: str, kind: str) -> npt.NDArray[np.float64]:
        """``(P,)`` the scored frames' deviations inside the windows of faults of ``kind``."""
        values = [
            d.scores[monitor].deviation[d.in_window(f)]
            for d in self.drives
            for f in d.faults
            if f["kind"] == kind
        ]
        joined = np.concatenate(values) if values else np.zeros(0)
        return joined[np.isfinite(joined)]


def _on_frames(
    frame_ns: npt.NDArray[np.int64],
    stamp_ns: npt.NDArray[np.int64],
    values: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """``values`` at ``stamp_ns`` placed on the frames ``frame_ns`` with the same stamp."""
    out = np.full(frame_ns.size, np.nan)
    if stamp_ns.size == 0:
        return out
    position = np.clip(np.searchsorted(stamp_ns, frame_ns), 0, stamp_ns.size - 1)
    same = stamp_ns[position] == frame_ns
    out[same] = values[position[same]]
    return out


def evaluate_drives(
    logs: list[Path],
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    baselines: list[Baseline],
    options: AnalyzeOptions | None = None,
    echo: Callable[[str], None] = print,
) -> EvaluationSet:
    """Score every log that has a simulator truth or a labels file (``labels.py``) beside it;
    the others are listed in ``skipped``."""
    options = options or AnalyzeOptions()

    def known(log: Path) -> bool:
        return truth_path(log).is_file() or labels_path(log) is not None

    with_truth = [log for log in logs if known(log)]
    skipped = [str(log) for log in logs if not known(log)]
    if not with_truth:
        raise UsageError(
            "none of the drives has a .truth.json or .labels.csv/.labels.json beside it; "
            "nothing to evaluate"
        )
    drives = []
    for number, log in enumerate(with_truth, start=1):
        labels = None if truth_path(log).is_file() else labels_path(log)
        truth = read_truth(log) if labels is None else None
        analysis = analyze_drive(log, cfam, sfam, options)
        stamps = analysis.plan.stamp_ns
        if labels is not None:
            faults = read_labels(labels, int(stamps[0]) if stamps.size else 0)
            scenario = "labelled" if faults else "nominal"
        else:
            assert truth is not None
            faults, scenario = list(truth["fault_intervals"]), str(truth["scenario"])
        standing = analysis.plan.standing
        standing_s = int(standing.sum()) * analysis.frame_interval_ns / 1e9
        drive = ScoredDrive(log, scenario, faults, stamps, standing_s=standing_s)
        drive.scores.update(channel_scores(analysis))
        drive.incidents = [(i.start_index, i.end_index) for i in analysis.incidents]
        for baseline in baselines:
            at, values = baseline.score_drive(log, options.drive)
            rule = trigger(baseline, "deviation", options.detection.trigger)
            assert rule is not None  # every model file has a deviation rule
            rule = rule.at_interval(analysis.frame_interval_ns)
            # The baselines judge what the monitors judge: no frame of a stand.
            placed = np.where(standing, np.nan, _on_frames(stamps, at, values))
            drive.scores[baseline.name] = ChannelScores.of(placed, rule)
        drives.append(drive)
        echo(f"[{number}/{len(with_truth)}] {log.name}: {drive.scenario}, {stamps.size} frames")
    monitors = list(drives[0].scores) if drives else []
    return EvaluationSet(drives, monitors, skipped)


def channel_scores(analysis: Analysis) -> dict[str, ChannelScores]:
    """Every channel of an analysis under its own rule, and under k-of-n where that differs."""
    channels = analysis.channels()
    again = paper_rule_channels(channels, analysis.frame_interval_ns)
    out = {}
    for name, channel in channels.items():
        beyond = None
        if isinstance(channel, DeviationChannel):
            beyond = beyond_range(analysis.plan.steering, channel.model, analysis.plan.speed)
        out[name] = replace(ChannelScores.of_channel(channel), beyond=beyond)
        if name in again:
            out[name + KOFN_SUFFIX] = replace(ChannelScores.of_channel(again[name]), beyond=beyond)
    return out
