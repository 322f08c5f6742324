"""The scoring pass: every planned frame of an open drive through the monitors, in batches.

One streaming pass decodes the planned frames in batches at the sizes the monitors need.
CFAM scores each frame; SFAM scores the transition into each frame ``t + s`` from the window
``x_{t-3s..t}`` (a small carry-over buffer spans batch boundaries), so its scores sit on the
frame it validates. Only per-frame scalars and the curves (frames x N floats) are kept.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.drive import Drive, FramePlan

from .dssim import SfamMonitor
from .energy import CfamMonitor
from .images import image_detail


@dataclass
class MonitorScores:
    """One monitor over one drive: ``curves (F, N)`` over ``grid (N,)``, the best candidate,
    the deviation of the recorded command from it and the fine detail of the frame the score
    sits on, for the sensor channel, in the monitor's input image (``detail``,
    ``scoring.images.image_detail``: what model files calibrated before ``camera_detail``
    read) and at the camera's own size (``camera_detail``, ``ingest.decode.scene_detail``),
    ``(F,)`` each (NaN: not scored), and the model record they came from."""

    name: str
    grid: npt.NDArray[np.float64]
    curves: npt.NDArray[np.float32]
    best: npt.NDArray[np.float64]
    deviation: npt.NDArray[np.float64]
    detail: npt.NDArray[np.float64]
    camera_detail: npt.NDArray[np.float64]
    model: dict[str, Any]

    @property
    def scored(self) -> npt.NDArray[np.bool_]:
        return np.isfinite(self.deviation)

    def unscored_at(self, frames: npt.NDArray[np.bool_]) -> MonitorScores:
        """These scores with the ``frames (F,)`` marked left unscored (NaN throughout)."""
        if not frames.any():
            return self
        curves = self.curves.copy()
        curves[frames] = np.nan
        return replace(
            self,
            curves=curves,
            best=np.where(frames, np.nan, self.best),
            deviation=np.where(frames, np.nan, self.deviation),
            detail=np.where(frames, np.nan, self.detail),
            camera_detail=np.where(frames, np.nan, self.camera_detail),
        )


def frame_interval(cfam: CfamMonitor | None, sfam: SfamMonitor | None) -> int:
    """The finest frame interval the monitors were trained at: the log is read at it."""
    return min(m.frame_interval_ns for m in (cfam, sfam) if m is not None)


def sfam_stride(cfam: CfamMonitor | None, sfam: SfamMonitor) -> int:
    """How many frames of the read log one SFAM step spans."""
    return max(1, round(sfam.frame_interval_ns / frame_interval(cfam, sfam)))


def _empty(name: str, frames: int, monitor: CfamMonitor | SfamMonitor) -> MonitorScores:
    grid = monitor.grid
    return MonitorScores(
        name=name,
        grid=grid,
        curves=np.full((frames, grid.size), np.nan, dtype=np.float32),
        best=np.full(frames, np.nan),
        deviation=np.full(frames, np.nan),
        detail=np.full(frames, np.nan),
        camera_detail=np.full(frames, np.nan),
        model=monitor.record,
    )


def score_drive(
    drive: Drive,
    cfam: CfamMonitor | None,
    sfam: SfamMonitor | None,
    batch_size: int = 64,
    on_batch: Callable[[int, int], None] | None = None,
    timings: dict[str, float] | None = None,
    span: tuple[int, int] | None = None,
) -> dict[str, MonitorScores]:
    """Score every frame of ``drive.plan`` with the monitors given, or with ``span = (start,
    stop)`` the frames ``start..stop-1`` (the rest stay NaN): a part of a long log for one
    worker (``slice_spans``). ``on_batch(done, total)`` reports progress; ``timings`` gains
    the seconds spent per stage (decode, cfam, sfam).

    A part's scores equal the whole pass's: batches follow blocks of ``batch_size`` plan
    positions (a part starts at a block), and SFAM's first windows read the frames before
    the part, as the whole pass carries them over from its previous batch."""
    timings = {} if timings is None else timings
    for stage in ("decode", "cfam", "sfam"):
        timings.setdefault(stage, 0.0)
    plan = drive.plan
    frames = len(plan)
    start, stop = (0, frames) if span is None else span
    results: dict[str, MonitorScores] = {}
    if cfam is not None:
        results["cfam"] = _empty("cfam", frames, cfam)
    if sfam is not None:
        results["sfam"] = _empty("sfam", frames, sfam)
    sizes = [m.image_size for m in (cfam, sfam) if m is not None]
    # SFAM may be trained at a multiple of the frame interval: its windows then step by it.
    stride = sfam_stride(cfam, sfam) if sfam is not None else 1
    history = sfam.config.history if sfam is not None else 0
    carry = (history + 1) * stride
    carry_index = np.zeros(0, dtype=np.int64)
    carry_images = np.zeros((0, 1, 1, 3), dtype=np.uint8)
    clock = time.perf_counter()
    if sfam is not None and start > 0:  # the frames SFAM's first windows of the part read
        before = [
            (b.index, b.images)
            for b in drive.batches(sfam.image_size, batch_size, span=(max(0, start - carry), start))
        ]
        if before:
            carry_index = np.concatenate([index for index, _ in before])
            carry_images = np.concatenate([images for _, images in before])
    done = 0
    batches = drive.batches(
        size=sizes[0],
        batch_size=batch_size,
        also=sizes[1:],
        span=(start, stop),
        blocks=True,
        detail=True,
    )
    camera_detail = np.full(frames, np.nan)  # (F,) of every frame decoded so far
    for batch in batches:
        camera_detail[batch.index] = batch.detail
        timings["decode"] += time.perf_counter() - clock
        clock = time.perf_counter()
        if cfam is not None:
            energy, scores = cfam.score(batch.images, batch.steering)
            result = results["cfam"]
            result.curves[batch.index] = energy
            result.best[batch.index] = scores.best
            result.deviation[batch.index] = np.where(
                np.isfinite(batch.steering), scores.deviation, np.nan
            )
            result.detail[batch.index] = image_detail(batch.images)
            result.camera_detail[batch.index] = batch.detail
            timings["cfam"] += time.perf_counter() - clock
            clock = time.perf_counter()
        if sfam is not None:
            images = batch.extra.get(sfam.image_size, batch.images)
            if carry_images.shape[1:] != images.shape[1:]:
                carry_images = np.zeros((0, *images.shape[1:]), dtype=np.uint8)
            index = np.concatenate([carry_index, batch.index])
            stack = np.concatenate([carry_images, images])
            _score_sfam(sfam, plan, index, stack, results["sfam"], stride, start, camera_detail)
            carry_index, carry_images = index[-carry:], stack[-carry:]
            timings["sfam"] += time.perf_counter() - clock
        done += batch.index.size
        if on_batch is not None:
            on_batch(done, stop - start)
        clock = time.perf_counter()
    return results


def _score_sfam(
    sfam: SfamMonitor,
    plan: FramePlan,
    index: npt.NDArray[np.int64],
    images: npt.NDArray[np.uint8],
    result: MonitorScores,
    stride: int = 1,
    first: int = 0,
    camera_detail: npt.NDArray[np.float64] | None = None,
) -> None:
    """Score every transition ``t -> t+s`` (``s`` = stride) whose frames
    ``t-3s, .., t, t+s`` are all in ``images`` and whose frame ``t+s``, which the score
    belongs to, is at plan position ``first`` or later; ``camera_detail (F,)``: every plan
    frame's detail at the camera's size (NaN where not decoded)."""
    history = sfam.config.history
    offsets = np.arange(-history + 1, 2) * stride
    if index.size <= offsets[-1] - offsets[0]:
        return
    ends = np.arange(-offsets[0], index.size - offsets[-1])  # positions of t
    window = ends[:, None] + offsets[None, :]  # (W, history + 1) positions
    frame_ids = index[window]
    consecutive = (frame_ids[:, -1] - frame_ids[:, 0]) == offsets[-1] - offsets[0]
    spans = frame_ids[:, :1] + np.arange(1, offsets[-1] - offsets[0] + 1)[None, :]
    no_gap = ~plan.after_gap[np.clip(spans, 0, len(plan) - 1)].any(axis=1)
    steering = plan.steering[frame_ids]
    finite = np.isfinite(steering).all(axis=1)
    target_ids = frame_ids[:, -1]
    fresh = np.isnan(result.deviation[target_ids])  # not scored in an earlier batch
    valid = consecutive & no_gap & finite & fresh & (target_ids >= first)
    if not valid.any():
        return
    window, steering, target_ids = window[valid], steering[valid], target_ids[valid]
    curves, scores = sfam.score(
        images[window[:, :history]], steering[:, :history], images[window[:, -1]], steering[:, -1]
    )
    result.curves[target_ids] = curves
    result.best[target_ids] = scores.best  # type: ignore[attr-defined]
    result.deviation[target_ids] = scores.deviation  # type: ignore[attr-defined]
    result.detail[target_ids] = image_detail(images[window[:, -1]])
    if camera_detail is not None:
        result.camera_detail[target_ids] = camera_detail[target_ids]
