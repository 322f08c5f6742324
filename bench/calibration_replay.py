"""Calibration and trigger rules replayed on scores kept from one scoring pass, per vehicle.

    python bench/calibration_replay.py [--vehicles shipped compact shuttle sedan van]
                                       [--nominal-minutes 16] [--candidates]
                                       [--exponential-tail] [--calibration-minutes 8 16 32]
                                       [--variant shared own-shape shape-cap-1
                                                  no-seen-guard before-tail-limits
                                                  shape-median deviation-high-references
                                                  sensor-high-references sensor-choice-within
                                                  sensor-detail-both-sides steering-units
                                                  sfam-scaled scale-unblurred scale-blur-0.5
                                                  scale-blur-2 scale-blur-4 held-out-switch
                                                  tail-only held-out-unweighed
                                                  hold-0.5 change-one-step no-lead
                                                  cfam-horizon-0.5]
                                       [--fault-scores]
                                       [--folds [--fold-minutes 8]] [--latency-cost]

Scoring a vehicle's drives takes minutes to an hour; calibrating and triggering on the
scores takes seconds. This bench scores each drive once (cached under
``bench/_data/replay/<vehicle>/`` by the model files' digests, so that a retrained model is
scored again), then runs ``detection.calibrate_monitor`` on the calibration drives exactly
as ``anomon-forensics calibrate`` does, and applies the triggers
to the unseen drives exactly as ``evaluate`` does, printing per vehicle and channel:

- the calibrated rule, its sensitivity (smallest constant score alarming within 1 s), the
  predicted false alarms per hour and whether the calibration called itself supported;
- false alarms on the unseen nominal drives (measured, per hour);
- event recall and median latency on the channel's own fault class;

and, after the last vehicle, for each variant all channels' predicted false alarms against
those raised on every vehicle's unseen drives together (with ``--folds``, on every
vehicle's folds together): one vehicle's half hour holds too few to test a prediction.

``--candidates`` also prints, per monitor, every CUSUM rule its deviation channel chose from
(reference quantile, episodes, whether a tail was fitted, its shape, the level and the
sensitivity); ``--exponential-tail`` calibrates with every tail fitted as exponential (shape
0) instead of a generalized Pareto one, to see what the shape's estimate decides;
``--calibration-minutes`` calibrates a variant on that much of its nominal driving (its
first 8 minutes are those ``bench/generalisation.py`` calibrated on; more are simulated from
the next seeds), each figure in turn, to see how much driving a target needs.

``--variant`` calibrates as ``calibrate`` does (``shared``, the default) or as one of the
alternatives weighed against it, to see what each changes on every vehicle: ``own-shape``
(each CUSUM candidate its own tail shape, the calibration before they shared one),
``shape-cap-1`` (tails extrapolated up to a shape of 1 instead of 0.5), ``no-seen-guard`` (a
rate rarer than once in the calibration's minutes may get a level under the highest peak
they hold), ``change-one-step`` (the sensor channel's curve change taken from one monitor
step to the next, as before ``sensor.CHANGE_SPAN_S``), ``before-tail-limits`` (both: the
calibration before ``tail.py`` had either limit), ``hold-0.5`` (CFAM's deviation, where the
command lies farther out in the nominal commands than the curve's minimum, measured against
the nearest minimum of the last half second: the bend's exit, where CFAM's minimum falls
back toward straight ahead while the controller still turns), ``shape-median`` (the shared
shape is the median of the fitted candidates' own shapes, not that of the one with the most
episodes), ``deviation-high-references`` (a deviation channel's CUSUM references only at the
95th-99.5th percentiles), ``sensor-high-references`` (the sensor channel's CUSUM references
only at the 95th-99.5th percentiles: sensor faults are large at once) and
``sensor-choice-within`` (the sensor channel's rule chosen among those a persistent score of
``calibrate.SENSOR_FAULT_SCORE`` sets off within a second, as a deviation channel's is among
those its reach allows) and ``sensor-detail-both-sides`` (less image detail than nominal
counts as a sensor fault too, so that CFAM's part sees a black frame); for CFAM's command
scale (``detection/command_scale.py``), ``steering-units`` (no monitor on a command scale,
the calibration before it), ``sfam-scaled`` (SFAM on one too), ``scale-unblurred``,
``scale-blur-0.5``, ``scale-blur-2`` and ``scale-blur-4`` (the commands spread over a tiny
width, half a grid step, two or four steps either way instead of one: on a grid of 61, four
steps are about the one step of the paper's 15); for the expected false alarms,
``held-out-switch`` (the tail's estimate unless the drives left out contradicted it, then
theirs: the estimate before ``detection/held_out.py``), ``tail-only`` (the tail's,
whatever the drives left out raised) and ``held-out-unweighed`` (the drives left out's alarms
counted over their minutes as they are, not weighed by their rules' levels against the
calibrated one's: the estimate before ``alarm_rate.level_weight``); ``cfam-horizon-0.5``
(CFAM's deviation rules ranked by the weakest steady score alarming within 0.5 s, the
controller faults' latency target, instead of 1 s). Each given variant runs in turn. Every
channel's row also prints its frame AUROC and hits at 1 % FPR on each fault of its class, as
``evaluate`` measures them.

``--fault-scores`` prints, per sensor part, the nominal calibration drives' 99th percentile
and highest sensor score and the median score inside each unseen sensor fault: how far a
failing camera moves the part that sees it.

``--folds`` measures calibration on far more nominal driving than a variant's unseen drives
hold, without reading them: the ``--calibration-minutes`` of calibration driving are cut
into folds of ``--fold-minutes``; each fold calibrates, and its rules count their false
alarms on the rest (32 minutes in 8-minute folds: four calibrations, each met by 24 minutes
it never saw). Printed per fold and channel, and for all folds together: the predicted rate
against the measured one.

``--latency-cost`` asks whether a latency target is the score's limit or the calibration's:
for each deviation channel, the highest CUSUM level (over the references calibration chooses
from) at which every unseen fault of its own class alarms within the target latency (0.5 s
for controller faults, 1.0 s for actuator faults), and what that level costs in nominal
episodes per hour of the ``--calibration-minutes`` of calibration driving.

Vehicles and drives: ``shipped`` is the simulator's default car with the shipped monitors,
the calibration drives of ``anomon_forensics.shipped`` and the evaluation set of
``bench/evaluation.py``; the others are the variants of ``bench/generalisation.py``, whose
trained models and drives it reads from ``bench/_data/generalisation/<vehicle>/`` (a
variant not trained there yet is skipped), with ``--nominal-minutes`` of its unseen nominal
drives (those ``bench/generalisation.py`` was run with); ``VARIANT:FOLDER`` reads the models
in that folder of the variant's instead of ``models/`` (another bench's, such as
``compact:cfam_balance0_seed0_mirror``). Nothing here is used to choose a detection
setting on the unseen drives: they are only counted.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.analysis import AnalyzeOptions
from anomon_forensics.detection.calibrate import (
    SCALED_FLOOR,
    calibrate_monitor,
    command_scaled,
    grid_span,
    resolution_floor,
)
from anomon_forensics.detection.channels import SensorChannel, SensorPart
from anomon_forensics.detection.command_scale import SCALED_MONITORS, CommandScale
from anomon_forensics.detection.coverage import beyond_range
from anomon_forensics.detection.tail import poisson_rate_interval
from anomon_forensics.detection.triggers import TriggerRule
from anomon_forensics.evaluation.labels import read_truth
from anomon_forensics.evaluation.metrics import event_outcome, hit_rate, roc_auc
from anomon_forensics.evaluation.run import ChannelScores
from anomon_forensics.evaluation.table import GRACE_S
from anomon_forensics.hashing import path_sha256
from anomon_forensics.models.checkpoint import load_model
from anomon_forensics.monitors import from_record
from anomon_forensics.pipeline import analyze_drive
from anomon_forensics.scoring.energy import curve_minimum

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from generalisation import CALIBRATION_MINUTES, prediction_test  # noqa: E402
from sfam_pooling import pooled_deviation  # noqa: E402

CACHE = ROOT / "bench" / "_data" / "replay"
#: The fault class each channel is meant to catch.
OWN_CLASS = {"cfam": "controller", "sfam": "system", "sensor": "sensor"}
#: The monitors calibrated on a command scale (``--variant steering-units``: none;
#: ``sfam-scaled``: SFAM too).
scaled_monitors: tuple[str, ...] = SCALED_MONITORS


@dataclass
class Drive:
    """One monitor's scores of one drive: ``deviation``, ``detail``, ``stamp_ns`` ``(F,)``,
    ``curves (F, N)`` over ``grid (N,)``, the ``recorded (F,)`` command each score compares,
    its frame interval, SFAM's step in frames, and the truth's faults."""

    deviation: npt.NDArray[np.float64]
    curves: npt.NDArray[np.float32]
    grid: npt.NDArray[np.float64]
    recorded: npt.NDArray[np.float64]
    detail: npt.NDArray[np.float64]
    stamp_ns: npt.NDArray[np.int64]
    interval_ns: int
    lag: int
    faults: list[dict[str, Any]]
    #: The log's name (its cache file's), to say where a false alarm came.
    name: str = ""


def vehicle_sets(
    vehicle: str,
    nominal_minutes: float,
    monitors: tuple[str, ...] = ("cfam", "sfam"),
    calibration_minutes: float = CALIBRATION_MINUTES,
) -> tuple[dict[str, Path], list[Path], list[Path]] | None:
    """The vehicle's model files of ``monitors``, calibration drives and evaluation drives
    (None: the variant has no trained models yet)."""
    if vehicle.partition(":")[0] == "shipped":
        from evaluation import evaluation_set

        from anomon_forensics.shipped import CFAM, SFAM, calibration_drives

        shipped = {"cfam": CFAM, "sfam": SFAM}
        # ``shipped:FOLDER``: another model file of the shipped monitors, kept there.
        kept = vehicle.partition(":")[2]
        if kept:
            shipped = {k: ROOT / "bench" / "_data" / "shipped" / kept / f"{k}.pt" for k in shipped}
        return (
            {k: shipped[k] for k in monitors if shipped[k].is_file()},
            calibration_drives(ROOT / "bench" / "_data" / "shipped"),
            (evaluation_set()),
        )
    import generalisation

    vehicle, _, kept = vehicle.partition(":")
    folder = generalisation.DATA / vehicle
    models = {k: folder / (kept or "models") / f"{k}.pt" for k in monitors}
    models = {k: p for k, p in models.items() if p.is_file()}
    if not models:
        return None
    sets = generalisation.drives(folder, vehicle, nominal_minutes, 2, calibration_minutes)
    return models, sets["calibration"], sets["evaluation"]


def score_log(log: Path, models: dict[str, Any], names: tuple[str, ...]) -> dict[str, Drive]:
    analysis = analyze_drive(log, models.get("cfam"), models.get("sfam"), AnalyzeOptions())
    truth = read_truth(log)["fault_intervals"]
    out = {}
    for name in names:
        result = analysis.monitors[name]
        out[name] = Drive(
            result.deviation,
            result.curves,
            result.grid,
            analysis.plan.steering,
            result.camera_detail,
            analysis.plan.stamp_ns,
            analysis.frame_interval_ns,
            analysis.sfam_stride if name == "sfam" else 1,
            list(truth),
        )
    return out


def save_cached(path: Path, drive: Drive) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        deviation=drive.deviation,
        curves=drive.curves,
        grid=drive.grid,
        recorded=drive.recorded,
        detail=drive.detail,
        stamp_ns=drive.stamp_ns,
        meta=np.array(json.dumps([drive.interval_ns, drive.lag, drive.faults])),
    )


def load_cached(path: Path) -> Drive:
    with np.load(path) as data:
        interval, lag, faults = json.loads(str(data["meta"]))
        return Drive(
            data["deviation"],
            data["curves"],
            data["grid"],
            data["recorded"],
            data["detail"],
            data["stamp_ns"],
            interval,
            lag,
            faults,
            path.stem,
        )


def sensor_scores(norm: Any, drive: Drive) -> npt.NDArray[np.float64]:
    """``(F,)`` a drive's sensor scores under ``norm``, the change taken over the norm's span
    as ``detection.channels`` takes it (``drive.lag`` frames make one of the monitor's steps)."""
    lag = norm.lag(drive.interval_ns, drive.lag)
    return np.asarray(norm.score(drive.curves, lag, drive.detail), dtype=np.float64)


def model_digest(path: Path) -> str:
    """Scores are kept under their model file's digest: a retrained model never meets a
    former model's scores."""
    return path_sha256(path)[:12]


def evaluation_cache(vehicle: str, paths: dict[str, Path]) -> Path:
    """Where the unseen drives' scores by the model files ``paths`` (by monitor) are kept: a
    monitor scored alone reads a log at its own frame interval, so it is kept apart."""
    names = sorted(paths)
    kind = "evaluation" if len(names) > 1 else f"evaluation-{names[0]}-alone"
    digests = "-".join(model_digest(paths[k]) for k in names)
    return CACHE / vehicle.replace(":", "-") / f"{kind}-{digests}"


def scored(
    vehicle: str,
    nominal_minutes: float,
    monitors: tuple[str, ...] = ("cfam", "sfam"),
    calibration_minutes: float = CALIBRATION_MINUTES,
    with_unseen: bool = True,
) -> tuple[dict[str, dict[str, Any]], dict[str, Any]] | None:
    """Per monitor: its record and its calibration drives' scores (each scored alone, as
    ``calibrate`` does); and per monitor the evaluation drives' scores (scored together,
    as ``evaluate`` does; none without ``with_unseen``). Cached."""
    sets = vehicle_sets(vehicle, nominal_minutes, monitors, calibration_minutes)
    if sets is None:
        return None
    paths, calibration, evaluation = sets
    records = {k: load_model(p, (k,)) for k, p in paths.items()}
    loaded = {k: from_record(r, "cpu", paths[k]) for k, r in records.items()}
    folder = CACHE / vehicle.replace(":", "-")
    digests = {k: model_digest(p) for k, p in paths.items()}
    monitors = {k: {"record": r, "calibration": []} for k, r in records.items()}
    for name in records:
        for log in calibration:
            cache = folder / "calibration" / name / digests[name] / f"{log.stem}.npz"
            if not cache.is_file():
                save_cached(cache, score_log(log, {name: loaded[name]}, (name,))[name])
            monitors[name]["calibration"].append(load_cached(cache))
    unseen: dict[str, list[Drive]] = {k: [] for k in records}
    together = evaluation_cache(vehicle, paths)
    for log in evaluation if with_unseen else []:
        caches = {k: together / k / f"{log.stem}.npz" for k in records}
        if not all(c.is_file() for c in caches.values()):
            for name, drive in score_log(log, loaded, tuple(records)).items():
                save_cached(caches[name], drive)
        for name, cache in caches.items():
            unseen[name].append(load_cached(cache))
        print(f"  scored {log.name}", file=sys.stderr, flush=True)
    return monitors, unseen


def _outcomes(
    drives: list[Drive], channels: list[ChannelScores], fault_class: str
) -> dict[str, Any]:
    """Recall and median latency on ``fault_class`` from each drive's channel trigger, and the
    false alarms (incidents) of the nominal drives, as ``evaluate`` counts them."""
    grace = int(GRACE_S * 1e9)
    windows = 0
    missed: dict[str, int] = {}
    by_kind: dict[str, list[float]] = {}  # each fault kind's latencies
    for drive, scores in zip(drives, channels, strict=True):
        for fault in drive.faults:
            if fault.get("fault_class") != fault_class:
                continue
            windows += 1
            outcome = event_outcome(
                scores.trigger,
                drive.stamp_ns,
                int(fault["start_ns"]),
                int(fault["end_ns"]),
                grace,
            )
            kind = str(fault.get("kind", "?"))
            if outcome.detected:
                by_kind.setdefault(kind, []).append(outcome.latency_s)
            else:
                missed[kind] = missed.get(kind, 0) + 1
    latencies = [seconds for caught in by_kind.values() for seconds in caught]
    hits = len(latencies)
    hours = sum(float(d.stamp_ns[-1] - d.stamp_ns[0]) / 3.6e12 for d in drives if not d.faults)
    alarms = sum(c.alarms for d, c in zip(drives, channels, strict=True) if not d.faults)
    alarm_at = [
        f"{d.name} {(d.stamp_ns[first] - d.stamp_ns[0]) / 1e9:.1f} s"
        for d, c in zip(drives, channels, strict=True)
        if not d.faults
        for first, _ in c.runs
    ]
    # Frame AUROC and hits at 1 % FPR per fault of the class, as ``evaluate`` measures them.
    nominal = np.concatenate(
        [c.deviation for d, c in zip(drives, channels, strict=True) if not d.faults]
    )
    nominal = nominal[np.isfinite(nominal)]
    inside: dict[str, list[npt.NDArray[np.float64]]] = {}
    for drive, scores in zip(drives, channels, strict=True):
        for fault in drive.faults:
            if fault.get("fault_class") == fault_class:
                window = (drive.stamp_ns >= int(fault["start_ns"])) & (
                    drive.stamp_ns < int(fault["end_ns"])
                )
                inside.setdefault(str(fault.get("kind", "?")), []).append(scores.deviation[window])
    frames = {}
    for kind, parts in inside.items():
        positive = np.concatenate(parts)
        positive = positive[np.isfinite(positive)]
        if positive.size and nominal.size:
            frames[kind] = (roc_auc(positive, nominal), hit_rate(positive, nominal, 0.01))
    return {
        "frame_auroc": frames,
        "detected": f"{hits}/{windows}",
        "missed": missed,
        "median_latency_s": float(np.median(latencies)) if latencies else None,
        "latencies_by_kind": by_kind,
        "false_alarms": alarms,
        "false_alarm_at": alarm_at,
        "per_hour": alarms / hours if hours else None,
        "nominal_hours": hours,
    }


def pooled(drive: Drive, seconds: float) -> Drive:
    """The drive with its deviation from its curves pooled over the last ``seconds``
    (``scoring.pooling``; 0: as scored)."""
    if seconds <= 0:
        return drive
    window = max(1, round(seconds * 1e9 / drive.interval_ns))
    deviation = pooled_deviation(drive.curves, drive.grid, drive.recorded, window)
    return replace(drive, deviation=np.where(np.isfinite(drive.deviation), deviation, np.nan))


def replay(
    vehicle: str,
    per_hour: float,
    nominal_minutes: float,
    sfam_pooling_s: float = 0.0,
    monitors: tuple[str, ...] = ("cfam", "sfam"),
    calibration_minutes: float = CALIBRATION_MINUTES,
) -> list[dict[str, Any]]:
    found = scored(vehicle, nominal_minutes, monitors, calibration_minutes)
    if found is None:
        print(f"{vehicle}: no trained models under bench/_data/generalisation; skipped")
        return []
    monitors, unseen = found
    if "sfam" in monitors and sfam_pooling_s > 0:
        part = monitors["sfam"]
        part["calibration"] = [pooled(d, sfam_pooling_s) for d in part["calibration"]]
        unseen["sfam"] = [pooled(d, sfam_pooling_s) for d in unseen["sfam"]]
    return calibrated_rows(vehicle, monitors, unseen, per_hour)


#: ``hold-0.5``: how long CFAM's earlier curve minima count (s), and the frame interval of
#: the vehicle being replayed (each vehicle's drives share one).
HOLD_S = 0.0
HOLD_INTERVAL_NS = 50_000_000


def held_gaps(recorded: npt.NDArray[np.float64], best: npt.NDArray[np.float64]) -> Any:
    """``(F,)`` ``|recorded - best|`` of command shares ``(F,)``; where the recorded share lies
    farther from the median (0.5) than the minimum's, the smallest gap to any minimum of the
    last :data:`HOLD_S` seconds (``hold-0.5``). NaN where either share is."""
    gaps = np.abs(recorded - best)
    window = round(HOLD_S * 1e9 / HOLD_INTERVAL_NS)
    outward = np.abs(recorded - 0.5) > np.abs(best - 0.5)
    for lag in range(1, min(window, best.size - 1) + 1):
        earlier = np.abs(recorded[lag:] - best[:-lag])
        held = outward[lag:] & np.isfinite(earlier)
        gaps[lag:] = np.where(held, np.minimum(gaps[lag:], earlier), gaps[lag:])
    return gaps


def held_deviation(self: Any, recorded: Any, best: Any, interval_ns: int = 0) -> Any:
    """``CommandScale.deviation`` measured against the minima of the last ``HOLD_S`` s (no
    lead)."""
    return held_gaps(self.share_below(recorded), self.share_below(best))


def scored_deviation(drive: Drive, detection: dict[str, Any]) -> npt.NDArray[np.float64]:
    """``(F,)`` the deviation a channel of ``detection`` triggers on, as ``analyze`` has it:
    on the command scale where the section has one."""
    if "command_scale" not in detection:
        return drive.deviation
    scale = CommandScale.from_dict(detection["command_scale"])
    best = curve_minimum(drive.curves, drive.grid)
    value = (
        held_deviation(scale, drive.recorded, best)
        if HOLD_S > 0
        else scale.deviation(drive.recorded, best, drive.interval_ns)
    )
    return np.where(np.isfinite(drive.deviation), value, np.nan)


def calibrated_rows(
    vehicle: str,
    monitors: dict[str, dict[str, Any]],
    unseen: dict[str, list[Drive]],
    per_hour: float,
) -> list[dict[str, Any]]:
    """Calibrate each monitor on its ``calibration`` drives as ``calibrate`` does and apply its
    triggers to the ``unseen`` drives as ``evaluate`` does: one row per channel."""
    from anomon_forensics.detection.sensor import SensorNorm

    global HOLD_INTERVAL_NS
    rows = []
    sensor_parts: list[list[SensorPart]] = []  # per monitor, per unseen drive
    sensor_predicted = 0.0
    for name, part in monitors.items():
        record, drives = part["record"], part["calibration"]
        HOLD_INTERVAL_NS = int(np.median([d.interval_ns for d in drives]))
        scaled = name in scaled_monitors
        detection = calibrate_monitor(
            [d.deviation for d in drives],
            [d.curves for d in drives],
            int(np.median([d.interval_ns for d in drives])),
            per_hour,
            floor=resolution_floor(record),
            reach=grid_span(record),
            details=[d.detail for d in drives],
            commands=[(d.recorded, curve_minimum(d.curves, d.grid)) for d in drives]
            if scaled
            else None,
        )
        rule_name = detection["rule"]
        evaluated = unseen[name]
        for channel in ("deviation", "sensor"):
            stored = detection[channel][rule_name]
            rule = TriggerRule.from_dict(stored["trigger"])
            if channel == "deviation":
                scores = [scored_deviation(d, detection) for d in evaluated]
            else:
                norm = SensorNorm.from_dict(detection["sensor"]["norm"])
                scores = [sensor_scores(norm, d) for d in evaluated]
            rules = [rule.at_interval(d.interval_ns) for d in evaluated]
            channels = [ChannelScores.of(s, r) for s, r in zip(scores, rules, strict=True)]
            label = name if channel == "deviation" else f"{name}-sensor"
            estimate = stored["false_alarms"]
            # Nominal alarms whose evidence lies mostly where the drive steers beyond the
            # monitor's training range (``detection.coverage``), where its curves extrapolate.
            beyond = sum(
                beyond_range(d.recorded[first : last + 1], record).mean() > 0.5
                for d, c in zip(evaluated, channels, strict=True)
                if not d.faults
                for first, last in c.runs
            )
            if channel == "sensor":
                sensor_parts.append(
                    [SensorPart(name, sc, r) for sc, r in zip(scores, rules, strict=True)]
                )
                sensor_predicted += estimate["per_hour"]
            rows.append(
                {
                    "vehicle": vehicle,
                    "channel": label,
                    "rule": rule.describe(),
                    "sensitivity": stored["sensitivity"],
                    "predicted_per_hour": estimate["per_hour"],
                    "interval": [estimate["low"], estimate["high"]],
                    "supported": estimate["supported"],
                    "note": estimate["note"],
                    "beyond_range": int(beyond),
                    **_outcomes(
                        evaluated, channels, OWN_CLASS[name if channel == "deviation" else "sensor"]
                    ),
                }
            )
    if not sensor_parts:
        return rows
    part_rows = [r for r in rows if r["channel"].endswith("-sensor")]
    aligned = all(
        len({p.score.size for p in parts}) == 1 for parts in zip(*sensor_parts, strict=True)
    )
    if aligned:  # the channel alarms when any monitor's part does, as in ``analyze``
        drives = next(iter(unseen.values()))
        either = [
            ChannelScores.of_channel(SensorChannel(list(parts)))
            for parts in zip(*sensor_parts, strict=True)
        ]
        outcomes = _outcomes(drives, either, "sensor")
    else:  # monitors scored apart (calibration drives): at most the parts' alarms summed
        outcomes = {**part_rows[0], "false_alarms": sum(r["false_alarms"] for r in part_rows)}
    rows.append(
        {
            **outcomes,
            "vehicle": vehicle,
            "channel": "sensor",
            "rule": "any part" if aligned else "parts summed",
            "beyond_range": sum(r["beyond_range"] for r in part_rows),
            "sensitivity": float("nan"),
            "predicted_per_hour": sensor_predicted,
            "interval": [float("nan"), float("nan")],
            "supported": all(r["supported"] for r in part_rows),
            "note": "",
        }
    )
    return rows


def folds(
    vehicle: str,
    per_hour: float,
    nominal_minutes: float,
    monitors: tuple[str, ...],
    calibration_minutes: float,
    fold_minutes: float = CALIBRATION_MINUTES,
) -> list[float] | None:
    """The variant's ``calibration_minutes`` of calibration driving cut into folds of
    ``fold_minutes``: each fold calibrates, and the false alarms are counted on the
    rest, so that a calibration's predicted rate meets many more nominal minutes than one
    variant's unseen drives hold. The unseen drives are not read. Returns all channels'
    ``[predicted alarms, alarms, hours, beyond]`` over the folds (None: skipped)."""
    found = scored(vehicle, nominal_minutes, monitors, calibration_minutes, with_unseen=False)
    if found is None:
        print(f"{vehicle}: no trained models under bench/_data/generalisation; skipped")
        return None
    parts = found[0]
    size = max(1, round(fold_minutes / 2))  # 120 s drives
    drives = min(len(p["calibration"]) for p in parts.values())
    totals: dict[str, list[float]] = {}  # channel -> [predicted, alarms, hours, beyond] summed
    for fold in range(drives // size):
        inside = range(fold * size, (fold + 1) * size)
        calibrating = {
            name: {
                "record": part["record"],
                "calibration": [part["calibration"][i] for i in inside],
            }
            for name, part in parts.items()
        }
        held = {
            name: [d for i, d in enumerate(part["calibration"][:drives]) if i not in inside]
            for name, part in parts.items()
        }
        rows = calibrated_rows(vehicle, calibrating, held, per_hour)
        channels = [r for r in rows if not r["channel"].endswith("-sensor")]
        rows.append(
            {
                "channel": "all",
                "predicted_per_hour": sum(r["predicted_per_hour"] for r in channels),
                "false_alarms": sum(r["false_alarms"] for r in channels),
                "nominal_hours": channels[0]["nominal_hours"],
                "beyond_range": sum(r["beyond_range"] for r in rows if r["channel"] != "sensor"),
            }
        )
        for row in rows:
            total = totals.setdefault(row["channel"], [0.0, 0.0, 0.0, 0.0])
            total[0] += row["predicted_per_hour"] * row["nominal_hours"]
            total[1] += row["false_alarms"]
            total[2] += row["nominal_hours"]
            total[3] += row["beyond_range"]
            print(
                f"{vehicle:8} fold {fold} ({len(inside) * 2} min) {row['channel']:12} "
                f"predicted {row['predicted_per_hour']:.2g}/h, measured {row['false_alarms']} "
                f"in {row['nominal_hours'] * 60:.0f} min "
                f"({row['false_alarms'] / row['nominal_hours']:.2g}/h)",
                flush=True,
            )
    for channel, (expected, alarms, hours, beyond) in totals.items():
        predicted = expected / hours
        ratio = predicted / (alarms / hours) if alarms else math.inf
        count = round(alarms)
        low, high = poisson_rate_interval(count, hours)
        print(
            f"{vehicle:8} folds together {channel:12} predicted {predicted:.2g}/h "
            f"({expected:.1f} alarms), measured {count} in {hours * 60:.0f} min "
            f"({count / hours:.2g}/h, 90 % interval {low:.2g}-{high:.2g}): "
            f"predicted/measured {ratio:.2g}; {beyond:.0f} mostly beyond the trained range",
            flush=True,
        )
    return totals.get("all")


#: The latency each fault class should alarm within (the issue's targets).
TARGET_LATENCY_S = {"controller": 0.5, "system": 1.0}


def latency_cost(
    vehicle: str, nominal_minutes: float, monitors: tuple[str, ...], calibration_minutes: float
) -> None:
    """What alarming on every fault of a deviation channel's own class within its target
    latency costs: over the CUSUM references calibration chooses from, the highest level at
    which every such fault of the unseen drives alarms in time, and the nominal episodes over
    it per hour of the ``calibration_minutes`` of calibration driving (the fewest of the
    references). A cost above the channel's budget is the score's limit, not the
    calibration's: no level reaching the target rate catches the faults that soon."""
    from anomon_forensics.detection.alarm_rate import CUSUM_QUANTILES, episode_peaks
    from anomon_forensics.detection.triggers import cusum

    found = scored(vehicle, nominal_minutes, monitors, calibration_minutes)
    if found is None:
        return
    parts, unseen = found
    for name, part in parts.items():
        fault_class = OWN_CLASS[name]
        target = TARGET_LATENCY_S[fault_class]
        nominal = [d.deviation for d in part["calibration"]]
        interval = int(np.median([d.interval_ns for d in part["calibration"]]))
        hours = sum(np.isfinite(s).sum() for s in nominal) * interval / 3.6e12
        first = nominal[: max(1, round(CALIBRATION_MINUTES / 2))]  # what calibration reads
        pooled = np.concatenate([s[np.isfinite(s)] for s in first])
        floor = resolution_floor(part["record"])
        faults = [
            (drive, fault)
            for drive in unseen[name]
            for fault in drive.faults
            if fault.get("fault_class") == fault_class
        ]
        kinds = [*sorted({str(f.get("kind")) for _, f in faults}), "all"]
        best: dict[str, tuple[float, float, float]] = {}  # kind -> (cost, level, reference)
        for quantile in CUSUM_QUANTILES:
            reference = max(floor, float(np.quantile(pooled, quantile)), 1e-12)
            peaks = episode_peaks([cusum(s, reference) for s in nominal], 0.0)
            needed: dict[str, list[float]] = {kind: [] for kind in kinds}
            for drive, fault in faults:
                statistic = cusum(drive.deviation, reference, drive.interval_ns / interval)
                start = int(fault["start_ns"])
                soon = (drive.stamp_ns >= start) & (drive.stamp_ns <= start + target * 1e9)
                reached = float(statistic[soon].max(initial=0.0))
                needed[str(fault.get("kind"))].append(reached)
                needed["all"].append(reached)
            for kind, levels in needed.items():
                level = min(levels)
                cost = float(np.count_nonzero(peaks >= level)) / hours
                if kind not in best or cost < best[kind][0]:
                    best[kind] = (cost, level, reference)
        for kind, (cost, level, reference) in best.items():
            count = len([1 for _, f in faults if kind in ("all", f.get("kind"))])
            head = f"{vehicle:8} {name} {kind:14} alarming within {target:g} s on all {count}: "
            if level <= 0:  # some fault gave no evidence that soon at any reference
                print(head + "no level does (no evidence within it at any reference)")
                continue
            print(
                head + f"level {level:.3g} over reference {reference:.3g}, costs {cost:.2g} "
                f"false alarms per hour ({cost * hours:.0f} in {hours * 60:.0f} nominal min)",
                flush=True,
            )


def fault_scores(vehicle: str, nominal_minutes: float, calibration_minutes: float) -> None:
    """Per sensor part: the nominal calibration drives' 99th percentile and highest sensor score,
    and the median score inside each unseen sensor fault's window, under the norm fitted on the
    calibration drives: how far a failing camera moves the part that sees it."""
    from anomon_forensics.detection.sensor import fit_norm

    found = scored(vehicle, nominal_minutes, ("cfam", "sfam"), calibration_minutes)
    if found is None:
        return
    parts, unseen = found
    for name, part in parts.items():
        drives = part["calibration"]
        step = int(np.median([d.interval_ns for d in drives]))
        norm = fit_norm([d.curves for d in drives], [d.detail for d in drives], step)
        nominal = np.concatenate([sensor_scores(norm, d) for d in drives])
        q99, top = np.nanquantile(nominal, [0.99, 1.0])
        medians: dict[str, list[float]] = {}
        for drive in unseen[name]:
            for fault in drive.faults:
                if fault.get("fault_class") != "sensor":
                    continue
                inside = (drive.stamp_ns >= int(fault["start_ns"])) & (
                    drive.stamp_ns <= int(fault["end_ns"])
                )
                score = sensor_scores(norm, drive)[inside]
                medians.setdefault(str(fault["kind"]), []).append(float(np.nanmedian(score)))
        print(
            f"{vehicle:8} {name}-sensor nominal 99th percentile {q99:.2f}, highest {top:.2f}; "
            + ", ".join(f"{k} {' '.join(f'{m:.1f}' for m in v)}" for k, v in medians.items()),
            flush=True,
        )


def print_candidates(
    vehicle: str, nominal_minutes: float, monitors: tuple[str, ...], calibration_minutes: float
) -> None:
    """Every CUSUM candidate of each monitor's deviation channel, as calibration weighs them
    (the scores are those :func:`replay` cached)."""
    from anomon_forensics.detection import alarm_rate

    found = scored(vehicle, nominal_minutes, monitors, calibration_minutes)
    if found is None:
        return
    for name, part in found[0].items():
        drives = part["calibration"]
        scores = [d.deviation for d in drives]
        interval = int(np.median([d.interval_ns for d in drives]))
        per_hour = 0.25  # a deviation channel's share of 1 per hour, as calibrate gives it
        floor = resolution_floor(part["record"])
        if name in scaled_monitors:  # on the nominal commands' scale, as calibrate has it
            commands = [(d.recorded, curve_minimum(d.curves, d.grid)) for d in drives]
            scores, floor = command_scaled(scores, commands, floor, interval), SCALED_FLOOR
        candidates = alarm_rate._fit(scores, "cusum", per_hour, floor, interval, 10)
        for c in candidates:
            tail = c.tail
            sensitivity = alarm_rate._sensitivity(c.rule, 1e9 / interval)
            print(
                f"{vehicle:8} {name} candidate: reference at the {c.choice:g} quantile "
                f"({c.rule.reference:.3g}), {tail.peaks.size} episodes, highest peak "
                f"{tail.peaks.max(initial=0.0):.3g}, "
                + (
                    f"tail fitted on {tail.exceedances} (shape {tail.shape:.2f}, "
                    f"scale {tail.scale:.3g})"
                    if tail.fitted
                    else "no tail fitted"
                )
                + f": level {c.rule.level:.3g}, sensitivity {sensitivity:.3g}",
                flush=True,
            )


VARIANTS = (
    "shared",
    "own-shape",
    "shape-median",
    "deviation-high-references",
    "sensor-high-references",
    "sensor-choice-within",
    "sensor-detail-both-sides",
    "steering-units",
    "sfam-scaled",
    "scale-unblurred",
    "scale-blur-0.5",
    "scale-blur-2",
    "scale-blur-4",
    "held-out-switch",
    "tail-only",
    "held-out-unweighed",
    "shape-cap-1",
    "no-seen-guard",
    "before-tail-limits",
    "hold-0.5",
    "change-one-step",
    "no-lead",
    "cfam-horizon-0.5",
)


def median_shape_source(candidates: list[Any]) -> Any:
    """``shape-median``: the fitted CUSUM candidate whose own tail shape is the median of
    theirs lends it to the others (instead of the one with the most episodes)."""
    fitted = sorted((c for c in candidates if c.tail.fitted), key=lambda c: c.tail.shape)
    return fitted[len(fitted) // 2] if len(fitted) >= 2 else None


def held_out_switch(rate: float, low: float, high: float, alarms: int, hours: float) -> Any:
    """The estimate before the drives left out updated it by Bayes' rule: the tail's, unless
    their alarms contradict it (Poisson, 5 %); then their own rate and the union of intervals."""
    from anomon_forensics.detection.alarm_rate import contradicts
    from anomon_forensics.detection.held_out import RateBelief
    from anomon_forensics.detection.tail import poisson_rate_interval

    if not contradicts(rate, alarms, hours * 60.0):
        return RateBelief(rate, low, high)
    seen_low, seen_high = poisson_rate_interval(alarms, hours)
    return RateBelief(alarms / hours, min(low, seen_low), max(high, seen_high))


def tail_only(rate: float, low: float, high: float, alarms: int, hours: float) -> Any:
    """The fitted tail's estimate, whatever the drives left out raised."""
    from anomon_forensics.detection.held_out import RateBelief

    return RateBelief(rate, low, high)


def use_variant(variant: str) -> None:
    """Calibrate as ``variant`` (:data:`VARIANTS`; the module docstring) from now on."""
    from anomon_forensics.detection import (
        alarm_rate,
        calibrate,
        command_lead,
        command_scale,
        held_out,
        sensor,
        tail,
    )

    importlib.reload(command_lead)
    importlib.reload(sensor)
    importlib.reload(tail)
    importlib.reload(held_out)
    importlib.reload(alarm_rate)
    importlib.reload(command_scale)
    importlib.reload(calibrate)
    global calibrate_monitor, scaled_monitors
    calibrate_monitor = calibrate.calibrate_monitor
    scaled_monitors = {"steering-units": (), "sfam-scaled": ("cfam", "sfam")}.get(
        variant, SCALED_MONITORS
    )
    global HOLD_S
    HOLD_S = 0.5 if variant == "hold-0.5" else 0.0
    if HOLD_S > 0:  # calibration measures its drives against the earlier minima too
        command_scale.CommandScale.deviation = held_deviation  # type: ignore[method-assign]
    if variant == "no-lead":  # CFAM's minimum against the frame's own command only
        command_lead.LEAD_S = 0.0  # type: ignore[assignment]
    if variant == "change-one-step":  # a norm with no span takes the change over one step
        sensor.CHANGE_SPAN_S = None  # type: ignore[assignment]
    if variant in ("shape-cap-1", "before-tail-limits"):  # tails extrapolated up to shape 1
        tail.SHAPE_RANGE = (tail.SHAPE_RANGE[0], 1.0)
    if variant in ("no-seen-guard", "before-tail-limits"):  # levels under peaks seen allowed
        tail.TailFit.above_seen = lambda self, per_hour: 0.0  # type: ignore[method-assign]
    if variant.startswith("scale-"):  # the commands' distribution blurred by another width
        factor = {
            "scale-unblurred": 1e-6,
            "scale-blur-0.5": 0.5,
            "scale-blur-2": 2.0,
            "scale-blur-4": 4.0,
        }[variant]
        fit = command_scale.fit_scale

        def blurred(commands: Any, step: float, *lead: Any) -> Any:
            return fit(commands, step * factor, *lead)

        command_scale.fit_scale = blurred  # type: ignore[assignment]
        calibrate.fit_scale = blurred  # type: ignore[assignment]
    elif variant == "held-out-unweighed":  # every held-out minute counted at the rule's level
        alarm_rate.level_weight = lambda tail, level, own_level: 1.0  # type: ignore[assignment]
    elif variant in ("held-out-switch", "tail-only"):
        alarm_rate.updated_rate = (  # type: ignore[assignment]
            held_out_switch if variant == "held-out-switch" else tail_only
        )
    elif variant == "own-shape":
        alarm_rate._shape_source = lambda candidates: None  # type: ignore[assignment]
        alarm_rate._shared_shape = lambda candidates, per_hour: candidates  # type: ignore[assignment]
    elif variant == "sensor-detail-both-sides":  # less image detail than nominal counts too
        sensor.SIDES = np.where(np.array(sensor.FEATURES) == "detail", 0.0, sensor.SIDES)
    elif variant == "shape-median":
        alarm_rate._shape_source = median_shape_source  # type: ignore[assignment]
    elif variant == "cfam-horizon-0.5":  # CFAM's rules ranked by what alarms within 0.5 s
        channel = alarm_rate.calibrate_channel

        def controller_horizon(*args: Any, **kwargs: Any) -> Any:
            if kwargs.get("floor") != calibrate.SCALED_FLOOR:  # not a command-scaled deviation
                return channel(*args, **kwargs)
            alarm_rate.HORIZON_S = 0.5
            try:
                return channel(*args, **kwargs)
            finally:
                alarm_rate.HORIZON_S = 1.0

        calibrate.calibrate_channel = controller_horizon  # type: ignore[assignment]
    elif variant == "deviation-high-references" or variant.startswith("sensor-"):
        channel = alarm_rate.calibrate_channel
        sensor_side = variant.startswith("sensor-")

        def one_side(*args: Any, **kwargs: Any) -> Any:
            if (kwargs.get("fault_score") is not None) != sensor_side:  # as calibrate does
                return channel(*args, **kwargs)
            if variant == "sensor-choice-within":
                return channel(*args, **{**kwargs, "reach": kwargs["fault_score"]})
            kept = alarm_rate.CUSUM_QUANTILES
            alarm_rate.CUSUM_QUANTILES = tuple(q for q in kept if q >= 0.95)
            try:
                return channel(*args, **kwargs)
            finally:
                alarm_rate.CUSUM_QUANTILES = kept

        calibrate.calibrate_channel = one_side  # type: ignore[assignment]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--vehicles", nargs="+", default=["shipped", "compact", "shuttle", "sedan", "van"]
    )
    parser.add_argument("--false-alarms-per-hour", type=float, default=1.0)
    parser.add_argument("--nominal-minutes", type=float, default=16.0)
    parser.add_argument(
        "--sfam-pooling-s",
        type=float,
        nargs="+",
        default=[0.0],
        help="pool SFAM's curves over this many seconds before its deviation (each in turn)",
    )
    parser.add_argument(
        "--calibration-minutes",
        type=float,
        nargs="+",
        default=[CALIBRATION_MINUTES],
        help="calibrate on this much nominal driving of the variant, 120 s drives (each in turn)",
    )
    parser.add_argument("--monitors", nargs="+", choices=("cfam", "sfam"), default=["cfam", "sfam"])
    parser.add_argument("--candidates", action="store_true")
    parser.add_argument("--exponential-tail", action="store_true")
    parser.add_argument("--variant", nargs="+", choices=VARIANTS, default=["shared"])
    parser.add_argument(
        "--fault-scores",
        action="store_true",
        help="each sensor part's nominal scores and its median score in each sensor fault",
    )
    parser.add_argument(
        "--latency-cost",
        action="store_true",
        help="what catching every fault of a deviation channel's class within its target "
        "latency costs in false alarms per hour of the --calibration-minutes",
    )
    parser.add_argument(
        "--folds",
        action="store_true",
        help="cut --calibration-minutes of calibration driving into folds: each calibrates, "
        "the rest counts its false alarms (the unseen drives are not read)",
    )
    parser.add_argument("--fold-minutes", type=float, default=CALIBRATION_MINUTES)
    args = parser.parse_args()
    monitors = tuple(args.monitors)
    settings = [
        (w, v, s, c)
        for w in args.variant
        for v in args.vehicles
        for s in args.sfam_pooling_s
        for c in args.calibration_minutes
    ]
    in_use = None
    #: per variant: [predicted alarms, alarms, hours, vehicles] on the unseen drives
    pooled_by_variant: dict[str, list[float]] = {}
    for variant, vehicle, seconds, calibrating in settings:
        if variant != in_use:
            use_variant(variant)
            in_use = variant
            if len(args.variant) > 1 or variant != "shared":
                print(f"# calibrated as {variant}", flush=True)
            if args.exponential_tail:
                from anomon_forensics.detection import tail

                tail.fit_gpd = lambda excess: (0.0, float(np.mean(excess)))  # type: ignore[assignment]
        per_hour, minutes = args.false_alarms_per_hour, args.nominal_minutes
        if args.folds:
            met = folds(vehicle, per_hour, minutes, monitors, calibrating, args.fold_minutes)
            if met is not None:
                together = pooled_by_variant.setdefault(f"{variant}, folds", [0.0, 0, 0.0, 0])
                for i, value in enumerate((*met[:3], 1)):
                    together[i] += value
            continue
        if args.latency_cost:
            latency_cost(vehicle, minutes, monitors, calibrating)
            continue
        if args.fault_scores:
            fault_scores(vehicle, minutes, calibrating)
            continue
        rows = replay(vehicle, per_hour, minutes, seconds, monitors, calibrating)
        if len(args.sfam_pooling_s) > 1 or seconds > 0:
            print(f"{vehicle}: SFAM curves pooled over {seconds:g} s", flush=True)
        if len(args.calibration_minutes) > 1 or calibrating != CALIBRATION_MINUTES:
            print(f"{vehicle}: calibrated on {calibrating:g} min of nominal driving", flush=True)
        for row in rows:
            latency = row["median_latency_s"]
            low, high = row["interval"]
            print(
                f"{row['vehicle']:8} {row['channel']:12} {row['rule']:38} "
                f"sens {row['sensitivity']:.3g}  predicted {row['predicted_per_hour']:.2g}/h "
                f"({low:.2g}-{high:.2g}) "
                f"{'supported' if row['supported'] else 'UNSUPPORTED'}  "
                f"measured {row['false_alarms']} ({row['per_hour']:.2g}/h)  "
                f"own faults {row['detected']}"
                + (f" at {latency:.2f} s" if latency is not None else "")
                + "".join(f", missed {n} {kind}" for kind, n in row["missed"].items()),
                flush=True,
            )
            if row.get("frame_auroc"):
                print(
                    "         frame AUROC (hits at 1 % FPR): "
                    + ", ".join(
                        f"{kind} {auroc:.3f} ({hits:.2f})"
                        for kind, (auroc, hits) in row["frame_auroc"].items()
                    )
                )
            if row["note"]:
                print(f"         note: {row['note']}")
            if row.get("false_alarm_at"):
                print(f"         false alarms from: {', '.join(row['false_alarm_at'])}")
        if args.candidates:
            print_candidates(vehicle, minutes, monitors, calibrating)
        channels = [r for r in rows if not r["channel"].endswith("-sensor")]
        if channels:
            alarms = sum(r["false_alarms"] for r in channels)
            predicted = sum(r["predicted_per_hour"] for r in channels)
            hours = channels[0]["nominal_hours"]
            print(
                f"{vehicle:8} all channels: predicted {predicted:.2g}/h, measured {alarms} "
                f"in {hours * 60:.0f} min ({alarms / hours:.2g}/h)",
                flush=True,
            )
            together = pooled_by_variant.setdefault(variant, [0.0, 0, 0.0, 0])
            together[0] += predicted * hours
            together[1] += alarms
            together[2] += hours
            together[3] += 1
    for variant, (expected, alarms, hours, vehicles) in pooled_by_variant.items():
        print(pooled_line(variant, expected, round(alarms), hours, int(vehicles)), flush=True)


def pooled_line(variant: str, expected: float, alarms: int, hours: float, vehicles: int) -> str:
    """All vehicles' unseen nominal driving together, all channels: the false alarms their
    calibrations predicted against those raised. One vehicle's half hour holds too few alarms
    to test a prediction; together they can."""
    low, high, as_few, as_many = prediction_test(alarms, hours, expected)
    ratio = expected / alarms if alarms else math.inf
    return (
        f"{vehicles} vehicles together ({variant}), all channels: predicted {expected:.1f} "
        f"alarms in {hours:.2f} h ({expected / hours:.2g}/h), measured {alarms} "
        f"({alarms / hours:.2g}/h, 90 % interval {low:.2g}-{high:.2g}): predicted/measured "
        f"{ratio:.2g}; as few with probability {as_few:.2g}, as many with {as_many:.2g} if "
        "the predictions held"
    )


if __name__ == "__main__":
    main()
