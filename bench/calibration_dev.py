"""Calibration measured on drives set aside for development, in seconds instead of a full
evaluation.

    python bench/calibration_dev.py [--variants compact shuttle] [--false-alarms-per-hour 1]
                                    [--candidates]

Needs each variant's trained models from ``bench/generalisation.py`` (its ``models/``). Once
per variant, into ``bench/_data/generalisation/<variant>/``: simulates eight 120 s nominal
development drives (``dev5000``-``dev5007``, seeds shared with no other drive) and caches,
under ``scores/``, the calibration drives as ``calibrate`` scores them (each monitor alone)
and the development and fault drives as ``evaluate`` does (both monitors in one pass). Then,
with the code as it is, calibrates both monitors on the calibration drives exactly as
``calibrate`` does and prints per variant: the incidents on the development drives (every
channel together, as the report counts them) beside the rate calibration predicted, each
channel's alarms, and event recall and median latency of each channel on its own fault
class. ``--candidates`` also prints every CUSUM candidate of each channel on the calibration
drives, with the alarms the drives left out in turn raised under it. The generalisation
bench's unseen nominal drives are never read here: they stay the test set of a change tuned
on these.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch

from anomon_forensics.analysis import AnalyzeOptions
from anomon_forensics.calibration import Scored, detection_for, scorer
from anomon_forensics.detection import alarm_rate
from anomon_forensics.detection.calibrate import (
    DEVIATION_SHARE,
    MONITOR_SHARE,
    resolution_floor,
)
from anomon_forensics.detection.channels import (
    DetectionOptions,
    deviation_channel,
    sensor_channel,
)
from anomon_forensics.detection.incidents import find_incidents
from anomon_forensics.detection.sensor import cross_fitted_scores
from anomon_forensics.detection.triggers import alarm_runs
from anomon_forensics.drive import DriveOptions
from anomon_forensics.evaluation.metrics import event_outcome
from anomon_forensics.evaluation.table import GRACE_S
from anomon_forensics.monitors import from_record
from anomon_forensics.pipeline import analyze_drive
from anomon_forensics.scoring.drive_pass import MonitorScores
from anomon_forensics.simulate import SimConfig, simulate

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "_data" / "generalisation"
RESULTS = ROOT / "bench" / "results" / "calibration_dev.txt"
MONITORS = ("cfam", "sfam")
#: The channel meant to catch each fault class.
OWN = {"controller": "cfam", "system": "sfam", "sensor": "sensor"}
DEV_SEEDS = range(5000, 5008)
FAULT_PREFIXES = (
    "late-right",
    "early-left",
    "actuator",
    "low-friction",
    "frozen",
    "blackout",
    "noise",
)


def records(folder: Path) -> dict[str, dict[str, Any]]:
    return {
        kind: torch.load(folder / "models" / f"{kind}.pt", weights_only=True) for kind in MONITORS
    }


def _save_scored(target: Path, scored: Scored) -> None:
    assert scored.curves is not None
    assert scored.detail is not None
    np.savez_compressed(
        target,
        deviation=scored.deviation,
        curves=scored.curves,
        detail=scored.detail,
        interval_ns=scored.interval_ns,
        recorded=scored.recorded,
        best=scored.best,
    )


def _save_analysis(target: Path, log: Path, cfam: Any, sfam: Any) -> None:
    analysis = analyze_drive(log, cfam, sfam, AnalyzeOptions())
    arrays: dict[str, Any] = {
        "stamp_ns": analysis.plan.stamp_ns,
        "interval_ns": analysis.frame_interval_ns,
        "stride": analysis.sfam_stride,
        "truth": json.dumps(json.loads(Path(f"{log}.truth.json").read_text())["fault_intervals"]),
        "steering": analysis.plan.steering,
    }
    for name, channel in analysis.monitors.items():
        arrays[f"{name}_best"] = channel.best
        arrays[f"{name}_deviation"] = channel.deviation
        arrays[f"{name}_curves"] = channel.curves
        arrays[f"{name}_detail"] = channel.camera_detail
    np.savez_compressed(target, **arrays)


def cache(folder: Path, vehicle: str) -> None:
    """Simulate the development drives and score every drive this bench reads, once."""
    for seed in DEV_SEEDS:
        path = folder / f"dev{seed}.mcap"
        if not path.exists():
            simulate(path, SimConfig(scenario="nominal", seed=seed, seconds=120.0, vehicle=vehicle))
    scores = folder / "scores"
    scores.mkdir(exist_ok=True)
    found = records(folder)
    for kind in MONITORS:
        score = scorer(found[kind], "cpu", DriveOptions(), folder / "models" / f"{kind}.pt")
        for log in sorted(folder.glob("calibrate*.mcap")):
            target = scores / f"{log.stem}.{kind}.npz"
            if not target.exists():
                _save_scored(target, score(log))
    cfam, sfam = (from_record(found[k], "cpu", folder / "models" / f"{k}.pt") for k in MONITORS)
    measured = [folder / f"dev{seed}.mcap" for seed in DEV_SEEDS] + [
        log for log in sorted(folder.glob("*.mcap")) if log.name.startswith(FAULT_PREFIXES)
    ]
    for log in measured:
        target = scores / f"{log.stem}.both.npz"
        if not target.exists():
            _save_analysis(target, log, cfam, sfam)


def calibrated(folder: Path, per_hour: float) -> dict[str, dict[str, Any]]:
    """Both monitors' records with the detection ``calibrate`` gives on the calibration drives."""
    out = {}
    for kind, record in records(folder).items():
        drives: list[Scored] = []
        for path in sorted((folder / "scores").glob(f"calibrate*.{kind}.npz")):
            z = np.load(path)
            if "recorded" not in z:
                raise SystemExit(f"{path}: cached before the command scale; delete it to rescore")
            drives.append(
                Scored(
                    z["deviation"],
                    z["curves"],
                    z["detail"],
                    int(z["interval_ns"]),
                    recorded=z["recorded"],
                    best=z["best"],
                )
            )
        out[kind] = {**record, "detection": detection_for(record, drives, per_hour, 10)}
    return out


def channels(found: dict[str, dict[str, Any]], z: Any) -> dict[str, Any]:
    """Every channel of one cached analysis under ``found``'s detection, as ``analyze``."""
    interval = int(z["interval_ns"])
    options = DetectionOptions()
    if "steering" not in z:
        raise SystemExit("an analysis cached before the command scale; delete scores/ to rescore")
    scores = {
        k: MonitorScores(
            k,
            np.zeros(1),
            z[f"{k}_curves"],
            z[f"{k}_best"],
            z[f"{k}_deviation"],
            z[f"{k}_detail"],  # the input's detail, unread: the calibration reads the camera's
            z[f"{k}_detail"],
            found[k],
        )
        for k in MONITORS
    }
    out: dict[str, Any] = {
        k: deviation_channel(s, options, interval, z["steering"]) for k, s in scores.items()
    }
    sensor = sensor_channel(scores, options, interval, int(z["stride"]))
    if sensor is not None:
        out["sensor"] = sensor
    return out


def measure(folder: Path, found: dict[str, dict[str, Any]]) -> dict[str, Any]:
    seconds, incidents = 0.0, 0
    alarms = {"cfam": 0, "sfam": 0, "sensor": 0}
    latencies: dict[str, list[float | None]] = {}
    for path in sorted((folder / "scores").glob("*.both.npz")):
        z = np.load(path)
        found_channels = channels(found, z)
        faults = json.loads(str(z["truth"]))
        if path.name.startswith("dev"):
            seconds += float(z["stamp_ns"][-1] - z["stamp_ns"][0]) / 1e9
            for name, channel in found_channels.items():
                alarms[name] += len(alarm_runs(channel.trigger, channel.onset))
            incidents += len(find_incidents(found_channels, z["stamp_ns"]))
        for fault in faults:
            own = found_channels[OWN[fault["fault_class"]]]
            outcome = event_outcome(
                own.trigger,
                z["stamp_ns"],
                int(fault["start_ns"]),
                int(fault["end_ns"]),
                int(GRACE_S * 1e9),
            )
            latencies.setdefault(fault["kind"], []).append(
                outcome.latency_s if outcome.detected else None
            )
    predicted = sum(
        float(r["detection"][c][r["detection"]["rule"]]["false_alarms"]["per_hour"])
        for r in found.values()
        for c in ("deviation", "sensor")
    )
    hours = seconds / 3600
    return {
        "minutes": seconds / 60,
        "incidents": incidents,
        "per_hour": incidents / hours if hours else float("nan"),
        "predicted_per_hour": predicted,
        "alarms": alarms,
        "faults": {
            kind: {
                "detected": sum(x is not None for x in values),
                "windows": len(values),
                "median_latency_s": (
                    float(np.median([x for x in values if x is not None]))
                    if any(x is not None for x in values)
                    else None
                ),
            }
            for kind, values in sorted(latencies.items())
        },
    }


def print_candidates(
    vehicle: str, folder: Path, found: dict[str, dict[str, Any]], per_hour: float
) -> None:
    """Every CUSUM candidate of each monitor's channels on the calibration drives, as
    calibration weighs them, with the alarms the drives left out in turn raised under it and
    whether they contradict its fitted tail; ``*`` marks the rule calibration kept in
    ``found`` (:func:`calibrated`)."""
    monitor_share = per_hour * MONITOR_SHARE  # calibrate's split of the target
    for kind, record in found.items():
        drives = [np.load(p) for p in sorted((folder / "scores").glob(f"calibrate*.{kind}.npz"))]
        interval = int(np.median([int(z["interval_ns"]) for z in drives]))
        sensor = cross_fitted_scores([z["curves"] for z in drives], [z["detail"] for z in drives])
        channels = {
            "deviation": (
                [z["deviation"] for z in drives],
                resolution_floor(record),
                monitor_share * DEVIATION_SHARE,
            ),
            "sensor": (sensor, 0.0, monitor_share * (1 - DEVIATION_SHARE)),
        }
        for channel, (scores, floor, channel_share) in channels.items():
            kept = record["detection"][channel]["cusum"]["trigger"]
            for c in alarm_rate._fit(scores, "cusum", channel_share, floor, interval, 10):
                check = alarm_rate._leave_one_out(
                    scores, "cusum", c.choice, channel_share, floor, interval, 10
                )
                assert check is not None
                contradicted = alarm_rate.contradicts(c.tail.rate(c.rule.level), *check)
                mark = "*" if c.rule.as_dict() == kept else " "
                print(
                    f"{mark} {vehicle} {kind} {channel}: reference at the {c.choice:g} quantile "
                    f"({c.rule.reference:.3g}), level {c.rule.level:.3g}, sensitivity "
                    f"{alarm_rate._sensitivity(c.rule, 1e9 / interval):.3g}; drives left out "
                    f"raised {check[0]} in {check[1]:.0f} min"
                    + (", contradicting its tail" if contradicted else ""),
                    flush=True,
                )


def line(vehicle: str, figures: dict[str, Any]) -> str:
    faults = ", ".join(
        f"{kind} {f['detected']}/{f['windows']}"
        + (f" {f['median_latency_s']:.2f} s" if f["median_latency_s"] is not None else "")
        for kind, f in figures["faults"].items()
    )
    channels_text = ", ".join(f"{k} {v}" for k, v in figures["alarms"].items())
    return (
        f"{vehicle}: {figures['incidents']} incidents in {figures['minutes']:.0f} min of "
        f"development driving ({figures['per_hour']:.1f} per hour; {channels_text}), "
        f"predicted {figures['predicted_per_hour']:.1f} per hour; {faults}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["compact", "shuttle"])
    parser.add_argument("--false-alarms-per-hour", type=float, default=1.0)
    parser.add_argument(
        "--candidates",
        action="store_true",
        help="Also print every CUSUM candidate of each channel with its leave-one-out check.",
    )
    args = parser.parse_args()
    lines = []
    for vehicle in args.variants:
        folder = DATA / vehicle
        if not (folder / "models" / "sfam.pt").is_file():
            raise SystemExit(f"{folder}: no trained models; run bench/generalisation.py first")
        cache(folder, vehicle)
        found = calibrated(folder, args.false_alarms_per_hour)
        if args.candidates:
            print_candidates(vehicle, folder, found, args.false_alarms_per_hour)
        lines.append(line(vehicle, measure(folder, found)))
        print(lines[-1], flush=True)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
