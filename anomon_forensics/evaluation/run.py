"""Score every drive of an evaluation set with the monitors and the baselines.

A drive belongs to the set when its simulator truth (``<log>.truth.json``) lies beside it.
CFAM and SFAM are scored by the same pass ``analyze`` makes; the baselines read the drive
again and their scores are placed on the analysis frames by stamp.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from anomon_forensics.analysis import AnalyzeOptions, analyze_drive
from anomon_forensics.detect import trigger
from anomon_forensics.errors import UsageError
from anomon_forensics.scoring.dssim import SfamMonitor
from anomon_forensics.scoring.energy import CfamMonitor


class Baseline(Protocol):
    name: str
    threshold: float
    k: int
    n: int

    def score_drive(
        self, path: Path, **drive: Any
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]: ...


@dataclass
class MonitorScores:
    """One monitor on one drive: ``deviation (F,)`` (NaN: not scored) and its trigger."""

    deviation: npt.NDArray[np.float64]
    threshold: float
    k: int
    n: int

    @property
    def trigger(self) -> npt.NDArray[np.bool_]:
        return trigger(np.nan_to_num(self.deviation, nan=0.0) > self.threshold, self.k, self.n)


@dataclass
class ScoredDrive:
    path: Path
    scenario: str
    #: The truth's fault intervals: ``kind``, ``fault_class``, ``start_ns``, ``end_ns``, ...
    faults: list[dict[str, Any]]
    stamp_ns: npt.NDArray[np.int64]
    scores: dict[str, MonitorScores] = field(default_factory=dict)

    @property
    def seconds(self) -> float:
        if self.stamp_ns.size < 2:
            return 0.0
        return float(self.stamp_ns[-1] - self.stamp_ns[0]) / 1e9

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


def truth_path(log: Path) -> Path:
    return log.with_name(log.name + ".truth.json")


def read_truth(log: Path) -> dict[str, Any]:
    path = truth_path(log)
    try:
        truth = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise UsageError(f"{path}: not a readable simulator truth file ({err})") from None
    if not isinstance(truth, dict) or not {"scenario", "fault_intervals"} <= truth.keys():
        raise UsageError(f"{path}: not a simulator truth file (no scenario or fault_intervals)")
    return truth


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
    """Score every log that has a truth file; the others are listed in ``skipped``."""
    options = options or AnalyzeOptions()
    with_truth = [log for log in logs if truth_path(log).is_file()]
    skipped = [str(log) for log in logs if not truth_path(log).is_file()]
    if not with_truth:
        raise UsageError("none of the drives has a .truth.json beside it; nothing to evaluate")
    monitors = [n for n, m in (("cfam", cfam), ("sfam", sfam)) if m is not None]
    monitors += [b.name for b in baselines]
    drives = []
    for number, log in enumerate(with_truth, start=1):
        truth = read_truth(log)
        analysis = analyze_drive(log, cfam, sfam, options)
        stamps = analysis.plan.stamp_ns
        drive = ScoredDrive(log, str(truth["scenario"]), list(truth["fault_intervals"]), stamps)
        for name, result in analysis.monitors.items():
            drive.scores[name] = MonitorScores(
                result.deviation, result.threshold, result.k, result.n
            )
        for baseline in baselines:
            at, values = baseline.score_drive(log, **options.drive_options())
            drive.scores[baseline.name] = MonitorScores(
                _on_frames(stamps, at, values), baseline.threshold, baseline.k, baseline.n
            )
        drives.append(drive)
        echo(f"[{number}/{len(with_truth)}] {log.name}: {drive.scenario}, {stamps.size} frames")
    return EvaluationSet(drives, monitors, skipped)
