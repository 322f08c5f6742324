"""Detection on vehicles the tool was not tuned on: train, calibrate and evaluate per variant.

    python bench/generalisation.py [--variants compact shuttle van sedan truck]
                                   [--nominal-minutes 16]
                                   [--calibration-minutes 8] [--collect-only]
                                   [--train-only] [--table-only]

For each vehicle variant (``anomon_forensics/simulate/variants.py``), into
``bench/_data/generalisation/<variant>/``, with the command line at its defaults throughout:

1. simulates 10 minutes of nominal training driving (five 120 s drives; SFAM trains on three
   of them and two dithered ones, as the README recommends), 8 minutes of calibration
   driving (four drives; ``--calibration-minutes``), the unseen nominal drives
   (``--nominal-minutes``, 120 s each) and ``--fault-seeds`` 40 s drives of every fault
   scenario; seeds never shared between them;
2. ``train cfam``, ``train sfam``, ``train regressor`` and ``train motion`` with no options,
   timing the two monitors' training;
3. ``calibrate`` on the calibration drives (never tuned on the unseen ones);
4. ``evaluate`` on the unseen drives, then per variant: event recall and median latency of
   every channel on its own fault class, frame AUROC and hits at 1 % FPR against its
   baseline, false alarms per hour of all channels together (measured, and as ``calibrate``
   predicted them), and what catching every fault of a kind costs in false alarms per hour
   at the highest level of the channel's own rule that does (``evaluation/frontier.py``):
   whether a miss is the score's or the calibration's; and how many of CFAM's and SFAM's
   false alarms lie mostly where the drive steers beyond the monitor's training range
   (``detection/coverage.py``), where its curves extrapolate.

Writes the table to ``bench/results.md`` (its "Generalisation" section) and every figure to
``bench/results/generalisation.json``, after each variant so a partial run keeps its results.
``--collect-only`` trains and evaluates nothing: it reads the figures again from the models
and evaluation folders the last runs left (after a change to what the table shows);
``--train-only`` simulates and trains the two monitors only, printing their training times
(a later full run reuses them); ``--table-only`` rewrites the tables from the stored figures
alone, printing all variants' false alarms together against what their calibrations
predicted.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import torch

from anomon_forensics.detection.coverage import beyond_range
from anomon_forensics.detection.tail import poisson_at_most, poisson_rate_interval
from anomon_forensics.drive import open_drive
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.simulate.scenarios import SCENARIOS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "_data" / "generalisation"
RESULTS = ROOT / "bench" / "results.md"
FIGURES = ROOT / "bench" / "results" / "generalisation.json"
CLI = str(Path(sys.executable).with_name("anomon-forensics"))
#: The channel meant to catch each fault class, and its baseline.
OWN = {"controller": ("cfam", "regressor"), "system": ("sfam", "motion"), "sensor": ("sensor", "")}
CHANNELS = ("cfam", "sfam", "sensor")
#: Nominal driving ``calibrate`` reads, in 120 s drives (seeds 2000 on).
CALIBRATION_MINUTES = 8.0
#: Ends the tables this bench writes into ``bench/results.md``; the text after it is kept.
END_OF_TABLES = "\n<!-- end of the tables bench/generalisation.py writes -->\n"


def run(*args: str) -> str:
    result = subprocess.run([CLI, *args], cwd=ROOT, capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"anomon-forensics {' '.join(args[:2])} failed:\n{result.stderr}")
    return result.stdout


def drives(
    folder: Path,
    vehicle: str,
    nominal_minutes: float,
    fault_seeds: int,
    calibration_minutes: float = CALIBRATION_MINUTES,
) -> dict[str, Any]:
    """Simulate (once) every drive of one variant; return them by role."""
    folder.mkdir(parents=True, exist_ok=True)

    def make(name: str, scenario: str, seed: int, seconds: float, dither: float = 0.0) -> Path:
        path = folder / f"{name}.mcap"
        if not path.exists():
            config = SimConfig(
                scenario=scenario, seed=seed, seconds=seconds, vehicle=vehicle, dither=dither
            )
            simulate(path, config)
        return path

    train = [make(f"train{s}", "nominal", s, 120.0) for s in range(1000, 1005)]
    dithered = [make(f"dither{s}", "nominal", s, 120.0, 0.15) for s in range(1100, 1102)]
    calibrating = max(1, round(calibration_minutes / 2))
    calibration = [
        make(f"calibrate{s}", "nominal", s, 120.0) for s in range(2000, 2000 + calibrating)
    ]
    count = max(1, round(nominal_minutes / 2))
    unseen = [make(f"nominal{s}", "nominal", s, 120.0) for s in range(3000, 3000 + count)]
    faults = [
        make(f"{scenario}{s}", scenario, s, 40.0)
        for scenario in SCENARIOS
        if scenario != "nominal"
        for s in range(4000, 4000 + fault_seeds)
    ]
    return {
        "cfam": train,
        "sfam": train[:3] + dithered,
        "calibration": calibration,
        "evaluation": unseen + faults,
        "unseen_minutes": 2.0 * count,
    }


def predicted_per_hour(model: Path) -> float:
    """The sum of a model's channels' expected false alarms per hour (default rule)."""
    record = torch.load(model, weights_only=True)
    detection = record["detection"]
    rule = detection["rule"]
    return sum(
        float(detection[channel][rule]["false_alarms"]["per_hour"])
        for channel in ("deviation", "sensor")
        if channel in detection
    )


def variant_figures(vehicle: str, args: argparse.Namespace) -> dict[str, Any]:
    folder = DATA / vehicle
    measured_at = commit()  # a variant takes the better part of an hour: the code at its start
    sets = drives(folder, vehicle, args.nominal_minutes, args.fault_seeds, args.calibration_minutes)
    models = folder / "models"
    models.mkdir(exist_ok=True)
    # Trained models are kept, with their training times, so a rerun only evaluates again.
    timing = models / "train_seconds.json"
    seconds: dict[str, float] = json.loads(timing.read_text()) if timing.is_file() else {}
    for kind, logs in (
        ("cfam", sets["cfam"]),
        ("sfam", sets["sfam"]),
        ("regressor", sets["cfam"]),
        ("motion", sets["sfam"]),
    ):
        if args.train_only and kind not in ("cfam", "sfam"):
            continue
        if kind not in seconds or not (models / f"{kind}.pt").is_file():
            started = time.perf_counter()
            run("train", kind, *map(str, logs), "--out", str(models / f"{kind}.pt"))
            seconds[kind] = time.perf_counter() - started
            timing.write_text(json.dumps(seconds))
    if args.train_only:
        return {"vehicle": vehicle, "commit": measured_at, "train_seconds": seconds}
    calibration = list(map(str, sets["calibration"]))
    for kind in ("cfam", "sfam", "regressor", "motion"):
        model = str(models / f"{kind}.pt")
        run("calibrate", model, *calibration, "--out", model)
    out = folder / "evaluation"
    run(
        "evaluate",
        *map(str, sets["evaluation"]),
        "--out",
        str(out),
        *("--cfam", str(models / "cfam.pt"), "--sfam", str(models / "sfam.pt")),
        *("--regressor", str(models / "regressor.pt"), "--motion", str(models / "motion.pt")),
    )
    return collect(vehicle, measured_at)


def collect(vehicle: str, measured_at: str) -> dict[str, Any]:
    """One variant's figures, from what its last run left: the models, their training times
    and the evaluation folder."""
    folder = DATA / vehicle
    models = folder / "models"
    seconds = json.loads((models / "train_seconds.json").read_text())
    evaluation = json.loads((folder / "evaluation" / "evaluation.json").read_text())
    nominal = {row["monitor"]: row for row in evaluation["nominal"]}
    hours = nominal["cfam"]["hours"]
    alarms = sum(nominal[c]["false_alarms"] for c in CHANNELS if c in nominal)
    classes: dict[str, Any] = {}
    for fault_class, (channel, baseline) in OWN.items():
        rows = [
            r
            for r in evaluation["detection"]
            if r["fault_class"] == fault_class and r["monitor"] in (channel, baseline)
        ]
        own = [r for r in rows if r["monitor"] == channel]
        rival = {r["scenario"]: r for r in rows if r["monitor"] == baseline}
        classes[fault_class] = [
            {
                "scenario": r["scenario"],
                "channel": channel,
                "detected": r["detected"],
                "windows": r["windows"],
                "median_latency_s": r["median_latency_s"],
                "frame_auroc": r["frame_auroc"],
                "hits_at_1pct_fpr": r["hit_rate_at_1pct_fpr"],
                "baseline_auroc": rival.get(r["scenario"], {}).get("frame_auroc"),
                "baseline_hits": rival.get(r["scenario"], {}).get("hit_rate_at_1pct_fpr"),
                # What catching every window costs in false alarms (evaluation/frontier.py).
                "full_recall_per_hour": r.get("false_alarms_per_hour_at_full_recall"),
                "baseline_full_recall_per_hour": rival.get(r["scenario"], {}).get(
                    "false_alarms_per_hour_at_full_recall"
                ),
            }
            for r in own
        ]
    return {
        "vehicle": vehicle,
        "commit": measured_at,
        "train_seconds": seconds,
        "epochs_run": {
            kind: len(torch.load(models / f"{kind}.pt", weights_only=True)["provenance"]["history"])
            for kind in ("cfam", "sfam")
        },
        "unseen_nominal_hours": hours,
        "false_alarms": alarms,
        "false_alarms_per_hour": alarms / hours if hours else None,
        "predicted_per_hour": sum(predicted_per_hour(models / f"{k}.pt") for k in ("cfam", "sfam")),
        "per_channel_false_alarms": {
            c: nominal[c]["false_alarms"] for c in CHANNELS if c in nominal
        },
        # The report's incidents: an alarm of two channels at once counted once.
        "incidents": nominal.get("incidents", {}).get("false_alarms"),
        # The same scores under the paper's k-of-n rule, as calibrated beside CUSUM.
        "per_channel_false_alarms_kofn": {
            c: nominal[f"{c} (k-of-n)"]["false_alarms"]
            for c in CHANNELS
            if f"{c} (k-of-n)" in nominal
        },
        # Alarms most of whose frames steer beyond the monitor's training range, where its
        # curves extrapolate.
        "false_alarms_beyond_range": beyond_range_alarms(evaluation, models),
        "classes": classes,
    }


def beyond_range_alarms(evaluation: dict[str, Any], models: Path) -> int:
    """CFAM's and SFAM's false alarms most of whose frames steer beyond the monitor's training
    range (``detection.coverage``), from each alarm's drive and the monitor's model file."""
    records = {k: torch.load(models / f"{k}.pt", weights_only=True) for k in ("cfam", "sfam")}
    count = 0
    for row in evaluation["false_alarms"]:
        if row["monitor"] not in records:
            continue
        with open_drive(Path(row["drive"])) as drive:
            plan = drive.plan
        seconds = (plan.stamp_ns - plan.stamp_ns[0]) / 1e9
        inside = (seconds >= row["start_s"] - 1e-6) & (seconds <= row["end_s"] + 1e-6)
        beyond = beyond_range(plan.steering[inside], records[row["monitor"]])
        count += int(beyond.mean() >= 0.5)
    return count


def commit() -> str:
    """The code a variant's figures were measured with (figures merge across runs)."""
    result = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
    )
    return result.stdout.strip() or "unknown"


def _n(value: Any, digits: int = 2) -> str:
    return "-" if value is None or value != value else f"{value:.{digits}f}"


def _count(value: int | None) -> str:
    return "-" if value is None else str(value)


def prediction_test(raised: int, hours: float, expected: float) -> tuple[float, ...]:
    """``raised`` false alarms in ``hours`` against ``expected`` ones: the 90 % interval of the
    measured rate, and how likely as few and as many would be if the prediction held."""
    low, high = poisson_rate_interval(raised, hours)
    as_few = poisson_at_most(raised, expected)
    as_many = 1.0 - poisson_at_most(raised - 1, expected)
    return low, high, as_few, as_many


def pooled_false_alarms(figures: list[dict[str, Any]]) -> str:
    """All variants' unseen nominal driving together: the false alarms raised, against what
    each variant's ``calibrate`` predicted for its own hours. One variant's half hour holds
    zero to two alarms, too few to test a prediction; together they can."""
    hours = sum(f["unseen_nominal_hours"] for f in figures)
    raised = sum(int(f["false_alarms"]) for f in figures)
    expected = sum(f["predicted_per_hour"] * f["unseen_nominal_hours"] for f in figures)
    low, high, at_most, at_least = prediction_test(raised, hours, expected)
    return (
        f"All {len(figures)} variants together: {raised} false alarms in {hours:.2f} h of "
        f"unseen nominal driving ({raised / hours:.1f} per hour, 90 % interval "
        f"{low:.2g}-{high:.2g}); the variants' `calibrate` predictions expect "
        f"{expected:.1f} in those hours ({expected / hours:.1f} per hour, "
        f"{expected / max(raised, 1):.1f} times as many). If the predictions held, as few "
        f"would be raised with probability {at_most:.2g}, and as many with probability "
        f"{at_least:.2g}."
    )


def markdown(figures: list[dict[str, Any]]) -> str:
    lines = [
        "## Generalisation",
        "",
        "Reproduce with `python bench/generalisation.py --variants VEHICLE --nominal-minutes "
        "32` (`--collect-only` rewrites the table "
        "from what the runs left). The truck was added after every detection setting had been "
        "chosen; only the tail's limits of `detection/tail.py` were changed since because of "
        "what it showed. "
        "Every variant trained, calibrated and evaluated with the command line at its "
        "defaults, on drives of that variant only; the unseen drives are never used for "
        "tuning. False alarms are counted as incidents; the k-of-n column counts them on the "
        "same scores under the paper's rule, as calibrated beside CUSUM. The last column of "
        "the second table is what catching every window of a fault costs: the false alarms "
        "per hour of the channel's own rule at the highest alarm level that detects them all "
        "(`evaluation/frontier.py`); 0 means some level separates that fault from nominal "
        "driving, a large figure that no placement of the rule can.",
        "",
        "| vehicle | code | train CFAM + SFAM (min) | unseen nominal (h) "
        "| false alarms (all channels) | per hour | predicted per hour | k-of-n false alarms "
        "| CFAM and SFAM alarms mostly beyond the trained range |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for f in figures:
        train = (f["train_seconds"]["cfam"] + f["train_seconds"]["sfam"]) / 60
        per_channel = ", ".join(f"{k} {v}" for k, v in f["per_channel_false_alarms"].items())
        if f.get("incidents") is not None:
            per_channel += f"; {f['incidents']} incident{'' if f['incidents'] == 1 else 's'}"
        kofn = f.get("per_channel_false_alarms_kofn")
        kofn_text = (
            f"{sum(kofn.values())} ({', '.join(f'{k} {v}' for k, v in kofn.items())})"
            if kofn
            else "-"
        )
        lines.append(
            f"| {f['vehicle']} | {f.get('commit', 'before 67f8997')} | {train:.1f} "
            f"| {f['unseen_nominal_hours']:.2f} "
            f"| {f['false_alarms']} ({per_channel}) | {_n(f['false_alarms_per_hour'], 1)} "
            f"| {_n(f['predicted_per_hour'], 1)} | {kofn_text} "
            f"| {_count(f.get('false_alarms_beyond_range'))} |"
        )
    lines += ["", pooled_false_alarms(figures)]
    lines += [
        "",
        "| vehicle | fault | channel | detected | median latency (s) | frame AUROC "
        "(baseline) | hits at 1 % FPR (baseline) | false alarms per hour at full recall "
        "(baseline) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for f in figures:
        for rows in f["classes"].values():
            for r in rows:
                lines.append(
                    f"| {f['vehicle']} | {r['scenario']} | {r['channel']} "
                    f"| {r['detected']}/{r['windows']} | {_n(r['median_latency_s'])} "
                    f"| {_n(r['frame_auroc'], 3)} ({_n(r['baseline_auroc'], 3)}) "
                    f"| {_n(r['hits_at_1pct_fpr'])} ({_n(r['baseline_hits'])}) "
                    f"| {_n(r.get('full_recall_per_hour'), 1)} "
                    f"({_n(r.get('baseline_full_recall_per_hour'), 1)}) |"
                )
    return "\n".join(lines) + "\n"


def write(figures: list[dict[str, Any]]) -> None:
    """Merge this run's variants into the stored figures (a rerun of one variant keeps the
    others', and each variant keeps its row's place) and write both files."""
    FIGURES.parent.mkdir(parents=True, exist_ok=True)
    kept = json.loads(FIGURES.read_text()) if FIGURES.is_file() else []
    rerun = {f["vehicle"]: f for f in figures}
    figures = [rerun.pop(f["vehicle"], f) for f in kept] + list(rerun.values())
    FIGURES.write_text(json.dumps(figures, indent=2) + "\n")
    text = RESULTS.read_text() if RESULTS.is_file() else "# Results\n"
    head, _, rest = text.partition("## Generalisation")
    # What follows the generated tables (the reading of them) is kept as it was.
    notes = rest.partition(END_OF_TABLES)[2] if END_OF_TABLES in rest else "\n"
    RESULTS.write_text(head.rstrip() + "\n\n" + markdown(figures) + END_OF_TABLES + notes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--variants", nargs="+", default=["compact", "shuttle", "van", "sedan", "truck"]
    )
    parser.add_argument("--nominal-minutes", type=float, default=16.0)
    parser.add_argument("--fault-seeds", type=int, default=2)
    parser.add_argument(
        "--calibration-minutes",
        type=float,
        default=CALIBRATION_MINUTES,
        help="nominal driving calibrate reads, in 120 s drives",
    )
    parser.add_argument(
        "--collect-only",
        action="store_true",
        help="Rewrite the figures and table from the models and evaluations already there.",
    )
    parser.add_argument(
        "--train-only",
        action="store_true",
        help="Simulate the drives and train CFAM and SFAM at defaults, printing the time each "
        "took; a later full run reuses the models and their times.",
    )
    parser.add_argument(
        "--table-only",
        action="store_true",
        help="Rewrite the tables from bench/results/generalisation.json alone.",
    )
    args = parser.parse_args()
    if args.table_only:
        write([])
        print(pooled_false_alarms(json.loads(FIGURES.read_text())))
        return
    if args.train_only:
        for vehicle in args.variants:
            trained = variant_figures(vehicle, args)
            minutes = {k: round(v / 60, 1) for k, v in trained["train_seconds"].items()}
            both = (trained["train_seconds"]["cfam"] + trained["train_seconds"]["sfam"]) / 60
            print(f"{vehicle} at {trained['commit']}: train CFAM + SFAM {both:.1f} min {minutes}")
        return
    if args.collect_only:
        kept = json.loads(FIGURES.read_text()) if FIGURES.is_file() else []
        measured = {f["vehicle"]: f.get("commit", "unknown") for f in kept}
        write([collect(v, measured.get(v, commit())) for v in args.variants])
        return
    figures = []
    for vehicle in args.variants:
        started = time.perf_counter()
        figures.append(variant_figures(vehicle, args))
        write(figures)
        print(
            f"{vehicle}: done in {(time.perf_counter() - started) / 60:.0f} min; "
            f"{json.dumps(figures[-1])}",
            flush=True,
        )


if __name__ == "__main__":
    main()
