"""``calibrate``: set a trained monitor's threshold and trigger window again, on nominal
drives it never saw.

Training calibrates on the held-back end of the training drives, which the model has seen
the like of; separate nominal drives give a threshold that holds on drives to come. Each
drive is scored exactly as ``analyze`` scores it with that monitor alone, and the window is
recorded with the frame interval it was calibrated at.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .analysis import AnalyzeOptions
from .detection.calibrate import (
    calibrate_monitor,
    grid_span,
    legacy_fields,
    resolution_floor,
    stored_estimate,
)
from .detection.command_scale import SCALED_MONITORS
from .detection.coverage import beyond_range
from .drive import DriveOptions
from .errors import UsageError
from .evaluation.labels import read_truth, truth_path
from .hashing import path_sha256
from .models.checkpoint import check_model_output, load_model, model_payload, save_model
from .monitors import ANALYSED, REGISTRY, from_record
from .pipeline import analyze_drive

#: Model kinds that can be calibrated: the monitors and the baselines of ``evaluate``.
KINDS = tuple(REGISTRY)


@dataclass
class Scored:
    """One nominal drive as a monitor or baseline scores it: ``deviation (F,)``, the monitor's
    ``curves (F, N)``, image ``detail (F,)`` at the camera's size, recorded commands and
    curve minima ``(F,)`` each (all four None for the baselines), the frame interval and
    the seconds it steers beyond the monitor's training range or drives outside its
    training speeds (``detection.coverage``; None for the baselines)."""

    deviation: npt.NDArray[np.float64]
    curves: npt.NDArray[np.float32] | None
    detail: npt.NDArray[np.float64] | None
    interval_ns: int
    beyond_s: float | None = None
    recorded: npt.NDArray[np.float64] | None = None
    best: npt.NDArray[np.float64] | None = None


def _check_nominal(log: Path) -> None:
    """A drive whose simulator truth lists faults is not nominal: refuse it."""
    if truth_path(log).is_file() and read_truth(log)["fault_intervals"]:
        raise UsageError(f"{log}: its .truth.json lists faults; calibrate on nominal drives only")


def scorer(
    record: dict[str, Any], device: str, drive: DriveOptions, path: Path
) -> Callable[[Path], Scored]:
    """A function from a log to its :data:`Scored`: the monitors as ``analyze`` scores them
    alone, the baselines as ``evaluate`` does."""
    kind = str(record["kind"])
    if kind in ANALYSED:
        found = from_record(record, device, path)
        cfam, sfam = (found, None) if kind == "cfam" else (None, found)
        options = AnalyzeOptions(drive)

        def monitor(log: Path) -> Scored:
            analysis = analyze_drive(log, cfam, sfam, options)
            result = analysis.monitors[kind]
            interval = analysis.frame_interval_ns
            steering = analysis.plan.steering
            beyond_at = beyond_range(steering, record, analysis.plan.speed)
            beyond = int(beyond_at.sum()) * interval / 1e9
            return Scored(
                result.deviation,
                result.curves,
                result.camera_detail,
                interval,
                beyond,
                steering,
                result.best,
            )

        return monitor
    baseline = from_record(record, path=path)

    def rival(log: Path) -> Scored:
        return Scored(baseline.score_drive(log, drive)[1], None, None, baseline.frame_interval_ns)

    return rival


def recalibrate(
    model: Path,
    logs: list[Path],
    out: Path,
    *,
    false_alarms_per_hour: float = 1.0,
    window: int = 10,
    device: str = "cpu",
    drive: DriveOptions | None = None,
    echo: Callable[[str], None] = print,
) -> dict[str, Any]:
    """Score ``logs`` with ``model`` (one of :data:`KINDS`), calibrate its channels for
    ``false_alarms_per_hour``, and write the model file to ``out`` (atomically). Returns the
    new record."""
    if not logs:
        raise UsageError("give at least one nominal drive to calibrate on")
    if not false_alarms_per_hour > 0:
        raise UsageError("--false-alarms-per-hour must be positive")
    if window < 1:
        raise UsageError("--window must be at least 1")
    record = load_model(model, KINDS)
    check_model_output(Path(out))
    for log in logs:
        _check_nominal(log)
    kind = str(record["kind"])
    score = scorer(record, device, drive or DriveOptions(), Path(model))
    drives: list[Scored] = []
    used = []
    frames = 0  # scored over every drive
    for number, log in enumerate(logs, start=1):
        drives.append(score(log))
        scored = int(np.isfinite(drives[-1].deviation).sum())
        frames += scored
        used.append({"path": str(log), "sha256": path_sha256(log), "frames": scored})
        beyond = drives[-1].beyond_s
        # Beyond the training range a monitor's curves extrapolate; its level is set there too.
        note = (
            f"; {beyond:.1f} s steer beyond the range it was trained on, or go slower or faster"
            if beyond
            else ""
        )
        echo(f"[{number}/{len(logs)}] {log.name}: {scored} frames scored{note}")
    if not frames:
        raise UsageError("no frame of these drives could be scored; nothing to calibrate on")
    detection = detection_for(record, drives, false_alarms_per_hour, window)
    new = model_payload(record)
    previous = {k: record[k] for k in ("threshold", "window", "detection") if k in record}
    new.update(legacy_fields(detection))
    new["detection"] = detection
    new["calibration"] = {
        "logs": used,
        "minutes": frames * int(np.median([d.interval_ns for d in drives])) / 6e10,
        "previous": previous,  # the one before (not its own history)
    }
    save_model(out, kind, new)
    return {"kind": kind, **new}


def detection_for(
    record: dict[str, Any], drives: list[Scored], false_alarms_per_hour: float, window: int
) -> dict[str, Any]:
    """The ``detection`` section of a model file of ``record``'s kind, from its nominal
    ``drives`` as :func:`recalibrate` scores them. CFAM's deviation is calibrated on the
    scale of the drives' commands (``detection.command_scale``)."""
    kind = str(record["kind"])
    monitor = kind in ("cfam", "sfam")
    curves = [d.curves for d in drives if d.curves is not None]
    details = [d.detail for d in drives if d.detail is not None]
    commands = None
    if kind in SCALED_MONITORS:
        commands = [
            (d.recorded, d.best) for d in drives if d.recorded is not None and d.best is not None
        ]
    return calibrate_monitor(
        [d.deviation for d in drives],
        curves if len(curves) == len(drives) else None,
        int(np.median([d.interval_ns for d in drives])),
        false_alarms_per_hour,
        floor=resolution_floor(record) if monitor else 0.0,
        window=window,
        details=details if len(details) == len(drives) else None,
        reach=grid_span(record) if monitor else None,
        commands=commands,
    )


def describe(record: dict[str, Any]) -> list[str]:
    """One line per channel: its trigger (on which scale, for a deviation on the nominal
    commands' scale) and what it expects on nominal driving."""
    from .detection.calibrate import grid_span, stored_command_scale, stored_rule

    lines = []
    for channel in ("deviation", "sensor"):
        rule = stored_rule(record, channel)
        estimate = stored_estimate(record, channel)
        if rule is None or estimate is None:
            continue
        scaled = channel == "deviation" and stored_command_scale(record) is not None
        unit = " (a share of nominal commands)" if scaled else ""
        if channel == "deviation" and not scaled and "grid_size" in record.get("steering", {}):
            # steering units say little alone: what a steady score below is set against
            unit = f" (steering units; the candidates span {grid_span(record):.3g})"
        steady = f", {rule.steady_text(rule.interval_ns)}" if rule.interval_ns else ""
        lines.append(f"{channel}: {rule.describe()}{unit}{steady}; {estimate.sentence()}")
    return lines
