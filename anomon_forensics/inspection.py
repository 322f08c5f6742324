"""What ``inspect`` reports about a log: topics, rates, spans, and the picked streams."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from .drive import DriveOptions

from .errors import ForensicsError
from .ingest import open_log, pick_camera, pick_steering, scan_topics
from .ingest.check import container_damage
from .ingest.topics import TopicStats, camera_candidates, indexed_topics, steering_candidates


@dataclass
class RolePick:
    """The topic picked for a role, or why none was: the candidates and the reason."""

    picked: str | None
    candidates: list[str]
    problem: str | None = None
    field: str | None = None


@dataclass
class LogReport:
    path: Path
    format_name: str
    size_bytes: int
    topics: list[TopicStats]
    camera: RolePick
    steering: RolePick
    warnings: list[str] = field(default_factory=list)
    #: With ``--check``: every piece of damage found (empty: none); None when not checked.
    damage: list[str] | None = None
    #: Where the counts come from: the container's ``index`` or a ``scan`` of the messages.
    counted_from: str = "scan"

    @property
    def start_ns(self) -> int | None:
        firsts = [t.first_ns for t in self.topics if t.first_ns is not None]
        return min(firsts) if firsts else None

    @property
    def end_ns(self) -> int | None:
        lasts = [t.last_ns for t in self.topics if t.last_ns is not None]
        return max(lasts) if lasts else None

    def as_dict(self) -> dict[str, Any]:
        start, end = self.start_ns, self.end_ns
        return {
            "path": str(self.path),
            "format": self.format_name,
            "size_bytes": self.size_bytes,
            "messages": sum(t.count for t in self.topics),
            "start_ns": start,
            "end_ns": end,
            "duration_s": (end - start) / 1e9 if start is not None and end is not None else 0.0,
            "topics": [
                {
                    "topic": t.topic,
                    "type": t.msgtype,
                    "count": t.count,
                    "rate_hz": round(t.rate_hz, 3),
                    "first_ns": t.first_ns,
                    "last_ns": t.last_ns,
                    "duration_s": round(t.duration_s, 6),
                    "role": t.role,
                }
                for t in self.topics
            ],
            "camera": vars(self.camera),
            "steering": vars(self.steering),
            "warnings": self.warnings,
            "counted_from": self.counted_from,
            **({} if self.damage is None else {"damage": self.damage}),
        }


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
    return path.stat().st_size


def inspect_log(path: Path, check: bool = False, scan: bool = False) -> LogReport:
    """Describe a log from its index where the container has one (MCAP summary, ROS 1
    index), else from one pass over its messages (also with ``scan``); with ``check``,
    read every message and validate the container (:mod:`ingest.check`), listing what is
    damaged in ``damage``."""
    with open_log(path) as reader:
        topics = None if scan or check else indexed_topics(reader)
        source = "index" if topics is not None else "scan"
        if topics is None:
            topics = scan_topics(reader)
        warnings = list(reader.warnings)
        format_name = reader.format_name
    damage = [*warnings, *container_damage(path)] if check else None
    types = {t.topic: t.msgtype for t in topics}
    try:
        camera = RolePick(pick_camera(path, types, None), camera_candidates(types))
    except ForensicsError as err:
        camera = RolePick(None, camera_candidates(types), str(err))
    try:
        topic, field_path = pick_steering(path, types, None, None)
        steering = RolePick(topic, steering_candidates(types), field=field_path)
    except ForensicsError as err:
        steering = RolePick(None, steering_candidates(types), str(err))
    report = LogReport(path, format_name, _size(path), topics, camera, steering, warnings, damage)
    report.counted_from = source
    return report


def format_report(report: LogReport) -> str:
    """The human-readable table ``inspect`` prints."""
    info = report.as_dict()
    lines = [
        f"{report.path}  ({report.format_name}, {report.size_bytes / 1e6:.1f} MB, "
        f"{info['messages']} messages, {info['duration_s']:.2f} s)",
    ]
    header = ("topic", "type", "count", "rate Hz", "start s", "span s", "role")
    start = report.start_ns or 0
    rows = [
        (
            t.topic,
            t.msgtype,
            str(t.count),
            f"{t.rate_hz:.2f}",
            f"{((t.first_ns or start) - start) / 1e9:.3f}",
            f"{t.duration_s:.3f}",
            t.role or "",
        )
        for t in report.topics
    ]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    for row in [header, *rows]:
        lines.append("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())
    lines.append("")
    lines.append(_describe_pick("camera", report.camera))
    lines.append(_describe_pick("steering", report.steering))
    return "\n".join(lines)


def _describe_pick(role: str, pick: RolePick) -> str:
    if pick.picked is not None:
        extra = f" field {pick.field}" if pick.field else ""
        return f"{role}: {pick.picked}{extra}"
    if pick.candidates:
        return f"{role}: ambiguous, candidates: {', '.join(pick.candidates)}"
    return f"{role}: none found"


def alignment_summary(path: Path, options: DriveOptions | None = None) -> dict[str, Any]:
    """Align the drive's camera and steering streams and summarise the result."""
    from dataclasses import asdict

    import numpy as np

    from .drive import open_drive

    with open_drive(path, options) as drive:
        plan = drive.plan
        steering = plan.steering[np.isfinite(plan.steering)]
        return {
            "selection": asdict(plan.selection),
            "frames": len(plan),
            "frames_with_command": int(steering.size),
            "steering_min": float(steering.min()) if steering.size else None,
            "steering_max": float(steering.max()) if steering.size else None,
            "data_quality": plan.quality.as_dict(),
            # What aligning found beyond the container's own warnings (shown with those).
            "warnings": [w for w in plan.warnings if w not in drive.reader.warnings],
        }


def format_alignment(summary: dict[str, Any]) -> str:
    selection = summary["selection"]
    quality = summary["data_quality"]
    lines = [
        "",
        f"aligned: {summary['frames']} frames from {selection['camera_topic']}, "
        f"{summary['frames_with_command']} with a command from {selection['steering_topic']} "
        f"({selection['steering_field']}, {selection['time_source']} time)",
    ]
    if summary["steering_min"] is not None:
        lines.append(
            f"steering range: {summary['steering_min']:.4f} .. {summary['steering_max']:.4f}"
        )
    interval = quality["median_frame_interval_ns"] / 1e6
    lines.append(
        f"data quality: median frame interval {interval:.1f} ms, {len(quality['gaps'])} gaps, "
        f"{quality['duplicate_stamps']} duplicate and {quality['backwards_stamps']} backwards "
        f"stamps, {quality['frames_without_command']} frames without command, "
        f"{quality['nonfinite_commands']} non-finite commands"
    )
    if selection.get("speed_topic"):
        lines.append(f"speed: from {selection['speed_topic']} ({selection['speed_field']})")
    else:
        lines.append("speed: none read, so a stand is judged as driving (see --speed-topic)")
    if quality.get("standing_frames"):
        lines.append(f"standing still (not judged): {quality['standing_frames']} frames")
    return "\n".join(lines)
