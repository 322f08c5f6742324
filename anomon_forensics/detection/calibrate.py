"""Scores -> calibrated triggers, as stored in a model file (DESIGN.md section 9).

A monitor has two channels: its deviation ``|recorded - best candidate|`` (CFAM's in the
nominal commands' quantiles, ``command_scale.py``) and, where its curves are kept, the
sensor-health score (``sensor.py``). Each is calibrated for a number of
false alarms per hour of nominal driving under both rules (``alarm_rate.py``), and the model
file's ``detection`` section holds the triggers, their estimates and the sensor statistics.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from .alarm_rate import FalseAlarmEstimate, calibrate_channel
from .command_scale import CommandScale, cross_fitted_deviations, fit_scale
from .sensor import SensorNorm, cross_fitted_scores, fit_norm
from .triggers import RULES, TriggerRule

FloatArray = npt.NDArray[np.float64]
DEFAULT_RULE = "cusum"
CHANNELS = ("deviation", "sensor")
#: ``per_hour`` is the budget of a whole analysis, CFAM and SFAM together: each monitor takes
#: this share of it.
MONITOR_SHARE = 0.5
#: Share of a monitor's budget given to its deviation channel when it has a sensor channel
#: too; the sensor channel gets the rest.
DEVIATION_SHARE = 0.5
#: A sensor rule needing a persistent score over this many robust standard deviations to
#: alarm within a second can miss camera faults: on the simulated vehicles the part that sees
#: a fault best gives it a median of 6.5-37 (heavy noise on two of them 6.5-6.9, a blackout,
#: seen by SFAM's part only, 10.4-22.7), nominal driving at most 3.5-4.7 (``python
#: bench/calibration_replay.py --fault-scores``). Such a rule is kept, and noted.
SENSOR_FAULT_SCORE = 10.0
#: No CUSUM reference or threshold of a deviation on a command scale is set under this share
#: of nominal commands.
SCALED_FLOOR = 0.005
#: A deviation on a command scale is a share of the nominal commands: never more than this.
SCALED_REACH = 1.0
#: Each drive's recorded commands and its curves' minima, ``(F,)`` each.
Commands = Sequence[tuple[FloatArray, FloatArray]]


def resolution_floor(record: Mapping[str, Any]) -> float:
    """One step of a monitor's candidate grid: a curve's minimum is not resolved more finely
    than that, so no threshold is set under it."""
    steering = record["steering"]
    return (float(steering["high"]) - float(steering["low"])) / (int(steering["grid_size"]) - 1)


def grid_span(record: Mapping[str, Any]) -> float:
    """The span of a monitor's candidate grid: no recorded command inside it lies farther
    from a curve's minimum, so no deviation of a fault within it exceeds this."""
    steering = record["steering"]
    return float(steering["high"]) - float(steering["low"])


def calibrate_monitor(
    deviations: Sequence[FloatArray],
    curves: Sequence[npt.NDArray[np.floating]] | None,
    interval_ns: int,
    per_hour: float,
    *,
    floor: float = 0.0,
    window: int = 10,
    details: Sequence[FloatArray] | None = None,
    reach: float | None = None,
    commands: Commands | None = None,
) -> dict[str, Any]:
    """The ``detection`` section of a model file, from nominal drives: ``deviations`` one
    ``(F,)`` per drive, ``curves`` their ``(F, N)`` curves (None: no sensor channel) and
    ``details`` their ``(F,)`` image detail (None: the sensor channel reads the curves only).
    ``floor``: one step of the candidate grid (:func:`resolution_floor`); ``reach``: the
    largest deviation a fault can show (:func:`grid_span`; None: unbounded). ``commands``:
    each drive's recorded commands and curve minima; where given, the deviation is measured
    on the scale of these nominal commands (``command_scale.py``), which is stored too.
    ``per_hour``: false alarms per hour of an analysis with both monitors, all channels."""
    per_hour = per_hour * MONITOR_SHARE
    share = DEVIATION_SHARE if curves is not None else 1.0
    section: dict[str, Any] = {
        "target_false_alarms_per_hour": per_hour,
        "rule": DEFAULT_RULE,
    }
    if commands is not None:
        scale = fit_scale([c[0] for c in commands], floor, interval_ns)
        section["command_scale"] = scale.as_dict()
        deviations = command_scaled(deviations, commands, floor, interval_ns)
        floor, reach = SCALED_FLOOR, SCALED_REACH
    section["deviation"] = {
        rule: calibrate_channel(
            deviations,
            interval_ns,
            per_hour * share,
            rule=rule,
            floor=floor,
            window=window,
            reach=reach,
        ).as_dict()
        for rule in RULES
    }
    if curves is not None:
        kept = None if details is None else list(details)
        norm = fit_norm(list(curves), kept, interval_ns)
        # The alarm level comes from each drive scored as if unseen.
        scores = cross_fitted_scores(list(curves), kept, interval_ns)
        section["sensor"] = {
            "norm": norm.as_dict(),
            **{
                rule: calibrate_channel(
                    scores,
                    interval_ns,
                    per_hour * (1 - share),
                    rule=rule,
                    window=window,
                    fault_score=SENSOR_FAULT_SCORE,
                ).as_dict()
                for rule in RULES
            },
        }
    return section


def command_scaled(
    deviations: Sequence[FloatArray], commands: Commands, floor: float, interval_ns: int = 0
) -> list[FloatArray]:
    """Each drive's ``(F,)`` deviation on the scale of the other drives' commands
    (``command_scale.cross_fitted_deviations``; ``floor``: one grid step; ``interval_ns``:
    the frames', for the lead), NaN where the deviation is: the score each calibration drive
    is calibrated on."""
    recorded, best = [c[0] for c in commands], [c[1] for c in commands]
    scaled = cross_fitted_deviations(recorded, best, floor, interval_ns)
    return [np.where(np.isfinite(d), s, np.nan) for d, s in zip(deviations, scaled, strict=True)]


def legacy_fields(section: Mapping[str, Any]) -> dict[str, Any]:
    """``threshold`` and ``window`` of the model-file contract: the k-of-n calibration's."""
    rule = TriggerRule.from_dict(section["deviation"]["k-of-n"]["trigger"])
    return {
        "threshold": rule.reference,
        "window": {"k": rule.k, "n": rule.n, "interval_ns": rule.interval_ns},
    }


def _rule_name(record: Mapping[str, Any], rule: str | None) -> str:
    return rule or str(record.get("detection", {}).get("rule", "k-of-n"))


def stored_rule(
    record: Mapping[str, Any], channel: str = "deviation", rule: str | None = None
) -> TriggerRule | None:
    """A model file's calibrated trigger of ``channel`` under ``rule`` (its default rule when
    None). Files from before the ``detection`` section have the k-of-n deviation rule only;
    None where the file has no such channel."""
    detection = record.get("detection")
    name = _rule_name(record, rule)
    if detection is None:
        if channel != "deviation":
            return None
        window = record["window"]
        interval = window.get("interval_ns")
        return TriggerRule(
            "k-of-n",
            float(record["threshold"]),
            0.0,
            int(window["k"]),
            int(window["n"]),
            None if interval is None else int(interval),
        )
    part = detection.get(channel)
    return None if part is None else TriggerRule.from_dict(part[name]["trigger"])


def stored_estimate(
    record: Mapping[str, Any], channel: str = "deviation", rule: str | None = None
) -> FalseAlarmEstimate | None:
    part = record.get("detection", {}).get(channel)
    if part is None:
        return None
    return FalseAlarmEstimate.from_dict(part[_rule_name(record, rule)]["false_alarms"])


def unreachable_note(record: Mapping[str, Any], rule: str | None = None) -> str | None:
    """Why no fault can set off a model's calibrated deviation rule (under ``rule``; its
    default rule when None): where alarming within a second needs a persistent deviation
    beyond what its candidate grid can show (``calibrate_channel``'s ``reach``), the
    calibration's note; None where a fault can, or where the file does not tell."""
    detection = record.get("detection")
    if detection is None:
        return None
    part = detection["deviation"].get(_rule_name(record, rule))
    if part is None or "sensitivity" not in part:
        return None
    reach = SCALED_REACH if "command_scale" in detection else grid_span(record)
    if not float(part["sensitivity"]) > reach:
        return None
    note = str(part["false_alarms"].get("note", ""))
    return note or f"alarming within a second needs more than the {reach:.3g} it can reach"


def stored_command_scale(record: Mapping[str, Any]) -> CommandScale | None:
    """The scale a model's deviation is calibrated on (None: steering units)."""
    part = record.get("detection", {}).get("command_scale")
    return None if part is None else CommandScale.from_dict(part)


def stored_sensor_norm(record: Mapping[str, Any]) -> SensorNorm | None:
    part = record.get("detection", {}).get("sensor")
    return None if part is None else SensorNorm.from_dict(part["norm"])
