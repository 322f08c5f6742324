"""``results.mcap``: the analysis as an MCAP to open beside its log in Foxglove.

Every message is stamped with the source log's own recorder time (the frame's log time), so
the scores line up with the log's camera and steering when both files are opened together.
Per frame and channel (``/anomon/cfam``, ``/anomon/sfam``, ``/anomon/sensor``) a JSON message
holds the deviation, the threshold, the anomalous flag and the trigger, and for CFAM and SFAM
the best candidate command and the recorded one, so Foxglove's Plot panel plots any of them
without configuration. Incidents are ``foxglove.Log`` messages on ``/anomon/incidents`` (one
when an incident starts, one when it ends), for the Log panel.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from anomon_forensics.analysis import Analysis
from anomon_forensics.folders import check_own_file

LIBRARY = "anomon-forensics results"
CHANNEL_SCHEMA = "anomon_forensics.ChannelScore"
#: ``foxglove.Log`` as a JSON schema (Foxglove's well-known schema of that name).
LOG_SCHEMA: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer"},
    },
}
SCORE_SCHEMA: dict[str, Any] = {
    "title": CHANNEL_SCHEMA,
    "description": "One frame's score on one alarm channel of anomon-forensics",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame": {"type": "integer"},
        "deviation": {"type": ["number", "null"]},
        "score": {"type": ["number", "null"]},
        "threshold": {"type": "number"},
        "anomalous": {"type": "boolean"},
        "trigger": {"type": "boolean"},
        "best_command": {"type": ["number", "null"]},
        "recorded_command": {"type": ["number", "null"]},
    },
}
ERROR, INFO = 4, 2


def _time(ns: int) -> dict[str, int]:
    return {"sec": int(ns) // 1_000_000_000, "nsec": int(ns) % 1_000_000_000}


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def write_results_mcap(analysis: Analysis, target: Path) -> int:
    """Write ``target``; return the number of messages."""
    plan = analysis.plan
    log_ns, stamp_ns = plan.log_ns, plan.stamp_ns
    count = 0
    with target.open("wb") as stream:
        writer = Writer(stream, compression=CompressionType.ZSTD)
        writer.start(profile="", library=LIBRARY)
        score_schema = writer.register_schema(
            CHANNEL_SCHEMA, "jsonschema", json.dumps(SCORE_SCHEMA).encode()
        )
        log_schema = writer.register_schema(
            "foxglove.Log", "jsonschema", json.dumps(LOG_SCHEMA).encode()
        )
        channels = analysis.channels()
        ids = {
            name: writer.register_channel(f"/anomon/{name}", "json", score_schema)
            for name in channels
        }
        incidents_id = writer.register_channel("/anomon/incidents", "json", log_schema)
        events = _incident_events(analysis)
        columns = {
            name: (
                channel.deviation,
                channel.score,
                channel.anomalous,
                channel.trigger,
                float(channel.threshold),
                getattr(channel, "best", None),
            )
            for name, channel in channels.items()
        }
        for frame in range(len(plan)):
            while events and events[0][0] <= log_ns[frame]:
                when, body = events.pop(0)
                writer.add_message(incidents_id, when, json.dumps(body).encode(), when)
                count += 1
            for name, (deviation, score, anomalous, fired, threshold, best) in columns.items():
                body = {
                    "timestamp": _time(stamp_ns[frame]),
                    "frame": frame,
                    "deviation": _number(deviation[frame]),
                    # What the threshold and the trigger apply to (CFAM's on its command scale).
                    "score": _number(score[frame]),
                    "threshold": threshold,
                    "anomalous": bool(anomalous[frame]),
                    "trigger": bool(fired[frame]),
                    "best_command": None if best is None else _number(best[frame]),
                    "recorded_command": _number(plan.steering[frame]),
                }
                when = int(log_ns[frame])
                writer.add_message(ids[name], when, json.dumps(body).encode(), when)
                count += 1
        for when, body in events:
            writer.add_message(incidents_id, when, json.dumps(body).encode(), when)
            count += 1
        writer.finish()
    return count


def _incident_events(analysis: Analysis) -> list[tuple[int, dict[str, Any]]]:
    """``foxglove.Log`` bodies at each incident's first and last frame, in log time."""
    log_ns, stamp_ns = analysis.plan.log_ns, analysis.plan.stamp_ns
    events: list[tuple[int, dict[str, Any]]] = []
    for incident in analysis.incidents:
        monitors = "+".join(incident.monitors).upper()
        for index, level, text in (
            (
                incident.start_index,
                ERROR,
                f"incident #{incident.id} starts ({monitors}; peak deviation "
                f"{incident.peak_deviation:.3g}, {incident.end_s - incident.start_s:.2f} s)",
            ),
            (incident.end_index, INFO, f"incident #{incident.id} ends"),
        ):
            body = {
                "timestamp": _time(stamp_ns[index]),
                "level": level,
                "message": text,
                "name": "anomon-forensics",
                "file": str(analysis.path.name),
                "line": 0,
            }
            events.append((int(log_ns[index]), body))
    events.sort(key=lambda event: event[0])
    return events


def check_results_target(path: Path) -> None:
    """Refuse an ``--mcap`` path holding anything but a results MCAP of this tool."""
    check_own_file(path, "--mcap", _is_our_results)


def _is_our_results(path: Path) -> bool:
    from mcap.reader import make_reader

    try:
        with path.open("rb") as stream:
            return bool(make_reader(stream).get_header().library == LIBRARY)
    except Exception:  # not an MCAP at all
        return False
