"""Write the report folder of one analysis: summary.json, frames.csv, curves.npz, figures/,
index.html (DESIGN.md sections 4 and 9).

A pure sink: it writes what it is given (the analysis with its evidence, the source's and
models' descriptions) and never reads the log or runs a network. Everything is written into
a staging folder beside the target and renamed into place when complete, so an interrupted
run never leaves a half report that looks whole.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jinja2
import numpy as np

from anomon_forensics import __version__
from anomon_forensics.analysis import Analysis
from anomon_forensics.detection.alarm_rate import FalseAlarmEstimate
from anomon_forensics.detection.calibrate import stored_command_scale
from anomon_forensics.detection.channels import (
    SensorChannel,
    expected_false_alarms,
    sensor_detail,
)
from anomon_forensics.detection.coverage import beyond_range
from anomon_forensics.detection.triggers import TriggerRule, alarm_runs
from anomon_forensics.folders import writing_folder
from anomon_forensics.times import utc_iso

from . import plots
from .clip import write_clip
from .results_mcap import write_results_mcap

SCHEMA_VERSION = 1
TEMPLATE_DIRS = (
    Path(__file__).resolve().parents[2] / "reports" / "templates",  # a checkout
    Path(__file__).resolve().parents[1] / "templates",  # an installed wheel
)


def template(name: str = "report.html.j2") -> jinja2.Template:
    folders = [str(d) for d in TEMPLATE_DIRS if d.is_dir()]
    environment = jinja2.Environment(
        loader=jinja2.FileSystemLoader(folders),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    return environment.get_template(name)


def build_summary(
    analysis: Analysis,
    source: dict[str, Any],
    models: dict[str, dict[str, str]],
    command: str,
) -> dict[str, Any]:
    """The ``summary.json`` content; the same input and options give the same summary.
    ``source``: the log's ``format``, ``size_bytes`` and ``sha256``; ``models``: each
    monitor's model file ``path`` and ``sha256``."""
    plan = analysis.plan
    path = analysis.path
    selection = plan.selection
    start, end = (int(plan.stamp_ns[0]), int(plan.stamp_ns[-1])) if len(plan) else (0, 0)
    model_info = {}
    monitor_info = {}
    for name, result in analysis.monitors.items():
        record = result.model
        provenance = record["provenance"]
        model_info[name] = {
            "path": models[name]["path"],
            "sha256": models[name]["sha256"],
            "kind": name,
            "steering": record["steering"],
            "grid_size": int(result.grid.size),
            "image_size": record["image_size"],
            "frame_interval_ns": record["frame_interval_ns"],
            "threshold": float(record["threshold"]),
            "window": record["window"],
            "provenance": {
                "logs": [
                    {"path": log["path"], "sha256": log["sha256"]} for log in provenance["logs"]
                ],
                "epochs": provenance["epochs"],
                "seed": provenance["seed"],
                "final_losses": provenance["final_losses"],
            },
        }
    for name, channel in analysis.channels().items():
        fired = channel.trigger
        rules = channel.rules if isinstance(channel, SensorChannel) else [channel.rule]
        monitor_info[name] = {
            "frames_scored": int(channel.scored.sum()),
            "anomalous_frames": int(channel.anomalous.sum()),
            "triggered_frames": int(fired.sum()),
            "alarms": len(alarm_runs(fired, channel.onset)),  # as the incidents count them
            "threshold": float(channel.threshold),
            "score_unit": channel.score_unit,
            "trigger": [r.as_dict() for r in rules],
            "trigger_text": "; ".join(_trigger_text(r, analysis.frame_interval_ns) for r in rules),
        }
    return finite_json(
        {
            "schema_version": SCHEMA_VERSION,
            "tool_version": __version__,
            "versions": library_versions(),
            "input": {
                "path": str(path),
                "name": path.name,
                "format": source["format"],
                "size_bytes": source["size_bytes"],
                "sha256": source["sha256"],
                "topics": {
                    "camera": selection.camera_topic,
                    "camera_type": selection.camera_type,
                    "steering": selection.steering_topic,
                    "steering_type": selection.steering_type,
                    "steering_field": selection.steering_field,
                    "time_source": selection.time_source,
                    "speed": selection.speed_topic,
                    "speed_field": selection.speed_field,
                },
                "start_ns": start,
                "end_ns": end,
                "start_utc": utc_iso(start),
                "end_utc": utc_iso(end),
                "duration_s": (end - start) / 1e9,
                "frames": len(plan),
            },
            "models": model_info,
            "monitors": monitor_info,
            "false_alarms": false_alarm_summary(expected_false_alarms(analysis.monitors)),
            "incidents": [incident.as_dict() for incident in analysis.incidents],
            "data_quality": plan.quality.as_dict(),
            "warnings": analysis.warnings,
            "examined": analysis.examination().as_dict(),
            "known_faults": {
                "source": analysis.known_faults_source,
                "faults": [_known_fault(f, start) for f in analysis.known_faults],
            },
            "verdict": analysis.verdict(),
            "command": command,
        }
    )


def _trigger_text(rule: TriggerRule, interval_ns: int) -> str:
    """A rule in words, with the weakest steady score it raises within 1 and 2 s on these
    frames (none where the log gives no frame interval)."""
    if interval_ns <= 0:
        return rule.describe()
    return f"{rule.describe()} ({rule.steady_text(interval_ns)})"


def _known_fault(fault: dict[str, Any], first_ns: int) -> dict[str, Any]:
    return {
        "kind": fault["kind"],
        "fault_class": fault["fault_class"],
        "start_ns": int(fault["start_ns"]),
        "end_ns": int(fault["end_ns"]),
        "start_s": round((int(fault["start_ns"]) - first_ns) / 1e9, 6),
        "end_s": round((int(fault["end_ns"]) - first_ns) / 1e9, 6),
    }


def library_versions() -> dict[str, str]:
    """The versions that decide the numbers: Python and the numeric libraries."""
    import platform

    import cv2
    import numpy
    import torch

    return {
        "python": platform.python_version(),
        "torch": str(torch.__version__),
        "numpy": numpy.__version__,
        "opencv": cv2.__version__,
    }


def finite_json(value: Any) -> Any:
    """``value`` with every NaN or infinity replaced by None, so it is valid JSON (JSON has
    no NaN) and a reader sees "unknown" rather than a number."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {key: finite_json(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite_json(item) for item in value]
    return value


def false_alarm_summary(estimates: dict[str, FalseAlarmEstimate | None]) -> dict[str, Any]:
    """Every channel's expected false alarms per hour, and all of them together (the sum of
    the estimates and of the interval ends; unknown where a model has no estimate)."""
    known = {name: e for name, e in estimates.items() if e is not None}
    channels: dict[str, Any] = {
        name: (None if e is None else {**e.as_dict(), "text": e.sentence()})
        for name, e in estimates.items()
    }
    if not known or len(known) < len(estimates):
        return {"channels": channels, "expected_per_hour": None, "text": "not estimated"}
    per_hour = sum(e.per_hour for e in known.values())
    low = sum(e.low for e in known.values())
    high = sum(e.high for e in known.values())
    minutes = min(e.minutes for e in known.values())
    text = (
        f"expected false alarms per hour: {per_hour:.2g}, 90 % interval {low:.2g}-{high:.2g}, "
        f"from {minutes:.0f} min of nominal driving"
    )
    unsupported = [f"{name}: {e.note}" for name, e in known.items() if not e.supported]
    return {
        "channels": channels,
        "expected_per_hour": per_hour,
        "low": low,
        "high": high,
        "minutes": minutes,
        "supported": not unsupported,
        "notes": unsupported,
        "text": text,
    }


def write_frames_csv(analysis: Analysis, target: Path) -> None:
    import pandas as pd

    plan = analysis.plan
    columns: dict[str, Any] = {
        "frame": np.arange(len(plan)),
        "stamp_ns": plan.stamp_ns,
        "t_s": np.round(analysis.t_s, 6),
        "steering": plan.steering,
    }
    fired = np.zeros(len(plan), dtype=bool)
    for name in ("cfam", "sfam"):
        result = analysis.monitors.get(name)
        if result is None:
            columns[f"{name}_best"] = np.nan
            columns[f"{name}_deviation"] = np.nan
            columns[f"{name}_anomaly"] = 0
            continue
        columns[f"{name}_best"] = np.round(result.best, 6)
        columns[f"{name}_deviation"] = np.round(result.deviation, 6)
        columns[f"{name}_anomaly"] = result.anomalous.astype(int)
    channels = analysis.channels()
    for channel in channels.values():
        fired |= channel.trigger
    columns["trigger"] = fired.astype(int)
    # Columns added after the first contract, at the end so the earlier ones keep their places.
    sensor = analysis.sensor
    columns["sensor_score"] = np.nan if sensor is None else np.round(sensor.deviation, 6)
    columns["sensor_anomaly"] = 0 if sensor is None else sensor.anomalous.astype(int)
    for name in ("cfam", "sfam", "sensor"):
        found = channels.get(name)
        columns[f"{name}_trigger"] = 0 if found is None else found.trigger.astype(int)
    columns["log_time_ns"] = plan.log_ns  # the recorder's time, to find the frame in the log
    for name in ("cfam", "sfam"):
        result = analysis.monitors.get(name)
        beyond = None if result is None else beyond_range(plan.steering, result.model, plan.speed)
        columns[f"{name}_beyond_range"] = 0 if beyond is None else beyond.astype(int)
    for name in ("cfam", "sfam"):  # what each threshold applies to (CFAM's on its command scale)
        found = analysis.monitors.get(name)
        columns[f"{name}_score"] = np.nan if found is None else np.round(found.score, 6)
    pd.DataFrame(columns).to_csv(target, index=False, float_format="%.6g")


def write_curves(analysis: Analysis, target: Path) -> None:
    arrays: dict[str, np.ndarray] = {}
    for name, key in (("cfam", "energy"), ("sfam", "dssim")):
        result = analysis.monitors.get(name)
        if result is None:
            arrays[f"{name}_grid"] = np.zeros(0)
            arrays[f"{name}_{key}"] = np.zeros((len(analysis.plan), 0), dtype=np.float32)
            arrays[f"{name}_detail"] = np.full(len(analysis.plan), np.nan)
        else:
            arrays[f"{name}_grid"] = result.grid
            arrays[f"{name}_{key}"] = result.curves
            # The sensor channel's image feature of the frame each score sits on.
            arrays[f"{name}_detail"] = sensor_detail(result)
    np.savez_compressed(target, **arrays)  # type: ignore[arg-type]


def _incident_figures(analysis: Analysis, figures: Path) -> list[dict[str, Any]]:
    """Strip, curves and predicted-vs-real figures of every incident, from its evidence."""
    monitors = analysis.monitors
    t_s = analysis.t_s
    steering = analysis.plan.steering
    out = []
    for incident in analysis.incidents:
        evidence = analysis.evidence.get(incident.id)
        items = []
        if evidence is not None and evidence.positions:
            positions = evidence.positions
            display = dict(zip(positions, evidence.frames, strict=True))
            titles = [f"t={t_s[p]:.2f} s" for p in positions]
            name = f"incident_{incident.id}_frames.png"
            plots.frame_strip(evidence.frames, titles).savefig(figures / name, dpi=100)
            items.append({"title": "Frames across the incident", "file": name})
            if evidence.clip:
                name = f"incident_{incident.id}_clip.gif"
                clip_times = [float(t_s[p]) for p in evidence.clip_positions]
                inside = [
                    incident.start_index <= p <= incident.end_index for p in evidence.clip_positions
                ]
                step = np.diff(clip_times).mean() if len(clip_times) > 1 else 0.05
                write_clip(
                    evidence.clip, clip_times, inside, max(20, round(1000 * step)), figures / name
                )
                items.append({"title": "The incident as a clip (red: inside it)", "file": name})
            for key, ylabel, label in (
                ("cfam", "energy", "CFAM energy curves (Figs. 5-6)"),
                ("sfam", "DSSIM", "SFAM DSSIM curves (Figs. 8-9)"),
            ):
                result = monitors.get(key)
                if result is None:
                    continue
                shown = [p for p in positions if np.isfinite(result.curves[p]).all()]
                if not shown:
                    continue
                figure = plots.curve_strip(
                    [display[p] for p in shown],
                    result.curves[shown],
                    result.grid,
                    [float(steering[p]) for p in shown],
                    [f"t={t_s[p]:.2f} s" for p in shown],
                    ylabel=ylabel,
                )
                name = f"incident_{incident.id}_{key}.png"
                figure.savefig(figures / name, dpi=100)
                items.append({"title": label, "file": name})
            if evidence.predicted_at:
                figure = plots.prediction_pairs(
                    evidence.real,
                    evidence.predicted,
                    [f"t={t_s[p]:.2f} s" for p in evidence.predicted_at],
                )
                name = f"incident_{incident.id}_prediction.png"
                figure.savefig(figures / name, dpi=100)
                items.append(
                    {
                        "title": "Real vs predicted next frame under the recorded command (Fig. 7)",
                        "file": name,
                    }
                )
        out.append({**incident.as_dict(), "figures": items})
    return out


def write_report(
    analysis: Analysis,
    out: Path,
    source: dict[str, Any],
    models: dict[str, dict[str, str]],
    command: str,
) -> dict[str, Any]:
    """Write the whole report folder at ``out`` atomically; return the summary. ``source``
    and ``models``: see :func:`build_summary`."""
    with writing_folder(Path(out), "report") as staging:
        figures = staging / "figures"
        figures.mkdir()
        summary = build_summary(analysis, source, models, command)
        (staging / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
        write_frames_csv(analysis, staging / "frames.csv")
        write_curves(analysis, staging / "curves.npz")
        write_results_mcap(analysis, staging / "results.mcap")
        _timeline(analysis, figures)
        incident_figures = _incident_figures(analysis, figures)
        quality_rows = _quality_rows(summary["data_quality"])
        html = template().render(
            summary=summary, incident_figures=incident_figures, quality_rows=quality_rows
        )
        (staging / "index.html").write_text(html)
    return summary


def _timeline(analysis: Analysis, figures: Path) -> None:
    channels = analysis.channels()
    rows = [
        (name.upper(), channel.score, channel.threshold, channel.trigger)
        for name, channel in channels.items()
    ]
    cusum = [
        all(r.rule == "cusum" for r in channel.rules)
        if isinstance(channel, SensorChannel)
        else channel.rule.rule == "cusum"
        for channel in channels.values()
    ]
    spans = [(i.start_s, i.end_s) for i in analysis.incidents]
    first = int(analysis.plan.stamp_ns[0]) if len(analysis.plan) else 0
    known = [
        ((int(f["start_ns"]) - first) / 1e9, (int(f["end_ns"]) - first) / 1e9, str(f["kind"]))
        for f in analysis.known_faults
    ]
    scaled = [name.upper() for name, c in analysis.monitors.items() if c.scaled is not None]
    leads = {name.upper(): stored_command_scale(c.model) for name, c in analysis.monitors.items()}
    led = {name: s.lead.seconds for name, s in leads.items() if s is not None and s.lead}
    figure = plots.timeline(
        analysis.t_s,
        analysis.plan.steering,
        rows,
        spans,
        cusum,
        known,
        scaled=scaled,
        led=led,
        standing=analysis.plan.standing,
    )
    figure.savefig(figures / "timeline.png", dpi=100)


def _quality_rows(quality: dict[str, Any]) -> Sequence[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in quality.items():
        if key == "median_frame_interval_ns":  # read as milliseconds and a rate
            rate = f", {1e9 / value:.1f} Hz" if value else ""
            rows.append(("median frame interval", f"{value / 1e6:.1f} ms{rate}"))
        elif key != "gaps":
            rows.append((key.replace("_", " "), value))
    gaps = quality["gaps"]
    text = ", ".join(f"{g['seconds']:.2f} s" for g in gaps[:10]) + (
        " ..." if len(gaps) > 10 else ""
    )
    rows.append(("gaps", f"{len(gaps)}" + (f" ({text})" if gaps else "")))
    return rows
