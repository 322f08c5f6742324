"""The fleet summary of a run over several logs: ``fleet.json`` and ``fleet.html``.

Drives and hours analysed, verdicts, incidents per hour by monitor (an incident both
monitors raised counts for each), the drives with the most incidents, and every drive with a
data-quality problem (an error, too little examined, frames or commands lost, gaps).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

from anomon_forensics import __version__

from .render import template

VERDICTS = ("pass", "incident", "inconclusive", "error")
CHANNELS = ("cfam", "sfam", "sensor")
#: How many of the drives with the most incidents the summary lists.
TOP_DRIVES = 10
#: data_quality counters a drive is listed for, with what the fleet page calls them.
QUALITY_COUNTS = {
    "undecodable_frames": "undecodable camera frames",
    "undecodable_commands": "undecodable steering messages",
    "frames_without_command": "frames without a steering command",
    "backwards_stamps": "stamps going backwards",
    "duplicate_stamps": "repeated stamps",
    "nonfinite_commands": "non-finite steering commands",
}


def _problems(summary: dict[str, Any]) -> list[str]:
    if summary.get("error"):
        return [f"not analysed: {summary['error']}"]
    problems = []
    if not summary["examined"]["enough"]:
        problems.append(summary["examined"]["text"])
    quality = summary["data_quality"]
    problems += [f"{quality[key]} {text}" for key, text in QUALITY_COUNTS.items() if quality[key]]
    if quality["gaps"]:
        seconds = sum(gap["seconds"] for gap in quality["gaps"])
        problems.append(f"{len(quality['gaps'])} camera gap(s), {seconds:.1f} s in all")
    return problems


def fleet_summary(names: list[str], summaries: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``fleet.json`` content of reports ``<name>/`` with these summaries (in run order)."""
    rows = []
    for name, summary in zip(names, summaries, strict=True):
        hours = summary["input"]["duration_s"] / 3600
        incidents = len(summary["incidents"])
        rows.append(
            {
                "name": name,
                "path": summary["input"]["path"],
                "report": f"{name}/index.html",
                "verdict": summary["verdict"],
                "duration_s": summary["input"]["duration_s"],
                "incidents": incidents,
                "incidents_per_hour": incidents / hours if hours > 0 else None,
                "problems": _problems(summary),
            }
        )
    hours = sum(row["duration_s"] for row in rows) / 3600
    by_channel: Counter[str] = Counter()
    for summary in summaries:
        for incident in summary["incidents"]:
            by_channel.update(set(incident["monitors"]))
    verdicts = Counter(row["verdict"] for row in rows)
    total = sum(row["incidents"] for row in rows)
    ranked = sorted((r for r in rows if r["incidents"]), key=lambda r: -r["incidents"])
    return {
        "tool_version": __version__,
        "drives": len(rows),
        "hours": hours,
        "verdicts": {verdict: verdicts.get(verdict, 0) for verdict in VERDICTS},
        "incidents": total,
        "incidents_per_hour": {
            "all": total / hours if hours > 0 else None,
            **{c: by_channel.get(c, 0) / hours if hours > 0 else None for c in CHANNELS},
        },
        "most_incidents": ranked[:TOP_DRIVES],
        "data_quality": [r for r in rows if r["problems"]],
        "logs": rows,
    }


def write_fleet(staging: Path, names: list[str], summaries: list[dict[str, Any]]) -> None:
    """Write ``fleet.json`` and ``fleet.html`` into ``staging`` (the index's folder)."""
    fleet = fleet_summary(names, summaries)
    (staging / "fleet.json").write_text(json.dumps(fleet, indent=2) + "\n")
    (staging / "fleet.html").write_text(template("fleet.html.j2").render(fleet=fleet))
