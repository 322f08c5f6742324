"""Alarm channels of one analysis: each monitor's deviation and the sensor-health channel,
each with the calibrated trigger of its model file and the command line's overrides."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.errors import UsageError
from anomon_forensics.scoring.drive_pass import MonitorScores

from .alarm_rate import FalseAlarmEstimate
from .calibrate import stored_command_scale, stored_estimate, stored_rule, stored_sensor_norm
from .triggers import RULES, TriggerRule

#: The rule a channel is scored under besides its own, for comparison (the paper's).
PAPER_RULE = "k-of-n"


@dataclass(frozen=True)
class DetectionOptions:
    """What the command line may change about detection (None: the model file's own)."""

    cfam_threshold: float | None = None
    sfam_threshold: float | None = None
    #: The sensor score's reference (a robust z-score) for every monitor's sensor part.
    sensor_threshold: float | None = None
    #: ``(k, n)``: the k-of-n rule with this window on every channel.
    window: tuple[int, int] | None = None
    #: Trigger rule for every channel (None: each model's own, ``cusum`` for current files).
    trigger: str | None = None

    def __post_init__(self) -> None:
        given = (
            ("--cfam-threshold", self.cfam_threshold),
            ("--sfam-threshold", self.sfam_threshold),
            ("--sensor-threshold", self.sensor_threshold),
        )
        for option, value in given:
            if value is not None and not math.isfinite(value):
                raise UsageError(f"{option} must be a finite number, not {value}")

    @property
    def rule_name(self) -> str | None:
        return PAPER_RULE if self.window is not None else self.trigger

    def threshold_for(self, monitor: str) -> float | None:
        return {"cfam": self.cfam_threshold, "sfam": self.sfam_threshold}.get(monitor)


@dataclass
class DeviationChannel(MonitorScores):
    """A monitor's scores with the rule that triggers on its deviation: in steering units,
    or where the model is calibrated on a command scale, the ``scaled (F,)`` deviation in the
    nominal commands' quantiles (``command_scale.py``)."""

    rule: TriggerRule
    scaled: npt.NDArray[np.float64] | None = None

    @property
    def score(self) -> npt.NDArray[np.float64]:
        """``(F,)`` what the rule triggers on."""
        return self.deviation if self.scaled is None else self.scaled

    @property
    def score_unit(self) -> str:
        """What ``score`` and the threshold are measured in (``summary.json``)."""
        return "steering" if self.scaled is None else "share-of-nominal-commands"

    @property
    def threshold(self) -> float:
        return self.rule.reference

    @property
    def anomalous(self) -> npt.NDArray[np.bool_]:
        return self.rule.anomalous(self.score)

    @property
    def trigger(self) -> npt.NDArray[np.bool_]:
        return self.rule.fires(self.score)

    def onset(self, alarm: int) -> int:
        return self.rule.onset(self.score, alarm)


@dataclass
class SensorPart:
    """The sensor-health score ``(F,)`` of one monitor's curves and its trigger."""

    monitor: str
    score: npt.NDArray[np.float64]
    rule: TriggerRule


@dataclass
class SensorChannel:
    """The sensor-health channel: every monitor's part, alarming when any part does.
    ``deviation (F,)`` is the largest part's score over its reference (1.0: the threshold)."""

    parts: list[SensorPart]
    name: str = "sensor"
    threshold: float = 1.0

    @property
    def deviation(self) -> npt.NDArray[np.float64]:
        ratios = np.stack([p.score / p.rule.reference for p in self.parts])
        finite = np.isfinite(ratios)
        best = np.where(finite, ratios, -np.inf).max(axis=0)
        return np.where(finite.any(axis=0), best, np.nan)

    @property
    def score(self) -> npt.NDArray[np.float64]:
        return self.deviation

    #: The score is the largest part's over its reference: 1.0 is the threshold.
    score_unit = "ratio-to-reference"

    @property
    def scored(self) -> npt.NDArray[np.bool_]:
        return np.isfinite(self.deviation)

    @property
    def anomalous(self) -> npt.NDArray[np.bool_]:
        return np.logical_or.reduce([p.rule.anomalous(p.score) for p in self.parts])

    @property
    def trigger(self) -> npt.NDArray[np.bool_]:
        return np.logical_or.reduce([p.rule.fires(p.score) for p in self.parts])

    @property
    def rules(self) -> list[TriggerRule]:
        return [p.rule for p in self.parts]

    def onset(self, alarm: int) -> int:
        fired = [p for p in self.parts if p.rule.fires(p.score[: alarm + 1])[alarm]]
        return min(p.rule.onset(p.score, alarm) for p in fired or self.parts)


Channel = DeviationChannel | SensorChannel


def check_rule_name(rule: str | None) -> None:
    if rule not in (None, *RULES):
        raise UsageError(f"--trigger must be one of {', '.join(RULES)}, not {rule!r}")


def deviation_channel(
    scores: MonitorScores,
    options: DetectionOptions,
    interval_ns: int,
    steering: npt.NDArray[np.float64],
) -> DeviationChannel:
    """The monitor's stored rule at this frame interval, with the command line's overrides:
    ``--window`` asks for the k-of-n rule with that window, a threshold sets the reference
    (on the model's command scale where it has one). ``steering (F,)``: the recorded command
    of each frame, which its scores compare. A usage error where the model file has no such
    rule."""
    rule = stored_rule(scores.model, "deviation", options.rule_name)
    if rule is None:
        raise UsageError(f"the {scores.name.upper()} model has no {options.rule_name} trigger")
    rule = rule.at_interval(interval_ns)
    if options.window is not None:
        k, n = options.window
        rule = replace(rule, k=k, n=n)
    override = options.threshold_for(scores.name)
    if override is not None:
        rule = replace(rule, reference=override)
    scale = stored_command_scale(scores.model)
    scaled = None
    if scale is not None:
        value = scale.deviation(steering, scores.best, interval_ns)
        scaled = np.where(np.isfinite(scores.deviation), value, np.nan)
    return DeviationChannel(**vars(scores), rule=rule, scaled=scaled)


def sensor_detail(scores: MonitorScores) -> npt.NDArray[np.float64]:
    """``(F,)`` the image detail the monitor's sensor calibration reads: at the camera's size,
    or for files calibrated before it, of the monitor's input image."""
    norm = stored_sensor_norm(scores.model)
    return scores.detail if norm is not None and norm.detail_at == "input" else scores.camera_detail


def sensor_channel(
    monitors: Mapping[str, MonitorScores],
    options: DetectionOptions,
    interval_ns: int,
    sfam_stride: int,
) -> SensorChannel | None:
    """The sensor channel of the monitors whose model files have one (None: none has)."""
    parts = []
    for name, scores in monitors.items():
        norm = stored_sensor_norm(scores.model)
        rule = stored_rule(scores.model, "sensor", options.rule_name)
        if norm is None or rule is None:
            continue
        if options.sensor_threshold is not None:
            rule = replace(rule, reference=options.sensor_threshold)
        # SFAM's curves change between frames its own steps apart, as calibrated.
        lag = norm.lag(interval_ns, sfam_stride if name == "sfam" else 1)
        detail = sensor_detail(scores)
        parts.append(
            SensorPart(name, norm.score(scores.curves, lag, detail), rule.at_interval(interval_ns))
        )
    return SensorChannel(parts) if parts else None


def paper_rule_channels(
    channels: Mapping[str, Channel], interval_ns: int
) -> dict[str, DeviationChannel | SensorChannel]:
    """Every channel whose rule is not the paper's, again under its model's k-of-n rule."""
    out: dict[str, DeviationChannel | SensorChannel] = {}
    models = {c.name: c.model for c in channels.values() if isinstance(c, DeviationChannel)}
    for name, channel in channels.items():
        if isinstance(channel, DeviationChannel):
            kofn = stored_rule(channel.model, "deviation", PAPER_RULE)
            if kofn is not None and channel.rule.rule != PAPER_RULE:
                out[name] = replace(channel, rule=kofn.at_interval(interval_ns))
            continue
        parts = []
        for part in channel.parts:
            kofn = stored_rule(models[part.monitor], "sensor", PAPER_RULE)
            if kofn is not None and part.rule.rule != PAPER_RULE:
                parts.append(replace(part, rule=kofn.at_interval(interval_ns)))
        if parts:
            out[name] = SensorChannel(parts)
    return out


def expected_false_alarms(
    monitors: Mapping[str, MonitorScores], rule_name: str | None = None
) -> dict[str, FalseAlarmEstimate | None]:
    """Each channel's stored false-alarm estimate (None where its model has none)."""
    out: dict[str, Any] = {}
    for name, scores in monitors.items():
        out[name] = stored_estimate(scores.model, "deviation", rule_name)
        sensor = stored_estimate(scores.model, "sensor", rule_name)
        if sensor is not None:
            out[f"{name}-sensor"] = sensor
    return out
