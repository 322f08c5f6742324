"""A long log scored in parts (time slices) by several workers, joined into the whole pass.

A part is a run of whole scoring batches (``score_drive``'s blocks of plan positions), so
that every frame of it meets the very batch, and SFAM window, that the whole pass gives it:
joined, the parts' scores equal the whole pass's bit for bit. Detection, incidents and the
report then run once, on the joined scores, as for a log scored in one pass.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .drive_pass import MonitorScores
from .dssim import SfamMonitor
from .energy import CfamMonitor

Span = tuple[int, int]


def slice_spans(frames: int, interval_ns: int, seconds: float, batch_size: int) -> list[Span]:
    """``(start, stop)`` plan positions of parts of about ``seconds`` each, whole batches of
    ``batch_size`` frames (at least one), covering ``0..frames-1``."""
    if not seconds > 0:
        raise ValueError("a slice must be longer than 0 s")
    per_slice = seconds * 1e9 / max(interval_ns, 1)
    length = batch_size * max(1, math.ceil(per_slice / batch_size))
    return [(start, min(frames, start + length)) for start in range(0, max(frames, 1), length)]


@dataclass
class ScoredPart:
    """One part's scores, ``(stop - start,)`` rows each (no model record: the joining
    process has it), the camera ordinals it could not decode, what reading it warned of,
    and its seconds per stage."""

    start: int
    stop: int
    scores: dict[str, MonitorScores]
    undecodable: set[int] = field(default_factory=set)
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)


def cut(scores: dict[str, MonitorScores], span: Span) -> dict[str, MonitorScores]:
    """The rows ``span`` of whole-log ``scores``, without the model records."""
    start, stop = span
    return {
        name: replace(
            s,
            curves=s.curves[start:stop].copy(),
            best=s.best[start:stop].copy(),
            deviation=s.deviation[start:stop].copy(),
            detail=s.detail[start:stop].copy(),
            camera_detail=s.camera_detail[start:stop].copy(),
            model={},
        )
        for name, s in scores.items()
    }


def join_parts(
    parts: list[ScoredPart], frames: int, cfam: CfamMonitor | None, sfam: SfamMonitor | None
) -> dict[str, MonitorScores]:
    """The whole log's scores ``(frames,)`` from parts covering it, in any order."""
    covered = np.zeros(frames, dtype=np.int64)
    for part in parts:
        covered[part.start : part.stop] += 1
    if not (covered == 1).all():
        raise ValueError("the parts do not cover the log once each")
    joined: dict[str, MonitorScores] = {}
    for name, monitor in (("cfam", cfam), ("sfam", sfam)):
        if monitor is None:
            continue
        pieces = sorted(((p.start, p.scores[name]) for p in parts), key=lambda item: item[0])
        joined[name] = MonitorScores(
            name=name,
            grid=monitor.grid,
            curves=np.concatenate([s.curves for _, s in pieces]),
            best=np.concatenate([s.best for _, s in pieces]),
            deviation=np.concatenate([s.deviation for _, s in pieces]),
            detail=np.concatenate([s.detail for _, s in pieces]),
            camera_detail=np.concatenate([s.camera_detail for _, s in pieces]),
            model=monitor.record,
        )
    return joined


def sum_timings(parts: list[ScoredPart]) -> dict[str, float]:
    """Seconds per stage over all parts (work done, not wall time)."""
    total: dict[str, float] = {}
    for part in parts:
        for stage, seconds in part.timings.items():
            total[stage] = total.get(stage, 0.0) + seconds
    return total
