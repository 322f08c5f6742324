"""The index page of a folder of reports: one row per drive, linking to its report, and the
fleet summary beside it (``fleet.py``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from anomon_forensics.folders import writing_folder

from .fleet import write_fleet
from .render import template


def write_index(out: Path, names: list[str], summaries: list[dict[str, Any]]) -> None:
    """Write ``out/index.html`` listing the reports ``out/<name>/`` with their verdicts, and
    ``out/fleet.json`` and ``out/fleet.html`` summarising them."""
    rows = [
        {
            "name": name,
            "verdict": summary["verdict"],
            "incidents": len(summary["incidents"]),
            "duration_s": summary["input"]["duration_s"],
        }
        for name, summary in zip(names, summaries, strict=True)
    ]
    with writing_folder(out, "index") as staging:
        (staging / "index.html").write_text(template("index.html.j2").render(rows=rows))
        write_fleet(staging, names, summaries)
