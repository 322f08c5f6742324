"""Where a drive steers beyond the range a monitor was trained on, or goes slower or faster.

A monitor's candidate grid spans the commands of its training drives. A view whose command
lies past that range was never shown to the monitor, so its curve there is an extrapolation:
on the van, the calibration drives' largest CFAM deviations lay in bends sharper than any of
its training drives held. A controller fault can command the same (``early-left`` steers past
the range at once), so those frames stay scored; the drive's warnings and each incident say
how much of them lies beyond the range, for the engineer to weigh.

Speed too: the controller looks a fixed time ahead, so the command a view calls for, and how
far the view moves in a step, depend on how fast the vehicle goes. A monitor trained at one
speed judges driving at another by extrapolation (on the shipped monitors, trained at a constant
8 m/s, a CFAM alarm came while braking to a stand). Model files that know their training
drives' speeds (``speed``: ``low``, ``high``) mark those frames the same way.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.align import standing_mask

from .calibrate import resolution_floor
from .channels import DeviationChannel
from .incidents import Incident

#: Speeds within this share of the trained ones either way count as trained.
SPEED_MARGIN = 0.1


def trained_range(record: Mapping[str, Any]) -> tuple[float, float]:
    steering = record["steering"]
    return float(steering["low"]), float(steering["high"])


def beyond_range(
    steering: npt.NDArray[np.float64],
    record: Mapping[str, Any],
    speed: npt.NDArray[np.float64] | None = None,
) -> npt.NDArray[np.bool_]:
    """``(F,)`` True where the recorded command ``steering (F,)`` lies more than one step of
    the monitor's candidate grid past its training range (within a step, the curve's refined
    minimum still reaches it), or where the vehicle's ``speed (F,)`` lies outside the speeds
    it was trained at (:func:`beyond_speed`); False where there is no command."""
    low, high = trained_range(record)
    margin = resolution_floor(record)
    values = np.nan_to_num(steering, nan=0.5 * (low + high))
    beyond = (values < low - margin) | (values > high + margin)
    return beyond if speed is None else beyond | beyond_speed(speed, record)


def trained_speed(record: Mapping[str, Any]) -> tuple[float, float] | None:
    """The speeds the model's training frames went at (its ``speed``), widened by the margin
    either way (None: the model file does not say)."""
    speed = record.get("speed")
    if not isinstance(speed, Mapping):
        return None
    low, high = float(speed["low"]), float(speed["high"])
    return low * (1 - SPEED_MARGIN), high * (1 + SPEED_MARGIN)


def beyond_speed(
    speed: npt.NDArray[np.float64], record: Mapping[str, Any]
) -> npt.NDArray[np.bool_]:
    """``(F,)`` True where the known ``speed (F,)`` lies outside :func:`trained_speed` (never
    where the vehicle stands: no monitor judges those frames, ``align.standing_mask``)."""
    span = trained_speed(record)
    if span is None:
        return np.zeros(speed.shape, dtype=bool)
    moving = np.abs(np.nan_to_num(speed, nan=0.5 * sum(span)))
    return ~standing_mask(speed) & ((moving < span[0]) | (moving > span[1]))


def coverage_warnings(
    path: Path,
    monitors: Mapping[str, DeviationChannel],
    steering: npt.NDArray[np.float64],
    interval_ns: int,
    speed: npt.NDArray[np.float64] | None = None,
) -> list[str]:
    """One line per monitor whose training range the drive steers beyond, and one per monitor
    whose training speeds it drives outside."""
    lines = []
    for name, channel in monitors.items():
        span = trained_speed(channel.model)
        off_speed = None if speed is None else beyond_speed(speed, channel.model)
        if span is not None and off_speed is not None and off_speed.any():
            seconds = int(off_speed.sum()) * interval_ns / 1e9
            lines.append(
                f"{path}: {seconds:.1f} s of the drive ({off_speed.mean():.1%} of its frames) "
                f"go slower or faster than the {name.upper()} model was trained at "
                f"({span[0]:.3g} .. {span[1]:.3g} m/s); its curves there extrapolate, so weigh "
                "its incidents there with care, and train it on drives at those speeds"
            )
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
    speed: npt.NDArray[np.float64] | None = None,
) -> None:
    """Set each incident's share of frames beyond each monitor's training range, of steering
    or of speed (only the monitors with any)."""
    beyond = {name: beyond_range(steering, c.model, speed) for name, c in monitors.items()}
    for incident in incidents:
        frames = slice(incident.start_index, incident.end_index + 1)
        incident.beyond_training_range = {
            name: float(flags[frames].mean())
            for name, flags in beyond.items()
            if flags[frames].any()
        }
