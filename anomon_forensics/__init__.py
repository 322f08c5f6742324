"""anomon-forensics: offline anomaly forensics over recorded drive logs.

The Python API, beside the ``anomon-forensics`` command:

- :func:`open_log` opens an MCAP file, ROS 1 bag or ROS 2 bag folder and yields its raw
  messages in log-time order (:mod:`anomon_forensics.ingest`);
- :func:`open_drive` picks the camera and steering topics, aligns them and yields batches
  of decoded frames with the command in force at each, the streams chosen by a
  :class:`DriveOptions` (:mod:`anomon_forensics.drive`).

Heavy modules load on first use, so importing the package stays fast.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    "open_log": "anomon_forensics.ingest",
    "scan_topics": "anomon_forensics.ingest",
    "open_drive": "anomon_forensics.drive",
    "Drive": "anomon_forensics.drive",
    "DriveOptions": "anomon_forensics.drive",
    "FrameBatch": "anomon_forensics.drive",
    "FramePlan": "anomon_forensics.drive",
    "ForensicsError": "anomon_forensics.errors",
}

__all__ = ["__version__", *sorted(_LAZY)]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'anomon_forensics' has no attribute {name!r}")
    return getattr(import_module(module), name)
