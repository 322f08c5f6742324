"""``analyze`` end to end: load the monitors, analyse each log, write its report."""

from __future__ import annotations

import html
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from .analysis import AnalyzeOptions, analyze_drive
from .errors import UsageError
from .report.render import write_report
from .scoring.dssim import SfamMonitor
from .scoring.energy import CfamMonitor
from .triggers import RULES


def _progress_printer(
    name: str, live: bool
) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """A rich progress bar with frames per second on a terminal; nothing elsewhere."""
    if not live:
        return (lambda done, total: None), (lambda: None)
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    progress = Progress(
        TextColumn(f"[bold]analyze {name}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]} frames/s"),
        console=Console(stderr=True),
        transient=True,
    )
    progress.start()
    task = progress.add_task("frames", total=None, rate="-")
    started = time.perf_counter()

    def update(done: int, total: int) -> None:
        rate = done / max(time.perf_counter() - started, 1e-9)
        progress.update(task, completed=done, total=total, rate=f"{rate:.0f}")

    return update, progress.stop


def run_analysis(
    logs: list[Path],
    out: Path,
    cfam_path: Path | None,
    sfam_path: Path | None,
    *,
    device: str = "cpu",
    window: tuple[int, int] | None = None,
    cfam_threshold: float | None = None,
    sfam_threshold: float | None = None,
    sensor_threshold: float | None = None,
    trigger: str | None = None,
    drive_options: dict[str, Any] | None = None,
    command: str = "anomon-forensics analyze",
    echo: Callable[[str], None] = print,
    live: bool | None = None,
) -> list[dict[str, Any]]:
    """Analyse every log and write one report each (``out`` itself for a single log, else
    ``out/<log name>/`` plus an ``out/index.html`` listing them). Returns the summaries."""
    if not logs:
        raise UsageError("give at least one log to analyse")
    if cfam_path is None and sfam_path is None:
        raise UsageError("give at least one monitor: --cfam MODEL and/or --sfam MODEL")
    if trigger not in (None, *RULES):
        raise UsageError(f"--trigger must be one of {', '.join(RULES)}, not {trigger!r}")
    cfam = CfamMonitor.load(cfam_path, device) if cfam_path is not None else None
    sfam = SfamMonitor.load(sfam_path, device) if sfam_path is not None else None
    models = {
        name: path for name, path in (("cfam", cfam_path), ("sfam", sfam_path)) if path is not None
    }
    options = AnalyzeOptions(
        cfam_threshold=cfam_threshold,
        sfam_threshold=sfam_threshold,
        sensor_threshold=sensor_threshold,
        window=window,
        trigger=trigger,
        **(drive_options or {}),
    )
    names = _report_names(logs)
    if live is None:
        live = sys.stderr.isatty() and not os.environ.get("CI")
    summaries = []
    for log, name in zip(logs, names, strict=True):
        target = out if len(logs) == 1 else out / name
        update, stop = _progress_printer(log.name, live)
        started = time.perf_counter()
        try:
            analysis = analyze_drive(log, cfam, sfam, options, update)
        finally:
            stop()
        seconds = time.perf_counter() - started
        summary = write_report(analysis, target, models, command, sfam, options.drive_options())
        summaries.append(summary)
        frames = summary["input"]["frames"]
        verdict = summary["verdict"].upper()
        incidents = summary["incidents"]
        detail = "; ".join(
            f"#{i['id']} {i['start_s']:.2f}-{i['end_s']:.2f} s {'+'.join(i['monitors']).upper()}"
            for i in incidents
        )
        echo(
            f"{log}: {verdict} ({len(incidents)} incident(s){': ' + detail if detail else ''}); "
            f"{frames} frames in {seconds:.1f} s ({frames / max(seconds, 1e-9):.0f} frames/s); "
            f"report in {target}"
        )
        for warning in analysis.warnings:
            echo(f"warning: {warning}")
    if len(logs) > 1:
        _write_index(out, names, summaries)
    return summaries


def _report_names(logs: list[Path]) -> list[str]:
    """One folder name per log, unique even when two logs share a name."""
    names: list[str] = []
    for log in logs:
        base = log.name or "log"
        name, count = base, 2
        while name in names:
            name, count = f"{base}-{count}", count + 1
        names.append(name)
    return names


def _write_index(out: Path, names: list[str], summaries: list[dict[str, Any]]) -> None:
    rows = []
    for name, summary in zip(names, summaries, strict=True):
        verdict = summary["verdict"]
        rows.append(
            f'<tr><td><a href="{html.escape(name)}/index.html">{html.escape(name)}</a></td>'
            f"<td>{html.escape(verdict)}</td><td>{len(summary['incidents'])}</td>"
            f"<td>{summary['input']['duration_s']:.1f}</td></tr>"
        )
    page = (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        "<title>anomon-forensics reports</title><style>body{font-family:system-ui,sans-serif;"
        "margin:2rem}td,th{border:1px solid #ddd;padding:.3rem .6rem}table{border-collapse:"
        "collapse}</style></head><body><h1>Drives analysed</h1><table><tr><th>drive</th>"
        "<th>verdict</th><th>incidents</th><th>duration (s)</th></tr>"
        + "".join(rows)
        + "</table></body></html>\n"
    )
    tmp = out / f".index.html.partial-{os.getpid()}"
    tmp.write_text(page)
    tmp.replace(out / "index.html")
