"""Log times as people read them: integer nanoseconds since the Unix epoch to UTC text."""

from __future__ import annotations

from datetime import datetime, timezone


def utc_iso(ns: int) -> str:
    """``2023-11-14T22:13:20.012426817Z``: ISO 8601 in UTC, to the nanosecond."""
    seconds, nanos = divmod(int(ns), 1_000_000_000)
    moment = datetime.fromtimestamp(seconds, tz=timezone.utc)
    return f"{moment:%Y-%m-%dT%H:%M:%S}.{nanos:09d}Z"
