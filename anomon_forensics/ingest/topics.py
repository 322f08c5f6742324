"""What topics a log holds, and which of them are the camera and the steering streams."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from anomon_forensics.errors import LogOpenError, TopicSelectionError, UnknownTopicError, UsageError

from .base import LogReader
from .decode import default_steering_field, is_image_type, is_measured_speed_type


@dataclass
class TopicStats:
    """One topic's type, message count and time span (log time, integer nanoseconds)."""

    topic: str
    msgtype: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def duration_s(self) -> float:
        if self.first_ns is None or self.last_ns is None:
            return 0.0
        return (self.last_ns - self.first_ns) / 1e9

    @property
    def rate_hz(self) -> float:
        """Messages per second over the topic's span (0 for fewer than two messages)."""
        return (self.count - 1) / self.duration_s if self.count > 1 and self.duration_s else 0.0

    @property
    def role(self) -> str | None:
        if is_image_type(self.msgtype):
            return "camera"
        if default_steering_field(self.msgtype) is not None:
            return "steering"
        if is_measured_speed_type(self.msgtype):
            return "speed"
        return None


def scan_topics(reader: LogReader) -> list[TopicStats]:
    """Count every topic's messages and time span in one pass, without decoding them.

    Raises :class:`LogOpenError` when a damaged log yields no complete message at all.
    """
    stats = {topic: TopicStats(topic, msgtype) for topic, msgtype in reader.topic_types().items()}
    for message in reader.messages():
        entry = stats.get(message.topic)
        if entry is None:
            entry = stats[message.topic] = TopicStats(message.topic, message.msgtype)
        entry.count += 1
        t = message.log_time_ns
        entry.first_ns = t if entry.first_ns is None else min(entry.first_ns, t)
        entry.last_ns = t if entry.last_ns is None else max(entry.last_ns, t)
    if reader.warnings and not any(s.count for s in stats.values()):
        raise LogOpenError(reader.path, "truncated or damaged before its first complete message")
    return sorted(stats.values(), key=lambda s: s.topic)


def indexed_topics(reader: LogReader) -> list[TopicStats] | None:
    """Every topic's count and span from the container's index, without reading a message;
    None when the reader has no usable index (then :func:`scan_topics`)."""
    spans_of = getattr(reader, "indexed_spans", None)
    spans = spans_of() if spans_of is not None else None
    if spans is None:
        return None
    stats = {topic: TopicStats(topic, msgtype) for topic, msgtype in reader.topic_types().items()}
    for topic, (count, first, last) in spans.items():
        entry = stats.setdefault(topic, TopicStats(topic, "(no schema)"))
        entry.count, entry.first_ns, entry.last_ns = count, first, last
    if reader.warnings and not any(s.count for s in stats.values()):
        raise LogOpenError(reader.path, "truncated or damaged before its first complete message")
    return sorted(stats.values(), key=lambda s: s.topic)


def camera_candidates(topic_types: Mapping[str, str]) -> list[str]:
    return sorted(t for t, msgtype in topic_types.items() if is_image_type(msgtype))


def steering_candidates(topic_types: Mapping[str, str]) -> list[str]:
    return sorted(t for t, m in topic_types.items() if default_steering_field(m) is not None)


def pick_camera(path: Path, topic_types: Mapping[str, str], requested: str | None) -> str:
    """The camera topic: the one requested, else the only image topic in the log."""
    if requested is not None:
        if requested not in topic_types:
            raise UnknownTopicError(path, requested, sorted(topic_types))
        return requested
    candidates = camera_candidates(topic_types)
    if len(candidates) != 1:
        raise TopicSelectionError(path, "camera", candidates, "--camera-topic")
    return candidates[0]


def speed_candidates(topic_types: Mapping[str, str]) -> list[str]:
    """The topics of a type that only reports the vehicle's motion (odometry, a speed
    report): ``decode.MEASURED_SPEED_TYPES``."""
    return sorted(t for t, m in topic_types.items() if is_measured_speed_type(m))


def pick_speed(topic_types: Mapping[str, str]) -> tuple[str | None, list[str]]:
    """The topic that gives the vehicle's speed when none is named: the log's only one of a
    measured-speed type (None where there is none, or several: which of them is the
    vehicle's own is the user's to say), and every candidate."""
    candidates = speed_candidates(topic_types)
    return (candidates[0] if len(candidates) == 1 else None), candidates


def pick_steering(
    path: Path, topic_types: Mapping[str, str], requested: str | None, field: str | None
) -> tuple[str, str]:
    """The steering topic and field.

    Without ``requested``, the only topic of a known steering type wins; among several, the
    only one with ``steer`` in its name. Without ``field``, the type's default field.
    """
    if requested is not None:
        if requested not in topic_types:
            raise UnknownTopicError(path, requested, sorted(topic_types))
        topic = requested
    else:
        candidates = steering_candidates(topic_types)
        if len(candidates) > 1:
            named = [t for t in candidates if "steer" in t.lower()]
            candidates = named if len(named) == 1 else candidates
        if len(candidates) != 1:
            raise TopicSelectionError(path, "steering", candidates, "--steering-topic")
        topic = candidates[0]
    chosen = field or default_steering_field(topic_types[topic])
    if chosen is None:
        raise UsageError(
            f"{path}: {topic} ({topic_types[topic]}) has no default steering field; "
            "give one with --steering-field"
        )
    return topic, chosen
