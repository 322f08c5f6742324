"""The evaluation's figures per monitor and scenario, as markdown, CSV, JSON and ROC plots.

Frame-level ROC: the frames inside the fault windows of a scenario against every scored
frame of the nominal drives; next to its area, the hit rate at a 1 % false-positive rate (the
share of fault frames above the 99th percentile of the nominal frames' scores). An event
(one fault window) is detected when an alarm (a rising edge of the monitor's trigger) goes off
inside it or within ``GRACE_S`` after it; latency runs from the fault's onset to that alarm.
Beside them, what catching every window of a scenario costs: the false alarms per hour of
the channel's own rule at the highest alarm level that detects them all (``frontier.py``),
which tells a score that cannot separate the faults from nominal driving from a level
calibration placed badly.
False alarms: the alarms (incidents) on nominal drives, per hour, each also listed with the
drive and the seconds into it where its evidence began, where it fired and where it ended;
and the report's incidents on them, every channel together (two channels alarming at once
make one incident).
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from anomon_forensics.folders import writing_folder
from anomon_forensics.report.render import finite_json
from anomon_forensics.simulate.scenarios import SCENARIOS

from .frontier import FaultEvent, false_alarms_at_full_recall
from .labels import CLASS_CHANNEL
from .metrics import event_outcome, hit_rate, roc_auc, roc_curve
from .run import KOFN_SUFFIX, EvaluationSet

GRACE_S = 0.5
#: The nominal table's row of the report's incidents: the monitors' channels together, an
#: alarm of two channels at once counted once.
INCIDENTS = "incidents"
LABELS = {
    "cfam": "CFAM",
    "sfam": "SFAM",
    "sensor": "sensor health",
    "regressor": "steering regressor",
    "motion": "image motion",
    INCIDENTS: "all channels (incidents)",
}


@dataclass(frozen=True)
class DetectionRow:
    monitor: str
    scenario: str
    fault_class: str
    #: Whether the scenario's fault class is this monitor's (or its baseline's) to catch.
    expected: bool
    windows: int
    detected: int
    recall: float
    median_latency_s: float
    frame_auroc: float
    #: Share of fault-window frames over the 99th percentile of the nominal frames' scores.
    hit_rate_at_1pct_fpr: float
    #: The channel's own rule at the highest alarm level that detects every window of the
    #: scenario: its false alarms per hour on the nominal drives (``frontier.py``; NaN where
    #: no level detects them all, or the channel has no single rule).
    false_alarms_per_hour_at_full_recall: float


@dataclass(frozen=True)
class NominalRow:
    monitor: str
    drives: int
    hours: float
    frames: int
    frames_over_threshold: float
    false_alarms: int
    false_alarms_per_hour: float


@dataclass(frozen=True)
class FalseAlarmRow:
    """One alarm on a nominal drive; times in seconds from the drive's first frame."""

    monitor: str
    drive: str
    start_s: float
    fired_s: float
    end_s: float
    #: The largest deviation inside the alarm (in the channel's own units).
    peak_deviation: float
    #: Share of the alarm's frames that steer beyond the monitor's training range (NaN for
    #: the sensor channel and the baselines): where its curves extrapolate.
    beyond_training_range: float = float("nan")


#: Which monitor's scenarios each baseline is measured on.
RIVAL_OF = {"regressor": "cfam", "motion": "sfam"}


def label(channel: str) -> str:
    """``cfam (k-of-n)`` -> ``CFAM (k-of-n)``."""
    base, _, rest = channel.partition(" ")
    return " ".join([LABELS.get(base, base), rest]).strip()


def _expected(monitor: str, scenario: str) -> bool:
    """Whether faults of ``scenario`` (a simulator scenario, or a labelled fault class) are
    ``monitor``'s, or its rival's, to catch."""
    base = RIVAL_OF.get(monitor.partition(" ")[0], monitor.partition(" ")[0])
    if scenario in SCENARIOS:
        return base in SCENARIOS[scenario][1]
    return CLASS_CHANNEL.get(scenario) == base


def fault_kinds(evaluation: EvaluationSet) -> list[str]:
    kinds = {f["kind"] for d in evaluation.drives for f in d.faults}
    order = list(SCENARIOS)
    return sorted(kinds, key=lambda k: (order.index(k) if k in order else len(order), k))


def _at_full_recall(evaluation: EvaluationSet, monitor: str, kind: str, grace_ns: int) -> float:
    """:func:`frontier.false_alarms_at_full_recall` of one monitor on one fault kind."""
    events, nominal = [], []
    for drive in evaluation.drives:
        scores = drive.scores[monitor]
        if scores.rule is None:  # the sensor channel: no single level to lower
            return float("nan")
        if drive.scenario == "nominal":
            nominal.append((scores.rule, scores.deviation))
        for fault in (f for f in drive.faults if f["kind"] == kind):
            start, end = int(fault["start_ns"]), int(fault["end_ns"])
            events.append(FaultEvent(scores.rule, scores.deviation, drive.stamp_ns, start, end))
    hours = sum(d.seconds for d in evaluation.nominal) / 3600
    return false_alarms_at_full_recall(events, nominal, hours, grace_ns)


def detection_rows(evaluation: EvaluationSet) -> list[DetectionRow]:
    grace_ns = int(GRACE_S * 1e9)
    rows = []
    for monitor in evaluation.monitors:
        negative = evaluation.nominal_scores(monitor)
        for kind in fault_kinds(evaluation):
            positive = evaluation.fault_scores(monitor, kind)
            outcomes, fault_class = [], ""
            for drive in evaluation.drives:
                scores = drive.scores[monitor]
                for fault in (f for f in drive.faults if f["kind"] == kind):
                    fault_class = str(fault.get("fault_class", ""))
                    outcomes.append(
                        event_outcome(
                            scores.trigger,
                            drive.stamp_ns,
                            int(fault["start_ns"]),
                            int(fault["end_ns"]),
                            grace_ns,
                        )
                    )
            detected = [o for o in outcomes if o.detected]
            rows.append(
                DetectionRow(
                    monitor=monitor,
                    scenario=kind,
                    fault_class=fault_class,
                    expected=_expected(monitor, kind),
                    windows=len(outcomes),
                    detected=len(detected),
                    recall=len(detected) / len(outcomes) if outcomes else float("nan"),
                    median_latency_s=(
                        float(np.median([o.latency_s for o in detected]))
                        if detected
                        else float("nan")
                    ),
                    frame_auroc=roc_auc(positive, negative),
                    hit_rate_at_1pct_fpr=hit_rate(positive, negative, 0.01),
                    false_alarms_per_hour_at_full_recall=_at_full_recall(
                        evaluation, monitor, kind, grace_ns
                    ),
                )
            )
    return rows


def nominal_rows(evaluation: EvaluationSet) -> list[NominalRow]:
    nominal = evaluation.nominal
    hours = sum(d.seconds for d in nominal) / 3600
    rows = []
    for monitor in evaluation.monitors:
        scores = [d.scores[monitor] for d in nominal]
        scored = [s.deviation[np.isfinite(s.deviation)] for s in scores]
        frames = int(sum(v.size for v in scored))
        over = sum(int(s.anomalous.sum()) for s in scores)
        alarms = sum(s.alarms for s in scores)
        rows.append(
            NominalRow(
                monitor=monitor,
                drives=len(nominal),
                hours=hours,
                frames=frames,
                frames_over_threshold=over / frames if frames else float("nan"),
                false_alarms=alarms,
                false_alarms_per_hour=alarms / hours if hours else float("nan"),
            )
        )
    incidents = sum(len(d.incidents) for d in nominal)
    rows.append(
        NominalRow(
            monitor=INCIDENTS,
            drives=len(nominal),
            hours=hours,
            frames=int(sum(d.stamp_ns.size for d in nominal)),
            frames_over_threshold=float("nan"),
            false_alarms=incidents,
            false_alarms_per_hour=incidents / hours if hours else float("nan"),
        )
    )
    return rows


def false_alarm_rows(evaluation: EvaluationSet) -> list[FalseAlarmRow]:
    """Every alarm of every monitor on the nominal drives, drive by drive in time order."""
    rows = []
    for monitor in evaluation.monitors:
        for drive in evaluation.nominal:
            scores = drive.scores[monitor]
            seconds = (drive.stamp_ns - drive.stamp_ns[:1]) / 1e9
            for first, last in scores.runs:
                inside = scores.deviation[first : last + 1]
                peak = float(np.nanmax(inside)) if np.isfinite(inside).any() else float("nan")
                beyond = scores.beyond
                share = float("nan") if beyond is None else float(beyond[first : last + 1].mean())
                rows.append(
                    FalseAlarmRow(
                        monitor=monitor,
                        drive=str(drive.path),
                        start_s=round(float(seconds[first]), 3),
                        fired_s=round(float(seconds[scores.fired_at((first, last))]), 3),
                        end_s=round(float(seconds[last]), 3),
                        peak_deviation=peak,
                        beyond_training_range=share,
                    )
                )
    return rows


def _number(value: float, digits: int = 3) -> str:
    return "-" if not np.isfinite(value) else f"{value:.{digits}f}"


def markdown(detections: list[DetectionRow], nominal: list[NominalRow]) -> str:
    """The tables as markdown: detection per monitor and scenario, then nominal driving."""
    lines = [
        "| monitor | scenario | class | own class | detected | recall | median latency (s) "
        "| frame AUROC | hits at 1 % FPR | false alarms per hour at full recall |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in detections:
        lines.append(
            f"| {label(row.monitor)} | {row.scenario} | {row.fault_class} "
            f"| {'yes' if row.expected else ''} | {row.detected}/{row.windows} "
            f"| {_number(row.recall, 2)} | {_number(row.median_latency_s, 2)} "
            f"| {_number(row.frame_auroc)} | {_number(row.hit_rate_at_1pct_fpr, 2)} "
            f"| {_number(row.false_alarms_per_hour_at_full_recall, 1)} |"
        )
    lines += [
        "",
        "| monitor | nominal drives | hours | frames over threshold | false alarms "
        "| false alarms per hour |",
        "|---|---|---|---|---|---|",
    ]
    for n in nominal:
        lines.append(
            f"| {label(n.monitor)} | {n.drives} | {n.hours:.2f} "
            f"| {_number(100 * n.frames_over_threshold, 2)} % | {n.false_alarms} "
            f"| {_number(n.false_alarms_per_hour, 1)} |"
        )
    return "\n".join(lines) + "\n"


def roc_figure(evaluation: EvaluationSet) -> Any:
    """One panel per fault scenario, one ROC curve per monitor."""
    kinds = fault_kinds(evaluation)
    columns = min(4, max(1, len(kinds)))
    rows = max(1, int(np.ceil(len(kinds) / columns)))
    figure, axes = plt.subplots(
        rows, columns, figsize=(3.2 * columns, 3.1 * rows), squeeze=False, sharex=True
    )
    for ax, kind in zip(axes.flat, kinds, strict=False):
        for monitor in evaluation.monitors:
            if monitor.endswith(KOFN_SUFFIX):  # the same scores as under the channel's own rule
                continue
            negative = evaluation.nominal_scores(monitor)
            positive = evaluation.fault_scores(monitor, kind)
            if positive.size == 0 or negative.size == 0:
                continue
            fpr, tpr = roc_curve(positive, negative)
            auc = roc_auc(positive, negative)
            ax.plot(fpr, tpr, label=f"{label(monitor)} {auc:.2f}")
        ax.plot([0, 1], [0, 1], color="0.8", linewidth=0.8)
        ax.set_title(kind, fontsize=10)
        ax.set_xlabel("false-positive rate (nominal frames)", fontsize=8)
        ax.set_ylabel("true-positive rate (fault frames)", fontsize=8)
        ax.legend(fontsize=7, loc="lower right")
    for ax in list(axes.flat)[len(kinds) :]:
        ax.axis("off")
    figure.tight_layout()
    return figure


def write_evaluation(evaluation: EvaluationSet, out: Path, command: str) -> str:
    """Write ``evaluation.md``, ``detection.csv``, ``nominal.csv``, ``false_alarms.csv``,
    ``evaluation.json`` and ``roc.png`` into ``out`` (replaced whole, atomically); return the
    markdown."""
    detections, nominal = detection_rows(evaluation), nominal_rows(evaluation)
    false_alarms = false_alarm_rows(evaluation)
    text = markdown(detections, nominal)
    with writing_folder(Path(out), "evaluation") as staging:
        header = f"# Evaluation\n\n`{command}`\n\n{len(evaluation.drives)} drives.\n\n"
        (staging / "evaluation.md").write_text(header + text)
        tables: list[tuple[str, type, list[Any]]] = [
            ("detection.csv", DetectionRow, detections),
            ("nominal.csv", NominalRow, nominal),
            ("false_alarms.csv", FalseAlarmRow, false_alarms),
        ]
        for name, row_type, rows in tables:
            with (staging / name).open("w", newline="") as stream:
                writer = csv.DictWriter(stream, fieldnames=[f.name for f in fields(row_type)])
                writer.writeheader()
                writer.writerows(asdict(r) for r in rows)
        record = {
            "command": command,
            "grace_s": GRACE_S,
            "drives": [
                {"path": str(d.path), "scenario": d.scenario, "seconds": round(d.seconds, 3)}
                for d in evaluation.drives
            ],
            "skipped": evaluation.skipped,
            "detection": [asdict(r) for r in detections],
            "nominal": [asdict(r) for r in nominal],
            "false_alarms": [asdict(r) for r in false_alarms],
        }
        # JSON has no NaN: an unknown figure (no latency without a detection) is null.
        text_json = json.dumps(finite_json(record), indent=2, allow_nan=False)
        (staging / "evaluation.json").write_text(text_json + "\n")
        figure = roc_figure(evaluation)
        figure.savefig(staging / "roc.png", dpi=100)
        plt.close(figure)
    return text
