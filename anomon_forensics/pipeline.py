"""``analyze`` end to end, one stage after the other, data flowing one way:

    ingest -> align (``drive.py``: the aligned frame plan)
           -> scoring (``scoring/drive_pass.py``: curves and deviations)
           -> detection (``detection/``: channels, triggers, incidents)
           -> evidence (``evidence.py``: the frames and predictions the report shows)
           -> report (``report/``: writes what it is given)

The log is read in one scoring pass and, while it is still open, once more for only the
frames the report shows; the report never opens it. An executor with several workers may
score a long log's time slices on them instead (``scoring/parts.py``), joined into the very
scores of one pass before detection.
"""

from __future__ import annotations

import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .analysis import Analysis, AnalyzeOptions
from .ci_outputs import DriveResult
from .detection.calibrate import unreachable_note
from .detection.channels import DetectionOptions, check_rule_name, deviation_channel, sensor_channel
from .detection.coverage import coverage_warnings, mark_incidents
from .detection.incidents import find_incidents
from .drive import Drive, DriveOptions, FramePlan, open_drive
from .errors import ForensicsError, UsageError
from .evidence import gather_evidence
from .folders import atomic_file, check_output_folder, claim_folder, output_errors
from .hashing import path_sha256
from .ingest import sniff_format
from .monitors import load_monitor, require_a_monitor
from .report.index import write_index
from .report.render import write_report
from .report.results_mcap import check_results_target
from .scoring.drive_pass import frame_interval, score_drive, sfam_stride
from .scoring.dssim import SfamMonitor
from .scoring.energy import CfamMonitor
from .scoring.parts import ScoredPart, Span, cut, join_parts, slice_spans, sum_timings
from .terminal import printable

FORMAT_NAMES = {"mcap": "MCAP", "ros1": "ROS 1 bag", "ros2": "ROS 2 bag", "ros2-file": "ROS 2 bag"}


def _check_rate(path: Path, plan: FramePlan, interval_ns: int) -> None:
    median = plan.quality.median_frame_interval_ns
    if median and median > 1.5 * interval_ns:
        raise UsageError(
            f"{path}: camera frames are {median / 1e6:.0f} ms apart, but the model was trained "
            f"at {interval_ns / 1e6:.0f} ms; a slower log cannot be analysed with it"
        )


def _check_range(path: Path, plan: FramePlan, name: str, low: float, high: float) -> None:
    steering = plan.steering[np.isfinite(plan.steering)]
    if steering.size == 0:
        raise UsageError(f"{path}: no frame has a steering command to check")
    span = high - low
    outside = (steering < low - 0.5 * span) | (steering > high + 0.5 * span)
    if outside.mean() > 0.2:
        raise UsageError(
            f"{path}: the steering values ({steering.min():.3g} .. {steering.max():.3g}) do not "
            f"fit the {name} model's training range ({low:.3g} .. {high:.3g}); wrong "
            "--steering-field, other units, or a model of another vehicle"
        )


#: Scores spans of a log as parts, each on its own (here or on other workers):
#: ``spans -> [ScoredPart]``.
PartRunner = Callable[[list[Span]], list[ScoredPart]]


@contextmanager
def _opened(
    path: Path, cfam: CfamMonitor | None, sfam: SfamMonitor | None, options: AnalyzeOptions
) -> Iterator[tuple[Drive, int | None]]:
    """The log opened at the monitors' frame rate and checked against them: the drive and
    the interval its plan was resampled to (None: not resampled)."""
    interval = frame_interval(cfam, sfam)
    with open_drive(path, options.drive) as drive:
        median = drive.plan.quality.median_frame_interval_ns
        _check_rate(path, drive.plan, interval)
        resample = interval if median and median < 0.75 * interval else None
        if resample is not None:
            drive.plan = drive.plan.resampled(resample)
        for monitor, name in ((cfam, "CFAM"), (sfam, "SFAM")):
            if monitor is not None:
                _check_range(path, drive.plan, name, monitor.scale.low, monitor.scale.high)
        yield drive, resample


def score_part(
    path: Path | str,
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    options: AnalyzeOptions,
    span: Span,
) -> ScoredPart:
    """Score the plan positions ``span`` of a log: one part of a sliced analysis."""
    require_a_monitor(cfam, sfam)
    with _opened(Path(path), cfam, sfam, options) as (drive, _):
        timings: dict[str, float] = {}
        scores = score_drive(drive, cfam, sfam, options.batch_size, None, timings, span)
        return ScoredPart(
            span[0],
            span[1],
            cut(scores, span),
            set(drive.undecodable),
            list(drive.reader.warnings),
            timings,
        )


def analyze_drive(
    path: Path | str,
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    options: AnalyzeOptions,
    on_batch: Callable[[int, int], None] | None = None,
    evidence: bool = False,
    parts: PartRunner | None = None,
) -> Analysis:
    """Score one drive, find its incidents and, with ``evidence``, gather what the report
    shows of them. ``on_batch(done, total)`` reports the scoring pass's progress. With
    ``parts`` and ``options.slice_s``, a log longer than a slice is scored in slices by
    ``parts`` and joined (the same scores as one pass), the rest as here."""
    require_a_monitor(cfam, sfam)
    path = Path(path)
    stride = sfam_stride(cfam, sfam) if sfam is not None else 1
    detection = options.detection
    with _opened(path, cfam, sfam, options) as (drive, resample):
        plan = drive.plan
        timings: dict[str, float] = {}
        spacing = resample or plan.quality.median_frame_interval_ns
        spans = (
            slice_spans(len(plan), spacing, options.slice_s, options.batch_size)
            if parts is not None and options.slice_s is not None
            else []
        )
        if len(spans) > 1 and parts is not None:
            scored = parts(spans)
            scores = join_parts(scored, len(plan), cfam, sfam)
            drive.absorb(scored)
            timings.update(sum_timings(scored))
        else:
            scores = score_drive(drive, cfam, sfam, options.batch_size, on_batch, timings)
        # A standing vehicle's camera repeats its scene as a frozen one does, and its commands
        # move nothing: no monitor judges those frames.
        scores = {name: s.unscored_at(plan.standing) for name, s in scores.items()}
        warnings = [*drive.warnings, *_damage_warnings(path, plan)]
        analysis = Analysis(path, plan, {}, [], None, warnings, resample, stride, timings)
        interval = analysis.frame_interval_ns
        analysis.monitors = {
            name: deviation_channel(s, detection, interval, plan.steering)
            for name, s in scores.items()
        }
        analysis.sensor = sensor_channel(scores, detection, interval, stride)
        analysis.incidents = find_incidents(analysis.channels(), plan.stamp_ns)
        mark_incidents(analysis.incidents, analysis.monitors, plan.steering, plan.speed)
        analysis.warnings.extend(
            coverage_warnings(path, analysis.monitors, plan.steering, interval, plan.speed)
        )
        first = int(plan.stamp_ns[0]) if len(plan) else 0
        analysis.known_faults, analysis.known_faults_source = _known_faults(path, first)
        if evidence:
            started = time.perf_counter()
            analysis.evidence = gather_evidence(drive, analysis.incidents, sfam, stride)
            timings["evidence"] = time.perf_counter() - started
    return analysis


def _known_faults(path: Path, first_ns: int) -> tuple[list[dict[str, Any]], str | None]:
    """The faults a truth or labels file beside the log records (the report shows them)."""
    from .evaluation.labels import known_faults  # evaluation builds on this module

    return known_faults(path, first_ns)


def _damage_warnings(path: Path, plan: FramePlan) -> list[str]:
    quality = plan.quality
    counts = (
        (quality.undecodable_frames, "camera frames could not be decoded"),
        (quality.undecodable_commands, "steering messages could not be decoded"),
    )
    return [f"{path}: {count} {what} and were skipped" for count, what in counts if count]


#: The fault class each monitor's deviation is for, as the warning names it.
DEVIATION_FAULTS = {"cfam": "controller", "sfam": "actuator"}


def _blind_monitors(
    monitors: Iterable[tuple[str, Path | None, Any, float | None]],
    window: tuple[int, int] | None,
    trigger: str | None,
) -> list[str]:
    """A line for each monitor whose calibrated deviation rule no fault can set off
    (``detection.calibrate.unreachable_note``): a drive it passes was examined, but its
    silence says nothing of the faults it is for. Not for a rule given on the command line."""
    lines = []
    for kind, path, monitor, threshold in monitors:
        if monitor is None or threshold is not None or window is not None:
            continue
        note = unreachable_note(monitor.record, trigger)
        if note is None:
            continue
        lines.append(
            f"{path}: a drive without a {kind.upper()} alarm says nothing of "
            f"{DEVIATION_FAULTS[kind]} faults: {note}"
        )
    return lines


def describe_source(path: Path) -> dict[str, Any]:
    """What the report says of the log it analysed: format, size and digest."""
    size = (
        sum(p.stat().st_size for p in path.rglob("*") if p.is_file())
        if path.is_dir()
        else path.stat().st_size
    )
    return {
        "format": FORMAT_NAMES[sniff_format(path)],
        "size_bytes": size,
        "sha256": path_sha256(path),
    }


def _progress_printer(
    name: str, live: bool
) -> tuple[Callable[[int, int], None], Callable[[], None]]:
    """A rich progress bar with frames per second on a terminal; nothing elsewhere."""
    if not live:
        return (lambda done, total: None), (lambda: None)
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    progress = Progress(
        TextColumn(f"[bold]analyze {name}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]} frames/s"),
        TimeElapsedColumn(),
        TextColumn("left"),
        TimeRemainingColumn(),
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
    **options: Any,
) -> list[dict[str, Any]]:
    """:func:`analyze_logs`, returning each log's summary (or, with ``keep_going``, the
    record of why it failed)."""
    return [
        result.as_record() for result in analyze_logs(logs, out, cfam_path, sfam_path, **options)
    ]


def analyze_logs(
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
    drive: DriveOptions | None = None,
    command: str = "anomon-forensics analyze",
    echo: Callable[[str], None] = print,
    warn: Callable[[str], None] | None = None,
    live: bool | None = None,
    keep_going: bool = False,
    results_mcap: Path | None = None,
    verbose: bool = False,
    executor: Executor | None = None,
    slice_s: float | None = None,
) -> list[DriveResult]:
    """Analyse every log and write one report each (``out`` itself for a single log, else
    ``out/<log name>/`` plus an ``out/index.html`` listing them). Every log, model and output
    folder is checked before the first frame is scored. ``echo`` gets a line per log, ``warn``
    (default: standard error) every warning. With ``keep_going`` a log that cannot be read or
    analysed is recorded (its one-line error) and the others go on; without, it stops the run.
    ``slice_s``: an ``executor`` that scores slices of a log on several workers (Ray's) splits
    a longer log into slices of about this many seconds (``scoring/parts.py``)."""
    if warn is None:
        warn = _to_stderr
    if not logs:
        raise UsageError("give at least one log to analyse")
    require_a_monitor(cfam_path, sfam_path)
    check_rule_name(trigger)
    cfam = load_monitor(cfam_path, "cfam", device) if cfam_path is not None else None
    sfam = load_monitor(sfam_path, "sfam", device) if sfam_path is not None else None
    models = {
        name: {"path": str(path), "sha256": path_sha256(path)}
        for name, path in (("cfam", cfam_path), ("sfam", sfam_path))
        if path is not None
    }
    detection = DetectionOptions(
        cfam_threshold=cfam_threshold,
        sfam_threshold=sfam_threshold,
        sensor_threshold=sensor_threshold,
        window=window,
        trigger=trigger,
    )
    if slice_s is not None and not slice_s > 0:
        raise UsageError("--slice-seconds must be positive")
    options = AnalyzeOptions(drive or DriveOptions(), detection, slice_s=slice_s)
    unreadable: dict[Path, str] = {}
    for log in logs:
        try:
            sniff_format(log)  # a missing or unreadable log fails before the first is scored
        except ForensicsError as err:
            if not keep_going:
                raise
            unreadable[log] = str(err)
    names = _report_names(logs)
    targets = [out] if len(logs) == 1 else [out / name for name in names]
    for target in {out, *targets}:
        check_output_folder(target, logs)
    if results_mcap is not None:
        if len(logs) > 1:
            raise UsageError("--mcap takes one log; with several, each report has its own")
        check_results_target(results_mcap)
    if len(logs) > 1:
        claim_folder(out, "index")
    if live is None:
        live = sys.stderr.isatty() and not os.environ.get("CI")
    jobs = [
        LogJob(log, target, cfam_path, sfam_path, device, options, models, command, verbose)
        for log, target in zip(logs, targets, strict=True)
        if log not in unreadable
    ]
    outcomes: Iterable[JobOutcome] = (
        _run_here(jobs, cfam, sfam, live, echo, warn) if executor is None else executor(jobs)
    )
    for log in unreadable:
        warn(f"error: {unreadable[log]} (skipped; --keep-going)")
    done: dict[Path, DriveResult] = {}
    for job, result, lines in outcomes:
        for stream, line in lines:
            (echo if stream == "echo" else warn)(line)
        if result.error is not None:
            if not keep_going:
                raise JobError(result.error)
            warn(f"error: {result.error} (skipped; --keep-going)")
        done[job.target] = result
        if results_mcap is not None and result.report is not None:
            with output_errors(results_mcap), atomic_file(results_mcap) as tmp:
                shutil.copyfile(result.report / "results.mcap", tmp)
    results = [
        DriveResult(log, None, error=unreadable[log]) if log in unreadable else done[target]
        for log, target in zip(logs, targets, strict=True)
    ]
    if len(logs) > 1:
        write_index(out, names, [result.as_record() for result in results])
    # Said after the verdicts, where a reader of a PASS looks, and never before an error.
    for line in _blind_monitors(
        (("cfam", cfam_path, cfam, cfam_threshold), ("sfam", sfam_path, sfam, sfam_threshold)),
        window,
        trigger,
    ):
        warn(f"warning: {line}")
    return results


@dataclass(frozen=True)
class LogJob:
    """Everything needed to analyse one log into its report folder, in any process that can
    read the log and the model files (so it holds paths, not loaded monitors)."""

    log: Path
    target: Path
    cfam_path: Path | None
    sfam_path: Path | None
    device: str
    options: AnalyzeOptions
    models: dict[str, dict[str, str]]
    command: str
    verbose: bool = False


#: What running a job gives: its job, its result, and the lines it would have printed
#: (``("echo" | "warn", text)``), printed by the process that started the run.
JobOutcome = tuple[LogJob, DriveResult, list[tuple[str, str]]]
#: Runs jobs and yields their outcomes (in any order), each as soon as it is done.
Executor = Callable[[list[LogJob]], Iterable[JobOutcome]]


class JobError(ForensicsError):
    """A log of a run could not be analysed (its one-line error)."""


def run_job(
    job: LogJob,
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    echo: Callable[[str], None],
    warn: Callable[[str], None],
    live: bool = False,
    parts: PartRunner | None = None,
) -> DriveResult:
    """Analyse the job's log with the loaded monitors (its slices by ``parts``, where the
    executor scores them elsewhere): its result, or the one-line error that stopped it."""
    try:
        summary = _analyze_one(
            job.log,
            job.target,
            cfam,
            sfam,
            job.options,
            job.models,
            job.command,
            live,
            echo,
            warn,
            job.verbose,
            parts,
        )
    except ForensicsError as err:
        return DriveResult(job.log, None, error=str(err))
    return DriveResult(job.log, job.target, summary)


def _run_here(
    jobs: list[LogJob],
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    live: bool,
    echo: Callable[[str], None],
    warn: Callable[[str], None],
) -> Iterator[JobOutcome]:
    """The jobs one after the other in this process, printing as they go (the caller stops
    asking for more at an error it does not keep going past)."""
    for job in jobs:
        yield job, run_job(job, cfam, sfam, echo, warn, live), []


def _analyze_one(
    log: Path,
    target: Path,
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    options: AnalyzeOptions,
    models: dict[str, dict[str, str]],
    command: str,
    live: bool,
    echo: Callable[[str], None],
    warn: Callable[[str], None],
    verbose: bool = False,
    parts: PartRunner | None = None,
) -> dict[str, Any]:
    """Analyse one log, write its report, say what was found; return its summary."""
    update, stop = _progress_printer(log.name, live)
    started = time.perf_counter()
    try:
        analysis = analyze_drive(log, cfam, sfam, options, update, evidence=True, parts=parts)
    finally:
        stop()
    seconds = time.perf_counter() - started
    with _status(f"writing the report of {log.name} to {target}", live):
        summary = write_report(analysis, target, describe_source(log), models, command)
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
    if verbose:
        stages = ", ".join(f"{stage} {spent:.1f} s" for stage, spent in analysis.timings.items())
        echo(f"  {log.name}: {stages}")
    for warning in analysis.warnings:
        warn(f"warning: {warning}")
    if not summary["examined"]["enough"]:
        warn(f"warning: {log}: {summary['examined']['text']}")
    return summary


@contextmanager
def _status(text: str, live: bool) -> Iterator[None]:
    """A spinner with ``text`` on a terminal while the block runs (nothing elsewhere)."""
    if not live:
        yield
        return
    from rich.console import Console

    with Console(stderr=True).status(text):
        yield


def _to_stderr(line: str) -> None:
    print(printable(line), file=sys.stderr)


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
