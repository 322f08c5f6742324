"""How soon a fault can be seen at all: each monitor's calibrated rule on the fault's own gap.

    python bench/fault_visibility.py [--variants compact shuttle van sedan truck shipped]
                                     [--monitors cfam sfam]

A monitor scores how far the recorded command lies from the one its curve's minimum names:
CFAM the command the view calls for, SFAM the command the next frame shows was executed. An
oracle monitor names that command exactly, from the simulator's truth, and nothing else:

- CFAM's oracle, on controller faults: the command the nominal controller gave in the same
  state (``intended``, the controller's output before the fault replaced it), measured as
  CFAM's deviation is (on the nominal commands' scale, with its lead, as the model file
  stores them);
- SFAM's oracle, on actuator faults: the steering the vehicle turns by, the wheel's angle
  times the road's grip, in the vehicle's steering units.

It predicts perfectly. The monitor's CUSUM rule, as ``calibrate`` set it on the vehicle's
nominal drives (``models/*.pt``; the shipped monitors for ``shipped``), is applied to that
score frame by frame inside each fault's window and the 0.5 s after it that ``evaluate``
counts: its latency is what the rule makes of the fault's own effect, without the errors of
a real monitor (which can add evidence as well as hide it). A stuck wheel held where the
controller was steering shows no gap until the controller turns away from it, a command
frozen in a bend none until the road straightens, and a gap under the rule's reference
gathers no evidence at all.

The actuator faults' truth files are those of ``bench/generalisation.py`` and
``bench/evaluation.py``; the controller faults are simulated again from the same seeds into
``bench/_data/fault_visibility/`` (truth files from before ``intended`` lack it; the
recorded commands are checked to be the same).

Prints, per vehicle and monitor, the rule (reference, level, the weakest steady score it
raises within 1 s and 2 s); per fault drive, when the score first exceeds the reference and
when the oracle alarms (seconds from onset; ``-`` where it never does), and the score 0.5 s
and 1.0 s into the fault as multiples of the reference; then per fault kind the oracle's
median latency beside the monitor's measured one (``bench/results/generalisation.json``; for
``shipped``, ``bench/results/evaluation/detection.csv``). Seconds of simulation a vehicle.
"""

from __future__ import annotations

import argparse
import csv
import json
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.detection.calibrate import stored_command_scale, stored_rule
from anomon_forensics.detection.triggers import TriggerRule
from anomon_forensics.models.checkpoint import load_model
from anomon_forensics.simulate import SimConfig, simulate

ROOT = Path(__file__).resolve().parents[1]
GENERALISATION = ROOT / "bench" / "_data" / "generalisation"
EVALUATION = ROOT / "bench" / "_data" / "evaluation"
SIMULATED = ROOT / "bench" / "_data" / "fault_visibility"
FIGURES = ROOT / "bench" / "results" / "generalisation.json"
EVALUATION_FIGURES = ROOT / "bench" / "results" / "evaluation" / "detection.csv"
#: ``evaluate`` counts an alarm this long after a fault's window as its detection.
GRACE_S = 0.5
FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Monitor:
    name: str
    faults: tuple[str, ...]
    #: The fault class's key in ``generalisation.json``.
    fault_class: str


MONITORS = {
    "cfam": Monitor("cfam", ("late-right", "early-left", "stale-command"), "controller"),
    "sfam": Monitor("sfam", ("actuator-stuck", "actuator-bias", "low-friction"), "system"),
}


def effective_steering(frames: dict[str, Any], in_fault: npt.NDArray[np.bool_]) -> FloatArray:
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
    return np.asarray(wheel * np.where(in_fault, grip, 1.0), dtype=np.float64)


def oracle_score(
    monitor: str, truth: dict[str, Any], record: dict[str, Any], interval_ns: int
) -> FloatArray:
    """``(F,)`` the oracle's deviation on the truth's frames, on the monitor's own scale."""
    frames = truth["frames"]
    units = float(truth.get("vehicle_variant", {}).get("steering_scale", 1.0))
    recorded = units * np.asarray(frames["recorded"], dtype=np.float64)
    if monitor == "sfam":
        stamps = np.asarray(frames["stamp_ns"], dtype=np.int64)
        fault = truth["fault_intervals"][0]
        in_fault = (stamps >= int(fault["start_ns"])) & (stamps < int(fault["end_ns"]))
        return np.abs(recorded - units * effective_steering(frames, in_fault))
    intended = units * np.asarray(frames["intended"], dtype=np.float64)
    scale = stored_command_scale(record)
    if scale is None:
        return np.abs(recorded - intended)
    return np.asarray(scale.deviation(recorded, intended, interval_ns), dtype=np.float64)


def oracle_latency(
    monitor: str, truth: dict[str, Any], record: dict[str, Any], rule: TriggerRule
) -> dict[str, float | None]:
    """When the oracle's score first exceeds the rule's reference and when the rule alarms
    on it (seconds from the fault's onset), and the score 0.5 s and 1 s in over the
    reference."""
    stamps = np.asarray(truth["frames"]["stamp_ns"], dtype=np.int64)
    fault = truth["fault_intervals"][0]
    start, end = int(fault["start_ns"]), int(fault["end_ns"])
    interval = int(np.median(np.diff(stamps)))
    gap = oracle_score(monitor, truth, record, interval)
    window = (stamps >= start) & (stamps < end + int(GRACE_S * 1e9))
    score = np.where(window, gap, 0.0)  # nothing outside the fault: an oracle raises no other
    fired = np.flatnonzero(rule.at_interval(interval).fires(score) & window)
    over = np.flatnonzero((score > rule.reference) & window)

    def seconds(index: npt.NDArray[np.intp]) -> float | None:
        return None if index.size == 0 else (int(stamps[index[0]]) - start) / 1e9

    def ratio_at(offset_s: float) -> float:
        index = min(int(np.searchsorted(stamps, start + int(offset_s * 1e9))), stamps.size - 1)
        return float(score[index] / rule.reference)

    return {
        "over_reference_s": seconds(over),
        "alarm_s": seconds(fired),
        "gap_at_0.5s": ratio_at(0.5),
        "gap_at_1s": ratio_at(1.0),
    }


def measured_latencies(vehicle: str, monitor: Monitor) -> dict[str, float | None]:
    """The monitor's median latency per fault of its class as the benches measured it."""
    if vehicle == "shipped":
        if not EVALUATION_FIGURES.is_file():
            return {}
        with EVALUATION_FIGURES.open(newline="") as table:
            rows = [r for r in csv.DictReader(table) if r["monitor"] == monitor.name]
        return {r["scenario"]: float(r["median_latency_s"] or "nan") for r in rows}
    if not FIGURES.is_file():
        return {}
    for row in json.loads(FIGURES.read_text()):
        if row["vehicle"] == vehicle:
            return {
                str(r["scenario"]): r["median_latency_s"]
                for r in row["classes"][monitor.fault_class]
                if r["channel"] == monitor.name
            }
    return {}


def model_and_folder(vehicle: str, monitor: str) -> tuple[Path, Path]:
    """The vehicle's model file of ``monitor`` and the folder of its bench's fault drives."""
    if vehicle == "shipped":
        from anomon_forensics import shipped

        return Path(getattr(shipped, monitor.upper())), EVALUATION
    folder = GENERALISATION / vehicle
    return folder / "models" / f"{monitor}.pt", folder


def truth_files(vehicle: str, monitor: Monitor, folder: Path) -> list[dict[str, Any]]:
    """The truth of every drive of the monitor's faults; controller faults simulated again
    (once) with the frames' ``intended`` command, checked against the bench's own drive."""
    found = []
    for log in sorted(p for kind in monitor.faults for p in folder.glob(f"{kind}[0-9]*.mcap")):
        truth = json.loads(Path(f"{log}.truth.json").read_text())
        if monitor.name == "cfam" and "intended" not in truth["frames"]:
            again = SIMULATED / vehicle / log.name
            if not again.is_file():
                again.parent.mkdir(parents=True, exist_ok=True)
                settings: dict[str, Any] = {
                    "scenario": str(truth["scenario"]),
                    "seed": int(truth["seed"]),
                    "seconds": float(truth["config"]["seconds"]),
                }
                if vehicle != "shipped":  # the default vehicle is SimConfig's own
                    settings["vehicle"] = vehicle
                simulate(again, SimConfig(**settings))
            simulated = json.loads(Path(f"{again}.truth.json").read_text())
            if simulated["frames"]["recorded"] != truth["frames"]["recorded"]:
                raise SystemExit(f"{again} is not the drive {log} was: the simulator changed")
            truth = simulated
        found.append(truth)
    return found


def describe(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f}"


def report(vehicle: str, monitor: Monitor) -> None:
    model, folder = model_and_folder(vehicle, monitor.name)
    if not model.is_file():
        print(f"{vehicle}: no {monitor.name.upper()} model here; skipped")
        return
    record = load_model(model, monitor.name)
    rule = stored_rule(record, "deviation", "cusum")
    truths = truth_files(vehicle, monitor, folder)
    if rule is None or not truths:
        print(f"{vehicle}: no calibrated {monitor.name.upper()} rule or no fault drives; skipped")
        return
    steady = f", {rule.steady_text(rule.interval_ns)}" if rule.interval_ns else ""
    print(f"{vehicle}: {monitor.name.upper()} {rule.describe()}{steady}")
    by_kind: dict[str, list[float | None]] = {}
    for truth in truths:
        found = oracle_latency(monitor.name, truth, record, rule)
        by_kind.setdefault(str(truth["scenario"]), []).append(found["alarm_s"])
        over, alarm = describe(found["over_reference_s"]), describe(found["alarm_s"])
        print(
            f"  {Path(str(truth['log'])).stem:20s} over the reference from {over} s, oracle"
            f" alarm at {alarm} s; score / reference at 0.5 s {found['gap_at_0.5s']:.2f},"
            f" at 1 s {found['gap_at_1s']:.2f}"
        )
    measured = measured_latencies(vehicle, monitor)
    for kind, latencies in by_kind.items():
        caught = [x for x in latencies if x is not None]
        median = describe(statistics.median(caught)) if caught else "-"
        print(
            f"  {kind:20s} oracle {len(caught)}/{len(latencies)}, median {median} s;"
            f" {monitor.name.upper()} measured median {describe(measured.get(kind))} s"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--variants", nargs="+", default=["compact", "shuttle", "van", "sedan", "truck", "shipped"]
    )
    parser.add_argument("--monitors", nargs="+", choices=sorted(MONITORS), default=["cfam", "sfam"])
    args = parser.parse_args()
    for monitor in args.monitors:
        for vehicle in args.variants:
            report(vehicle, MONITORS[monitor])


if __name__ == "__main__":
    main()
