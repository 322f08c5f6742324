"""One registry of monitors, from a model file's ``kind`` to the class that scores with it:
used by ``analyze``, ``calibrate`` and ``evaluate`` alike.

Every monitor holds its model ``record`` (whose ``detection`` section holds its calibrated
triggers, read by :func:`trigger`), its ``frame_interval_ns`` and a ``name``. CFAM and SFAM
score batches of frames in ``analyze``'s one pass (``scoring/drive_pass.py``); the baselines
score a whole drive with ``score_drive``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from .baselines.motion import MotionMonitor
from .baselines.regressor import RegressorMonitor
from .detection.calibrate import stored_rule
from .detection.command_scale import CommandScale
from .detection.triggers import TriggerRule
from .drive import DriveOptions
from .errors import UsageError
from .models.checkpoint import ModelFileError, load_model
from .scoring.dssim import SfamMonitor
from .scoring.energy import CfamMonitor


class Monitor(Protocol):
    name: str
    record: dict[str, Any]
    frame_interval_ns: int


class Baseline(Monitor, Protocol):
    """A monitor that scores a whole drive itself (``evaluate``'s rivals)."""

    def score_drive(
        self, path: Path, drive: DriveOptions | None = None
    ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
        """The drive's frame stamps ``(F,)`` and the score of each."""
        ...


#: Kind -> the class built from a model record of that kind (with the device to run on).
REGISTRY: dict[str, Any] = {
    "cfam": CfamMonitor,
    "sfam": SfamMonitor,
    "regressor": RegressorMonitor,
    "motion": MotionMonitor,
}
#: The kinds ``analyze`` scores in its pass over the frames; the others are baselines.
ANALYSED = ("cfam", "sfam")
BASELINES = ("regressor", "motion")


def from_record(record: dict[str, Any], device: str = "cpu", path: Path | None = None) -> Any:
    """The monitor of ``record``'s kind. A record with missing or malformed parts, weights
    that do not fit its network's configuration, or a threshold that is not a finite number
    is refused (:class:`ModelFileError` naming ``path``) before anything is scored."""
    where = path if path is not None else Path("model")
    cls = REGISTRY[str(record["kind"])]
    try:
        monitor = cls(record, device) if record["kind"] in ANALYSED else cls(record)
        _check_thresholds(record)
    except (KeyError, IndexError, TypeError, ValueError, RuntimeError) as err:
        problem = f"damaged or incomplete model file ({_first_line(err)})"
        raise ModelFileError(where, problem) from None
    return monitor


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0][:200]}" if text else type(err).__name__


def _check_thresholds(record: dict[str, Any]) -> None:
    """Every threshold and trigger of the record is finite (a NaN one could never fire), and
    its command scale is whole."""
    if not math.isfinite(float(record["threshold"])):
        raise ValueError(f"threshold {record['threshold']} is not a finite number")
    detection = record.get("detection") or {}
    if "command_scale" in detection:
        CommandScale.from_dict(detection["command_scale"])
    for channel, part in detection.items():
        if channel in ("deviation", "sensor"):
            for name in ("cusum", "k-of-n"):
                if name in part:
                    TriggerRule.from_dict(part[name]["trigger"])


def load_monitor(
    path: Path, kinds: str | tuple[str, ...] = tuple(REGISTRY), device: str = "cpu"
) -> Any:
    """Read the model file at ``path`` (refusing any kind but ``kinds``) and build its monitor."""
    return from_record(load_model(path, kinds), device, path)


def trigger(
    monitor: Monitor, channel: str = "deviation", rule: str | None = None
) -> TriggerRule | None:
    """The monitor's calibrated trigger of ``channel`` under ``rule`` (its default when None)."""
    return stored_rule(monitor.record, channel, rule)


def require_a_monitor(*given: object) -> None:
    """Refuse a command that was given neither CFAM nor SFAM."""
    if all(g is None for g in given):
        raise UsageError("give at least one monitor: --cfam MODEL and/or --sfam MODEL")
