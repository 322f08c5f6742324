"""The main job: score every frame of a drive with the monitors and find the incidents.

One streaming pass decodes the planned frames in batches at the sizes the monitors need.
CFAM scores each frame; SFAM scores the transition into each frame ``t + 1`` from the
window ``x_{t-3..t}`` (a small carry-over buffer spans batch boundaries), so its scores sit
on the frame it validates. Only per-frame scalars and the curves (frames x N floats) are kept.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from .detect import stored_estimate, stored_rule, stored_sensor_norm
from .drive import Drive, FramePlan, open_drive
from .errors import UsageError
from .scoring.dssim import SfamMonitor
from .scoring.energy import CfamMonitor
from .triggers import TriggerRule

HISTORY = 4


@dataclass
class MonitorResult:
    """One monitor over one drive. Arrays are ``(F,)`` except ``curves (F, N)`` and
    ``grid (N,)``; unscored frames hold NaN (and False). ``rule`` triggers on the deviation."""

    name: str
    grid: npt.NDArray[np.float64]
    curves: npt.NDArray[np.float32]
    best: npt.NDArray[np.float64]
    deviation: npt.NDArray[np.float64]
    rule: TriggerRule
    model: dict[str, Any]

    @property
    def threshold(self) -> float:
        return self.rule.reference

    @property
    def scored(self) -> npt.NDArray[np.bool_]:
        return np.isfinite(self.deviation)

    @property
    def anomalous(self) -> npt.NDArray[np.bool_]:
        return self.rule.anomalous(self.deviation)

    @property
    def trigger(self) -> npt.NDArray[np.bool_]:
        return self.rule.fires(self.deviation)

    def onset(self, alarm: int) -> int:
        return self.rule.onset(self.deviation, alarm)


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
    def scored(self) -> npt.NDArray[np.bool_]:
        return np.isfinite(self.deviation)

    @property
    def anomalous(self) -> npt.NDArray[np.bool_]:
        return np.logical_or.reduce([p.rule.anomalous(p.score) for p in self.parts])

    @property
    def trigger(self) -> npt.NDArray[np.bool_]:
        return np.logical_or.reduce([p.rule.fires(p.score) for p in self.parts])

    def onset(self, alarm: int) -> int:
        fired = [p for p in self.parts if p.rule.fires(p.score[: alarm + 1])[alarm]]
        return min(p.rule.onset(p.score, alarm) for p in fired or self.parts)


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

    @property
    def frames(self) -> int:
        return self.end_index - self.start_index + 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "monitors": self.monitors,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "start_s": round(self.start_s, 6),
            "end_s": round(self.end_s, 6),
            "duration_s": round(self.end_s - self.start_s, 6),
            "peak_deviation": round(self.peak_deviation, 6),
            "peak_deviation_by_monitor": {k: round(v, 6) for k, v in self.peak_by_monitor.items()},
            "frames": self.frames,
        }


@dataclass
class Analysis:
    path: Path
    plan: FramePlan
    monitors: dict[str, MonitorResult]
    incidents: list[Incident]
    #: The sensor-health channel (None: no monitor of this analysis has one).
    sensor: SensorChannel | None = None
    warnings: list[str] = field(default_factory=list)
    #: The frame interval the log was resampled to for the models (None: not resampled).
    resampled_to_ns: int | None = None
    #: Frames of the read log one SFAM step spans.
    sfam_stride: int = 1
    #: Seconds spent per stage: decode (reading and decoding frames), cfam, sfam.
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def frame_interval_ns(self) -> int:
        """The spacing of the scored frames: the resampled interval, else the log's own."""
        return self.resampled_to_ns or self.plan.quality.median_frame_interval_ns

    def channels(self) -> dict[str, MonitorResult | SensorChannel]:
        """Every channel that can raise an alarm: the monitors' deviations, then sensor."""
        out: dict[str, MonitorResult | SensorChannel] = dict(self.monitors)
        if self.sensor is not None:
            out["sensor"] = self.sensor
        return out

    @property
    def t_s(self) -> npt.NDArray[np.float64]:
        stamps = self.plan.stamp_ns
        return (stamps - stamps[0]) / 1e9 if stamps.size else np.zeros(0)


@dataclass(frozen=True)
class AnalyzeOptions:
    camera_topic: str | None = None
    steering_topic: str | None = None
    steering_field: str | None = None
    time_source: str = "header"
    batch_size: int = 64
    cfam_threshold: float | None = None
    sfam_threshold: float | None = None
    #: The sensor score's reference (a robust z-score) for every monitor's sensor part.
    sensor_threshold: float | None = None
    window: tuple[int, int] | None = None
    #: Trigger rule for every channel (None: each model's own, ``cusum`` for current files).
    trigger: str | None = None

    def drive_options(self) -> dict[str, Any]:
        return {
            "camera_topic": self.camera_topic,
            "steering_topic": self.steering_topic,
            "steering_field": self.steering_field,
            "time_source": self.time_source,
        }


def _frame_interval(cfam: CfamMonitor | None, sfam: SfamMonitor | None) -> int:
    """The finest frame interval the monitors were trained at: the log is read at it."""
    intervals = []
    if cfam is not None:
        intervals.append(int(cfam.record["frame_interval_ns"]))  # type: ignore[call-overload]
    if sfam is not None:
        intervals.append(sfam.frame_interval_ns)
    return min(intervals)


def _check_rate(path: Path, plan: FramePlan, interval_ns: int) -> None:
    median = plan.quality.median_frame_interval_ns
    if median and median > 1.5 * interval_ns:
        raise UsageError(
            f"{path}: camera frames are {median / 1e6:.0f} ms apart, but the model was trained "
            f"at {interval_ns / 1e6:.0f} ms; a slower log cannot be analysed with it"
        )


def _check_range(path: Path, plan: FramePlan, name: str, low: float, high: float) -> None:
    steering = plan.steering[np.isfinite(plan.steering)]
    if steering.size == 0:
        raise UsageError(f"{path}: no frame has a steering command to check")
    span = high - low
    outside = (steering < low - 0.5 * span) | (steering > high + 0.5 * span)
    if outside.mean() > 0.2:
        raise UsageError(
            f"{path}: the steering values ({steering.min():.3g} .. {steering.max():.3g}) do not "
            f"fit the {name} model's training range ({low:.3g} .. {high:.3g}); wrong "
            "--steering-field, other units, or a model of another vehicle"
        )


def analyze_drive(
    path: Path,
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    options: AnalyzeOptions,
    on_batch: Callable[[int, int], None] | None = None,
) -> Analysis:
    """Score one drive and find its incidents. ``on_batch(done, total)`` reports progress."""
    if cfam is None and sfam is None:
        raise UsageError("give at least one monitor: --cfam MODEL and/or --sfam MODEL")
    interval = _frame_interval(cfam, sfam)
    with open_drive(path, **options.drive_options()) as drive:
        median = drive.plan.quality.median_frame_interval_ns
        _check_rate(path, drive.plan, interval)
        resample = interval if median and median < 0.75 * interval else None
        if resample is not None:
            drive.plan = drive.plan.resampled(resample)
        plan = drive.plan
        for monitor, name in ((cfam, "CFAM"), (sfam, "SFAM")):
            if monitor is not None:
                _check_range(path, plan, name, monitor.scale.low, monitor.scale.high)
        timings: dict[str, float] = {"decode": 0.0, "cfam": 0.0, "sfam": 0.0}
        monitors = _score(drive, cfam, sfam, options, on_batch, timings)
        warnings = drive.warnings
    stride = sfam_stride(cfam, sfam) if sfam is not None else 1
    analysis = Analysis(path, plan, monitors, [], None, warnings, resample, stride, timings)
    interval = analysis.frame_interval_ns
    for result in monitors.values():
        result.rule = _rule_for(result, options, interval)
    analysis.sensor = _sensor_channel(monitors, options, interval, stride)
    analysis.incidents = find_incidents(analysis)
    return analysis


def _rule_for(result: MonitorResult, options: AnalyzeOptions, interval_ns: int) -> TriggerRule:
    """The monitor's stored rule at this frame interval, with the command line's overrides:
    ``--window`` asks for the k-of-n rule with that window, a threshold sets the reference."""
    rule_name = "k-of-n" if options.window is not None else options.trigger
    rule = stored_rule(result.model, "deviation", rule_name)
    if rule is None:
        raise UsageError(f"the {result.name.upper()} model has no {rule_name} trigger")
    rule = rule.at_interval(interval_ns)
    if options.window is not None:
        k, n = options.window
        rule = replace(rule, k=k, n=n)
    override = {"cfam": options.cfam_threshold, "sfam": options.sfam_threshold}[result.name]
    return rule if override is None else replace(rule, reference=override)


def _sensor_channel(
    monitors: dict[str, MonitorResult], options: AnalyzeOptions, interval_ns: int, stride: int
) -> SensorChannel | None:
    parts = []
    rule_name = "k-of-n" if options.window is not None else options.trigger
    for name, result in monitors.items():
        norm = stored_sensor_norm(result.model)
        rule = stored_rule(result.model, "sensor", rule_name)
        if norm is None or rule is None:
            continue
        if options.sensor_threshold is not None:
            rule = replace(rule, reference=options.sensor_threshold)
        # SFAM's curves change between frames one of its own steps apart, as calibrated.
        lag = stride if name == "sfam" else 1
        parts.append(
            SensorPart(name, norm.score(result.curves, lag), rule.at_interval(interval_ns))
        )
    return SensorChannel(parts) if parts else None


def expected_false_alarms(analysis: Analysis, rule_name: str | None = None) -> dict[str, Any]:
    """Each channel's stored false-alarm estimate (None where its model has none)."""
    out: dict[str, Any] = {}
    for name, result in analysis.monitors.items():
        estimate = stored_estimate(result.model, "deviation", rule_name)
        out[name] = estimate
        sensor = stored_estimate(result.model, "sensor", rule_name)
        if sensor is not None:
            out[f"{name}-sensor"] = sensor
    return out


def sfam_stride(cfam: CfamMonitor | None, sfam: SfamMonitor) -> int:
    """How many frames of the read log one SFAM step spans."""
    return max(1, round(sfam.frame_interval_ns / _frame_interval(cfam, sfam)))


def _empty(name: str, frames: int, grid: npt.NDArray[np.float64], monitor: Any) -> MonitorResult:
    return MonitorResult(
        name=name,
        grid=grid,
        curves=np.full((frames, grid.size), np.nan, dtype=np.float32),
        best=np.full(frames, np.nan),
        deviation=np.full(frames, np.nan),
        rule=TriggerRule("k-of-n", math.inf),  # set once the frame interval is known
        model=monitor.record,
    )


def _score(
    drive: Drive,
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    options: AnalyzeOptions,
    on_batch: Callable[[int, int], None] | None,
    timings: dict[str, float],
) -> dict[str, MonitorResult]:
    plan = drive.plan
    frames = len(plan)
    results: dict[str, MonitorResult] = {}
    if cfam is not None:
        results["cfam"] = _empty("cfam", frames, cfam.grid, cfam)
    if sfam is not None:
        results["sfam"] = _empty("sfam", frames, sfam.grid, sfam)
    sizes = [m.image_size for m in (cfam, sfam) if m is not None]
    # SFAM may be trained at a multiple of the frame interval: its windows then step by it.
    stride = sfam_stride(cfam, sfam) if sfam is not None else 1
    carry = (HISTORY + 1) * stride
    carry_index = np.zeros(0, dtype=np.int64)
    carry_images = np.zeros((0, 1, 1, 3), dtype=np.uint8)
    done = 0
    clock = time.perf_counter()
    for batch in drive.batches(size=sizes[0], batch_size=options.batch_size, also=sizes[1:]):
        timings["decode"] += time.perf_counter() - clock
        clock = time.perf_counter()
        if cfam is not None:
            energy, scores = cfam.score(batch.images, batch.steering)
            result = results["cfam"]
            result.curves[batch.index] = energy
            result.best[batch.index] = scores.best
            result.deviation[batch.index] = np.where(
                np.isfinite(batch.steering), scores.deviation, np.nan
            )
            timings["cfam"] += time.perf_counter() - clock
            clock = time.perf_counter()
        if sfam is not None:
            images = batch.extra.get(sfam.image_size, batch.images)
            if carry_images.shape[1:] != images.shape[1:]:
                carry_images = np.zeros((0, *images.shape[1:]), dtype=np.uint8)
            index = np.concatenate([carry_index, batch.index])
            stack = np.concatenate([carry_images, images])
            _score_sfam(sfam, plan, index, stack, results["sfam"], stride)
            carry_index, carry_images = index[-carry:], stack[-carry:]
            timings["sfam"] += time.perf_counter() - clock
        done += batch.index.size
        if on_batch is not None:
            on_batch(done, frames)
        clock = time.perf_counter()
    return results


def _score_sfam(
    sfam: SfamMonitor,
    plan: FramePlan,
    index: npt.NDArray[np.int64],
    images: npt.NDArray[np.uint8],
    result: MonitorResult,
    stride: int = 1,
) -> None:
    """Score every transition ``t -> t+s`` (``s`` = stride) whose five frames
    ``t-3s, .., t, t+s`` are all in ``images``; the score belongs to frame ``t+s``."""
    offsets = np.arange(-HISTORY + 1, 2) * stride
    if index.size <= offsets[-1] - offsets[0]:
        return
    ends = np.arange(-offsets[0], index.size - offsets[-1])  # positions of t
    window = ends[:, None] + offsets[None, :]  # (W, 5) positions
    frame_ids = index[window]
    consecutive = (frame_ids[:, -1] - frame_ids[:, 0]) == offsets[-1] - offsets[0]
    spans = frame_ids[:, :1] + np.arange(1, offsets[-1] - offsets[0] + 1)[None, :]
    no_gap = ~plan.after_gap[np.clip(spans, 0, len(plan) - 1)].any(axis=1)
    steering = plan.steering[frame_ids]
    finite = np.isfinite(steering).all(axis=1)
    target_ids = frame_ids[:, -1]
    fresh = np.isnan(result.deviation[target_ids])  # not scored in an earlier batch
    valid = consecutive & no_gap & finite & fresh
    if not valid.any():
        return
    window, steering, target_ids = window[valid], steering[valid], target_ids[valid]
    curves, scores = sfam.score(
        images[window[:, :HISTORY]], steering[:, :HISTORY], images[window[:, -1]], steering[:, -1]
    )
    result.curves[target_ids] = curves
    result.best[target_ids] = scores.best  # type: ignore[attr-defined]
    result.deviation[target_ids] = scores.deviation  # type: ignore[attr-defined]


def find_incidents(analysis: Analysis) -> list[Incident]:
    """Maximal runs of triggered frames, per channel, merged across channels where they
    overlap. A run starts where the evidence behind its alarm began (``TriggerRule.onset``)."""
    plan = analysis.plan
    intervals: list[tuple[int, int, str]] = []
    for name, channel in analysis.channels().items():
        fired = channel.trigger
        edges = np.flatnonzero(np.diff(np.concatenate([[0], fired.astype(np.int8), [0]])))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            intervals.append((channel.onset(int(start)), int(stop) - 1, name))
    intervals.sort()
    merged: list[list[Any]] = []
    for start, end, name in intervals:
        if merged and start <= merged[-1][1] + 1:
            merged[-1][1] = max(merged[-1][1], end)
            merged[-1][2].add(name)
        else:
            merged.append([start, end, {name}])
    t0 = int(plan.stamp_ns[0]) if len(plan) else 0
    channels = analysis.channels()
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
                start_ns=int(plan.stamp_ns[start]),
                end_ns=int(plan.stamp_ns[end]),
                start_s=(int(plan.stamp_ns[start]) - t0) / 1e9,
                end_s=(int(plan.stamp_ns[end]) - t0) / 1e9,
                peak_deviation=max(peaks.values()),
                peak_by_monitor=peaks,
            )
        )
    return incidents
