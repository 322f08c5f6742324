"""Log times as people read them: integer nanoseconds since the Unix epoch to UTC text."""

from __future__ import annotations

import re
from datetime import datetime, timezone

_ISO = re.compile(r"^(\d{4}-\d\d-\d\d[T ]\d\d:\d\d(?::\d\d)?)(\.\d+)?(Z|[+-]\d\d:\d\d)?$")


def utc_iso(ns: int) -> str:
    """``2023-11-14T22:13:20.012426817Z``: ISO 8601 in UTC, to the nanosecond."""
    seconds, nanos = divmod(int(ns), 1_000_000_000)
    moment = datetime.fromtimestamp(seconds, tz=timezone.utc)
    return f"{moment:%Y-%m-%dT%H:%M:%S}.{nanos:09d}Z"


def parse_time(spec: str, first_ns: int, option: str) -> int:
    """A time given on the command line, as log-time nanoseconds: seconds from the log's
    first frame (``12.5``), absolute nanoseconds (``1700000000000000000``) or UTC ISO 8601
    (``2023-11-14T22:13:20.5Z``)."""
    from .errors import UsageError

    text = spec.strip()
    try:
        value = float(text)
    except ValueError:
        value = None
    if value is not None:
        if value >= 1e15:  # nanoseconds since the epoch
            return int(text) if text.isdigit() else int(value)
        return first_ns + round(value * 1e9)
    found = _ISO.match(text)
    try:
        if found is None:
            raise ValueError(text)
        base, fraction, zone = found.groups()
        moment = datetime.fromisoformat(base + ("+00:00" if zone in (None, "Z") else zone))
    except ValueError:
        raise UsageError(
            f"{option} {spec!r}: give seconds from the start, nanoseconds, or UTC ISO 8601"
        ) from None
    nanos = int((fraction or ".0")[1:10].ljust(9, "0"))  # to the nanosecond, as utc_iso
    return int(moment.timestamp()) * 1_000_000_000 + nanos
