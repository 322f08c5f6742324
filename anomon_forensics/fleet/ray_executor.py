"""Run ``analyze``'s jobs on Ray: one task per log, the monitors loaded once per worker.

Each task reads its log and the model files where they are (a local path or a shared
filesystem), analyses the log exactly as a local run does and publishes its report folder
itself; the process that started the run prints what each task would have printed and writes
the index and the fleet summary. A worker lost mid-task (killed, out of memory, its node gone)
is retried by Ray on another worker up to ``retries`` times: the report is published
atomically (``folders.writing_folder``), so a retry finds no half-written report to trust,
and the dead attempt's leftovers are removed by the next one. An error of the log itself (a
damaged file) is not retried: it would fail again.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from anomon_forensics.ci_outputs import DriveResult
from anomon_forensics.errors import ForensicsError, UsageError
from anomon_forensics.monitors import load_monitor
from anomon_forensics.pipeline import Executor, JobOutcome, LogJob, PartRunner, run_job, score_part
from anomon_forensics.scoring.parts import ScoredPart, Span


@dataclass(frozen=True)
class RayOptions:
    """``address``: a running cluster's (``ray://host:10001``, ``host:6379`` or ``auto``);
    None starts a local Ray on this machine for the run, with ``local_cpus`` CPUs (None: all).
    ``num_cpus``/``num_gpus``: what each task reserves; ``retries``: how often a task lost
    with its worker is tried again."""

    address: str | None = None
    num_cpus: float = 1.0
    num_gpus: float = 0.0
    retries: int = 3
    local_cpus: int | None = None


#: The monitors this worker process has loaded, by model files (path, size, mtime) and device.
_LOADED: dict[tuple[Any, ...], tuple[Any, Any]] = {}


def _file_key(path: Path | None) -> tuple[str, int, int] | None:
    if path is None:
        return None
    stat = path.stat()
    return str(path), stat.st_size, stat.st_mtime_ns


def loaded_monitors(job: LogJob) -> tuple[Any, Any]:
    """The job's CFAM and SFAM (None where not given), loaded once per worker process."""
    key = (_file_key(job.cfam_path), _file_key(job.sfam_path), job.device)
    if key not in _LOADED:
        _LOADED.clear()  # one set of monitors per worker: a fleet run uses one
        cfam = load_monitor(job.cfam_path, "cfam", job.device) if job.cfam_path else None
        sfam = load_monitor(job.sfam_path, "sfam", job.device) if job.sfam_path else None
        _LOADED[key] = (cfam, sfam)
    return _LOADED[key]


def analyze_task(
    job: LogJob, options: RayOptions | None = None
) -> tuple[DriveResult, list[tuple[str, str]]]:
    """The body of one Ray task: the job's result and the lines it printed. A log longer
    than ``job.options.slice_s`` is scored in slices, one nested task each (this task's CPUs
    are free while it waits for them), and joined here."""
    lines: list[tuple[str, str]] = []
    try:
        cfam, sfam = loaded_monitors(job)
    except ForensicsError as err:  # a model file this worker cannot read: the log's error
        return DriveResult(job.log, None, error=f"{job.log}: {err}"), lines
    result = run_job(
        job,
        cfam,
        sfam,
        lambda line: lines.append(("echo", line)),
        lambda line: lines.append(("warn", line)),
        parts=None if job.options.slice_s is None else _part_runner(job, options or RayOptions()),
    )
    return result, lines


def score_part_task(job: LogJob, span: Span) -> ScoredPart | str:
    """The body of one slice's task: its scores, or the one-line error of the log."""
    try:
        cfam, sfam = loaded_monitors(job)
        return score_part(job.log, cfam, sfam, job.options, span)
    except ForensicsError as err:
        return str(err)


def _part_runner(job: LogJob, options: RayOptions) -> PartRunner:
    """Scores a log's slices as nested Ray tasks, each retried like a log's task."""
    ray = _import_ray()
    task = _remote(ray, score_part_task, options)

    def run(spans: list[Span]) -> list[ScoredPart]:
        parts = ray.get([task.remote(job, span) for span in spans])
        for part in parts:
            if isinstance(part, str):  # the log itself failed: not worth retrying
                raise UsageError(part)
        return list(parts)

    return run


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise UsageError(
            "--executor ray needs the ray package: pip install 'anomon-forensics[fleet]'"
        ) from None
    return ray


def _remote(ray: Any, function: Any, options: RayOptions) -> Any:
    """``function`` as a Ray task reserving the options' resources, retried when its worker
    is lost (not when it raises: an error of the log would come again)."""
    return ray.remote(
        num_cpus=options.num_cpus,
        num_gpus=options.num_gpus,
        max_retries=options.retries,
        retry_exceptions=False,
    )(function)


def _start(ray: Any, options: RayOptions) -> bool:
    """Connect to the cluster, or start a local Ray; True when this run started it."""
    if ray.is_initialized():
        return False
    settings: dict[str, Any] = {
        "include_dashboard": False,
        "log_to_driver": False,
        "logging_level": "ERROR",
    }
    if options.address is None:
        settings["num_cpus"] = options.local_cpus
    try:
        ray.init(address=options.address, **settings)
    except (ConnectionError, RuntimeError, ValueError) as err:
        where = options.address or "this machine"
        raise UsageError(f"cannot start or reach Ray at {where}: {err}") from None
    return True


def ray_executor(options: RayOptions) -> Executor:
    """An :data:`~anomon_forensics.pipeline.Executor` running each job as a Ray task."""
    ray = _import_ray()
    if options.num_cpus <= 0 or options.num_gpus < 0 or options.retries < 0:
        raise UsageError("Ray tasks need a positive --ray-cpus and non-negative GPUs and retries")

    def run(jobs: list[LogJob]) -> Iterator[JobOutcome]:
        started_here = _start(ray, options)
        task = _remote(ray, analyze_task, options)
        pending = {task.remote(job, options): job for job in jobs}
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    job = pending.pop(ref)
                    yield (job, *_outcome(ray, ref, job, options.retries))
        finally:
            for ref in pending:  # a run stopped early leaves no task behind
                ray.cancel(ref, force=True)
            if started_here:
                ray.shutdown()

    return run


def _outcome(
    ray: Any, ref: Any, job: LogJob, retries: int
) -> tuple[DriveResult, list[tuple[str, str]]]:
    try:
        result, lines = ray.get(ref)
    except ray.exceptions.RayError as err:
        reason = type(err).__name__
        error = f"{job.log}: lost on Ray after {retries} retries ({reason})"
        return DriveResult(job.log, None, error=error), []
    return result, lines
