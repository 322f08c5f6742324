"""``calibrate``: set a trained monitor's threshold and trigger window again, on nominal
drives it never saw.

Training calibrates on the held-back end of the training drives, which the model has seen
the like of; separate nominal drives give a threshold that holds on drives to come. Each
drive is scored exactly as ``analyze`` scores it with that monitor alone, and the window is
recorded with the frame interval it was calibrated at.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .analysis import AnalyzeOptions, analyze_drive
from .baselines.motion import MotionMonitor
from .baselines.regressor import RegressorMonitor
from .detect import calibrate, resolution_floor, trigger
from .errors import UsageError
from .evaluation.metrics import alarm_onsets
from .evaluation.run import read_truth, truth_path
from .models.checkpoint import load_model, save_model
from .scoring.dssim import SfamMonitor
from .scoring.energy import CfamMonitor
from .train.data import path_sha256

_HEADER = ("format", "version", "kind")
#: Model kinds that can be calibrated: the monitors and the baselines of ``evaluate``.
KINDS = ("cfam", "sfam", "regressor", "motion")


def _check_nominal(log: Path) -> None:
    """A drive whose simulator truth lists faults is not nominal: refuse it."""
    if truth_path(log).is_file() and read_truth(log)["fault_intervals"]:
        raise UsageError(f"{log}: its .truth.json lists faults; calibrate on nominal drives only")


def _scorer(
    kind: str, record: dict[str, Any], device: str, drive_options: dict[str, Any]
) -> Callable[[Path], tuple[npt.NDArray[np.float64], int]]:
    """A function from a log to its ``(F,)`` deviations and their frame interval: the monitors
    as ``analyze`` scores them alone, the baselines as ``evaluate`` does."""
    if kind in ("cfam", "sfam"):
        cfam = CfamMonitor(record, device) if kind == "cfam" else None
        sfam = SfamMonitor(record, device) if kind == "sfam" else None
        options = AnalyzeOptions(**drive_options)

        def monitor(log: Path) -> tuple[npt.NDArray[np.float64], int]:
            analysis = analyze_drive(log, cfam, sfam, options)
            return analysis.monitors[kind].deviation, analysis.frame_interval_ns

        return monitor
    baseline: Any = RegressorMonitor(record) if kind == "regressor" else MotionMonitor(record)

    def rival(log: Path) -> tuple[npt.NDArray[np.float64], int]:
        return baseline.score_drive(log, **drive_options)[1], baseline.frame_interval_ns

    return rival


def held_out_alarm_rate(
    deviations: list[npt.NDArray[np.float64]],
    interval_ns: int,
    false_alarm_rate: float,
    window: int,
    floor: float,
) -> float | None:
    """False alarms per hour to expect on drives like these that the calibration did not see:
    each drive in turn is left out, the rest calibrate, and the alarms (rising edges of the
    trigger) on the one left out are counted. None with fewer than two drives."""
    if len(deviations) < 2:
        return None
    alarms, frames = 0, 0
    for index, left_out in enumerate(deviations):
        rest = [d for i, d in enumerate(deviations) if i != index]
        if not any(np.isfinite(d).any() for d in rest):
            continue
        calibration = calibrate(rest, false_alarm_rate, window, floor)
        anomalous = np.nan_to_num(left_out, nan=0.0) > calibration.threshold
        alarms += alarm_onsets(trigger(anomalous, calibration.k, calibration.n))
        frames += int(left_out.size)
    hours = frames * interval_ns / 3.6e12
    return alarms / hours if hours > 0 else None


def recalibrate(
    model: Path,
    logs: list[Path],
    out: Path,
    *,
    false_alarm_rate: float = 0.01,
    window: int = 10,
    device: str = "cpu",
    drive_options: dict[str, Any] | None = None,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Score ``logs`` with ``model`` (one of :data:`KINDS`), calibrate, and write the model
    file with the new threshold and window to ``out`` (atomically). Returns the new record."""
    if not logs:
        raise UsageError("give at least one nominal drive to calibrate on")
    if not 0 < false_alarm_rate < 1:
        raise UsageError("--false-alarm-rate must lie between 0 and 1")
    if window < 1:
        raise UsageError("--window must be at least 1")
    record = load_model(model, KINDS)
    for log in logs:
        _check_nominal(log)
    kind = str(record["kind"])
    score = _scorer(kind, record, device, drive_options or {})
    deviations, intervals, used = [], [], []
    for number, log in enumerate(logs, start=1):
        deviation, interval_ns = score(log)
        deviations.append(deviation)
        intervals.append(interval_ns)
        scored = int(np.isfinite(deviation).sum())
        used.append({"path": str(log), "sha256": path_sha256(log), "frames": scored})
        echo(f"[{number}/{len(logs)}] {log.name}: {scored} frames scored")
    if not any(np.isfinite(d).any() for d in deviations):
        raise UsageError("no frame of these drives could be scored; nothing to calibrate on")
    floor = resolution_floor(record) if kind in ("cfam", "sfam") else 0.0
    calibration = calibrate(deviations, false_alarm_rate, window, floor)
    interval_ns = int(np.median(intervals))
    held_out = held_out_alarm_rate(deviations, interval_ns, false_alarm_rate, window, floor)
    new = {key: value for key, value in record.items() if key not in _HEADER}
    new["threshold"] = calibration.threshold
    new["window"] = {"k": calibration.k, "n": calibration.n, "interval_ns": interval_ns}
    new["calibration"] = {
        **calibration.as_dict(),
        "logs": used,
        "held_out_false_alarms_per_hour": held_out,
        "previous": {  # the one before (not its own history)
            **{k: v for k, v in record.get("calibration", {}).items() if k != "previous"},
            "threshold": record["threshold"],
            "window": record["window"],
        },
    }
    save_model(out, kind, new)
    return {"kind": kind, **new}
