"""Where a drive steers beyond the range a monitor was trained on.

A monitor's candidate grid spans the commands of its training drives. A view whose command
lies past that range was never shown to the monitor, so its curve there is an extrapolation:
on the van, the calibration drives' largest CFAM deviations lay in bends sharper than any of
its training drives held. A controller fault can command the same (``early-left`` steers past
the range at once), so those frames stay scored; the drive's warnings and each incident say
how much of them lies beyond the range, for the engineer to weigh.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .calibrate import resolution_floor
from .channels import DeviationChannel
from .incidents import Incident


def trained_range(record: Mapping[str, Any]) -> tuple[float, float]:
    steering = record["steering"]
    return float(steering["low"]), float(steering["high"])


def beyond_range(
    steering: npt.NDArray[np.float64], record: Mapping[str, Any]
) -> npt.NDArray[np.bool_]:
    """``(F,)`` True where the recorded command ``steering (F,)`` lies more than one step of
    the monitor's candidate grid past its training range (within a step, the curve's refined
    minimum still reaches it); False where there is no command."""
    low, high = trained_range(record)
    margin = resolution_floor(record)
    values = np.nan_to_num(steering, nan=0.5 * (low + high))
    return (values < low - margin) | (values > high + margin)


def coverage_warnings(
    path: Path,
    monitors: Mapping[str, DeviationChannel],
    steering: npt.NDArray[np.float64],
    interval_ns: int,
) -> list[str]:
    """One line per monitor whose training range the drive steers beyond."""
    lines = []
    for name, channel in monitors.items():
        beyond = beyond_range(steering, channel.model)
        if not beyond.any():
            continue
        low, high = trained_range(channel.model)
        seconds = int(beyond.sum()) * interval_ns / 1e9
        lines.append(
            f"{path}: {seconds:.1f} s of the drive ({beyond.mean():.1%} of its frames) steer "
            f"beyond the range the {name.upper()} model was trained on ({low:.3g} .. "
            f"{high:.3g}); its curves there extrapolate, so weigh its incidents there "
            "with care, and train it on drives that steer as far"
        )
    return lines


def mark_incidents(
    incidents: list[Incident],
    monitors: Mapping[str, DeviationChannel],
    steering: npt.NDArray[np.float64],
) -> None:
    """Set each incident's share of frames beyond each monitor's training range (only the
    monitors with any)."""
    beyond = {name: beyond_range(steering, c.model) for name, c in monitors.items()}
    for incident in incidents:
        frames = slice(incident.start_index, incident.end_index + 1)
        incident.beyond_training_range = {
            name: float(flags[frames].mean())
            for name, flags in beyond.items()
            if flags[frames].any()
        }
