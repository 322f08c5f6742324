"""How soon an actuator fault can be seen at all: SFAM's calibrated rule on the wheel's own gap.

    python bench/fault_visibility.py [--variants compact shuttle van sedan truck shipped]

SFAM scores how far the recorded command lies from the command the next frame shows was
executed. An oracle SFAM, whose deviation is exactly that gap (the recorded command against
the wheel's angle times the road's grip, from the simulator's truth, in the vehicle's
steering units) and nothing else, predicts perfectly. Its CUSUM rule, as ``calibrate`` set
it on the vehicle's nominal drives (``models/sfam.pt``), is applied to that gap frame by
frame: its latency is what the rule makes of the fault's own effect, without the errors of a
real predictor (which can add evidence as well as hide it). A stuck wheel held where the
controller was steering shows no gap until the controller turns away from it, and a gap
under the rule's reference gathers no evidence at all.

Prints, per vehicle, the rule (reference, level, the weakest steady gap it raises within 1 s
and 2 s); per actuator fault drive, when the gap first exceeds the reference and when the
oracle alarms (seconds from onset; ``-`` where it never does within the window and the 0.5 s
after it that ``evaluate`` counts), and the gap 0.5 s and 1.0 s into the fault as multiples
of the reference; then per fault kind the
oracle's median latency beside SFAM's measured one (``bench/results/generalisation.json``;
for ``shipped``, the default vehicle's shipped SFAM on ``bench/evaluation.py``'s drives,
``bench/results/evaluation/detection.csv``). Reads logs' truth files and model files only.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
import sys
from pathlib import Path
from typing import Any

import numpy as np

from anomon_forensics.detection.calibrate import stored_rule
from anomon_forensics.models.checkpoint import load_model

ROOT = Path(__file__).resolve().parents[1]
GENERALISATION = ROOT / "bench" / "_data" / "generalisation"
EVALUATION = ROOT / "bench" / "_data" / "evaluation"
FIGURES = ROOT / "bench" / "results" / "generalisation.json"
EVALUATION_FIGURES = ROOT / "bench" / "results" / "evaluation" / "detection.csv"
ACTUATOR_FAULTS = ("actuator-stuck", "actuator-bias", "low-friction")
#: ``evaluate`` counts an alarm this long after a fault's window as its detection.
GRACE_S = 0.5


def effective_steering(frames: dict[str, Any], in_fault: np.ndarray) -> np.ndarray:
    """``(F,)`` the steering the vehicle turns by, as a normalised command: the wheel's angle
    times the road's grip. The truth's ``executed`` is the actuator's target times the grip,
    ``wheel`` the angle reached (slewing at the steering rate), so the grip of a fault's
    window is their commands' ratio there; outside it the road grips fully."""
    recorded = np.asarray(frames["recorded"])
    executed = np.asarray(frames["executed"])
    wheel = np.asarray(frames["wheel"])
    steering = in_fault & (np.abs(recorded) > 0.01)
    ratios = executed[steering] / recorded[steering]
    # A stuck wheel or a bias moves the target away from the command: the road still grips.
    grip = float(np.median(ratios)) if ratios.size and np.ptp(ratios) < 0.05 else 1.0
    return wheel * np.where(in_fault, grip, 1.0)


def oracle_latency(truth: dict[str, Any], rule: Any) -> dict[str, float | None]:
    """When the gap first exceeds the rule's reference and when the rule alarms on the gap
    (seconds from the fault's onset), and the gap 0.5 s and 1 s in over the reference."""
    frames = truth["frames"]
    stamps = np.asarray(frames["stamp_ns"], dtype=np.int64)
    scale = float(truth.get("vehicle_variant", {}).get("steering_scale", 1.0))
    fault = truth["fault_intervals"][0]
    start, end = int(fault["start_ns"]), int(fault["end_ns"])
    recorded = np.asarray(frames["recorded"])
    gap = scale * np.abs(recorded - effective_steering(frames, (stamps >= start) & (stamps < end)))
    interval = int(np.median(np.diff(stamps)))
    window = (stamps >= start) & (stamps < end + int(GRACE_S * 1e9))
    score = np.where(window, gap, 0.0)  # no gap outside the fault: an oracle raises no other
    fired = np.flatnonzero(rule.at_interval(interval).fires(score) & window)
    over = np.flatnonzero((gap > rule.reference) & window)

    def seconds(index: np.ndarray) -> float | None:
        return None if index.size == 0 else (int(stamps[index[0]]) - start) / 1e9

    def ratio_at(offset_s: float) -> float:
        index = min(int(np.searchsorted(stamps, start + int(offset_s * 1e9))), stamps.size - 1)
        return float(gap[index] / rule.reference)

    return {
        "over_reference_s": seconds(over),
        "alarm_s": seconds(fired),
        "gap_at_0.5s": ratio_at(0.5),
        "gap_at_1s": ratio_at(1.0),
    }


def measured_latencies(vehicle: str) -> dict[str, float | None]:
    """SFAM's median latency per actuator fault as the benches measured it."""
    if vehicle == "shipped":
        if not EVALUATION_FIGURES.is_file():
            return {}
        with EVALUATION_FIGURES.open(newline="") as table:
            rows = [r for r in csv.DictReader(table) if r["monitor"] == "sfam"]
        return {r["scenario"]: float(r["median_latency_s"] or "nan") for r in rows}
    if not FIGURES.is_file():
        return {}
    for row in json.loads(FIGURES.read_text()):
        if row["vehicle"] == vehicle:
            return {
                str(r["scenario"]): r["median_latency_s"]
                for r in row["classes"]["system"]
                if r["channel"] == "sfam"
            }
    return {}


def vehicle_paths(vehicle: str) -> tuple[Path, list[Path]]:
    """The vehicle's SFAM model file and its actuator fault drives."""
    if vehicle == "shipped":
        from anomon_forensics.shipped import SFAM

        folder, model = EVALUATION, SFAM
    else:
        folder = GENERALISATION / vehicle
        model = folder / "models" / "sfam.pt"
    drives = sorted(p for kind in ACTUATOR_FAULTS for p in folder.glob(f"{kind}[0-9]*.mcap"))
    return model, drives


def describe(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--variants", nargs="+", default=["compact", "shuttle", "van", "sedan", "truck", "shipped"]
    )
    args = parser.parse_args()
    for vehicle in args.variants:
        model, drives = vehicle_paths(vehicle)
        if not model.is_file() or not drives:
            print(f"{vehicle}: no SFAM model or no actuator fault drives here; skipped")
            continue
        rule = stored_rule(load_model(model, "sfam"), "deviation", "cusum")
        if rule is None:
            print(f"{vehicle}: its SFAM model has no calibrated rule; skipped")
            continue
        steady = f", {rule.steady_text(rule.interval_ns)}" if rule.interval_ns else ""
        print(f"{vehicle}: SFAM {rule.describe()}{steady}")
        by_kind: dict[str, list[float | None]] = {}
        for drive in drives:
            truth = json.loads(Path(f"{drive}.truth.json").read_text())
            found = oracle_latency(truth, rule)
            by_kind.setdefault(str(truth["scenario"]), []).append(found["alarm_s"])
            over, alarm = describe(found["over_reference_s"]), describe(found["alarm_s"])
            print(
                f"  {drive.stem:20s} gap over the reference from {over} s, oracle alarm at"
                f" {alarm} s; gap / reference at 0.5 s {found['gap_at_0.5s']:.2f},"
                f" at 1 s {found['gap_at_1s']:.2f}"
            )
        measured = measured_latencies(vehicle)
        for kind, latencies in by_kind.items():
            caught = [x for x in latencies if x is not None]
            median = describe(statistics.median(caught)) if caught else "-"
            print(
                f"  {kind:20s} oracle {len(caught)}/{len(latencies)}, median {median} s;"
                f" SFAM measured median {describe(measured.get(kind))} s"
            )
    sys.stdout.flush()


if __name__ == "__main__":
    main()
