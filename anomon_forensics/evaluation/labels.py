"""An engineer's own labels for a real drive: ``<log>.labels.csv`` or ``<log>.labels.json``.

Each row is one fault: ``start`` and ``end`` in seconds from the drive's first camera frame
(or ``start_ns`` and ``end_ns`` on the log's own clock), ``fault_class`` (``controller``,
``system`` or ``sensor``) and an optional ``note``. A labels file without rows marks a nominal
drive. The JSON form is a list of such objects, or ``{"faults": [...]}``.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

from anomon_forensics.errors import UsageError

#: Which channel should catch each fault class.
CLASS_CHANNEL = {"controller": "cfam", "system": "sfam", "sensor": "sensor"}
SUFFIXES = (".labels.csv", ".labels.json")


def labels_path(log: Path) -> Path | None:
    """The labels file beside ``log``, if there is one."""
    for suffix in SUFFIXES:
        path = log.with_name(log.name + suffix)
        if path.is_file():
            return path
    return None


def _rows(path: Path) -> list[dict[str, Any]]:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise UsageError(f"{path}: not a readable labels file ({err})") from None
    if path.suffix == ".csv":
        return [dict(row) for row in csv.DictReader(text.splitlines())]
    try:
        data = json.loads(text)
    except ValueError as err:
        raise UsageError(f"{path}: not a readable labels file ({err})") from None
    rows = data.get("faults") if isinstance(data, dict) else data
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise UsageError(f'{path}: expected a list of faults or {{"faults": [...]}}')
    return rows


def _time(row: dict[str, Any], key: str, first_ns: int, path: Path, line: int) -> int:
    try:
        if row.get(f"{key}_ns") not in (None, ""):
            return int(row[f"{key}_ns"])
        seconds = float(row[key])
    except (KeyError, TypeError, ValueError):
        raise UsageError(
            f"{path}: fault {line} needs {key} (seconds from the first frame) or {key}_ns"
        ) from None
    if not math.isfinite(seconds):
        raise UsageError(f"{path}: fault {line} has a {key} that is not a number")
    return first_ns + round(seconds * 1e9)


def read_labels(path: Path, first_ns: int) -> list[dict[str, Any]]:
    """The faults of a labels file as the evaluation's fault intervals, on the log's clock
    (``first_ns``: the stamp of the drive's first frame)."""
    faults = []
    for line, row in enumerate(_rows(path), start=1):
        fault_class = str(row.get("fault_class", "")).strip()
        if fault_class not in CLASS_CHANNEL:
            raise UsageError(
                f"{path}: fault {line} has fault_class {fault_class!r}; use one of "
                f"{', '.join(CLASS_CHANNEL)}"
            )
        start = _time(row, "start", first_ns, path, line)
        end = _time(row, "end", first_ns, path, line)
        if end <= start:
            raise UsageError(f"{path}: fault {line} ends before it starts")
        faults.append(
            {
                "kind": fault_class,
                "fault_class": fault_class,
                "start_ns": start,
                "end_ns": end,
                "start_s": (start - first_ns) / 1e9,
                "end_s": (end - first_ns) / 1e9,
                "monitors": [CLASS_CHANNEL[fault_class]],
                "note": str(row.get("note", "") or ""),
            }
        )
    return faults


def truth_path(log: Path) -> Path:
    """Where the simulator writes a drive's truth: beside it, ``LOG.truth.json``."""
    return log.with_name(log.name + ".truth.json")


def read_truth(log: Path) -> dict[str, Any]:
    path = truth_path(log)
    try:
        truth = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise UsageError(f"{path}: not a readable simulator truth file ({err})") from None
    if not isinstance(truth, dict) or not {"scenario", "fault_intervals"} <= truth.keys():
        raise UsageError(f"{path}: not a simulator truth file (no scenario or fault_intervals)")
    return truth


def known_faults(log: Path, first_ns: int) -> tuple[list[dict[str, Any]], str | None]:
    """The faults known to lie in a drive, from its simulator truth or its labels file, and
    which file said so (None: neither is there)."""
    if truth_path(log).is_file():
        return list(read_truth(log)["fault_intervals"]), truth_path(log).name
    labels = labels_path(log)
    if labels is not None:
        return read_labels(labels, first_ns), labels.name
    return [], None
