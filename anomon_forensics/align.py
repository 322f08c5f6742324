"""Time alignment of camera frames and steering commands.

Pure functions on integer-nanosecond timestamps (``np.int64`` arrays). Nothing here reads
a log; :mod:`anomon_forensics.drive` feeds these functions from one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Int64Array = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]

#: A frame interval this many times the median counts as a gap.
GAP_FACTOR = 1.5
#: Below this speed (m/s) the vehicle stands still: its camera sees the same scene frame
#: after frame, as a frozen one does, and its commands move nothing, so no monitor judges it.
STANDING_M_S = 0.1
#: A speed field that never reaches this (m/s) in a drive is not read as the vehicle's speed.
MOVING_M_S = 1.0
#: A held command older than this many command periods is stale.
STALE_PERIODS = 3


def median_interval(stamps: Int64Array) -> int:
    """Median positive difference between consecutive stamps (0 when there is none)."""
    steps = np.diff(np.asarray(stamps, dtype=np.int64))
    steps = steps[steps > 0]
    return int(np.median(steps.astype(np.float64))) if steps.size else 0


def default_max_age(command_ns: Int64Array) -> int:
    """The staleness limit: :data:`STALE_PERIODS` median command periods."""
    return STALE_PERIODS * median_interval(command_ns)


def hold_indices(frame_ns: Int64Array, command_ns: Int64Array, max_age_ns: int) -> Int64Array:
    """Zero-order hold: for each frame, the index of the latest command at or before it.

    ``command_ns`` must be sorted. Returns ``(F,)`` indices, -1 where there is no command at
    or before the frame, or the latest one is older than ``max_age_ns``.
    """
    frame_ns = np.asarray(frame_ns, dtype=np.int64)
    command_ns = np.asarray(command_ns, dtype=np.int64)
    index = np.searchsorted(command_ns, frame_ns, side="right").astype(np.int64) - 1
    valid = index >= 0
    age = np.where(valid, frame_ns - command_ns[np.maximum(index, 0)], 0) if command_ns.size else 0
    valid &= np.asarray(age <= max_age_ns)
    return np.where(valid, index, -1).astype(np.int64)


def hold_values(
    frame_ns: Int64Array, command_ns: Int64Array, values: FloatArray, max_age_ns: int
) -> FloatArray:
    """Zero-order-hold command per frame, ``(F,)``, NaN where none is in force."""
    index = hold_indices(frame_ns, command_ns, max_age_ns)
    out = np.full(index.shape, np.nan)
    matched = index >= 0
    out[matched] = np.asarray(values, dtype=np.float64)[index[matched]]
    return out


def interpolate_values(
    frame_ns: Int64Array, command_ns: Int64Array, values: FloatArray, max_age_ns: int
) -> FloatArray:
    """Linear interpolation between the commands either side of each frame, ``(F,)``.

    A frame with a command before it but none after it (the end of the log) keeps the
    held value; NaN where zero-order hold would find none, or where the bracketing
    commands are more than ``max_age_ns`` apart.
    """
    frame_ns = np.asarray(frame_ns, dtype=np.int64)
    command_ns = np.asarray(command_ns, dtype=np.int64)
    values = np.asarray(values, dtype=np.float64)
    held = hold_values(frame_ns, command_ns, values, max_age_ns)
    before = np.searchsorted(command_ns, frame_ns, side="right") - 1
    after = before + 1
    inside = (before >= 0) & (after < command_ns.size)
    out = held.copy()
    if np.any(inside):
        b, a = before[inside], after[inside]
        span = (command_ns[a] - command_ns[b]).astype(np.float64)
        weight = (frame_ns[inside] - command_ns[b]) / np.where(span > 0, span, 1.0)
        blended = values[b] + weight * (values[a] - values[b])
        close = span <= max_age_ns
        out[inside] = np.where(close, blended, np.nan)
    return out


def next_commands(values: FloatArray) -> FloatArray:
    """The command for the transition t -> t+1: the one in force at frame t+1, ``(F,)``.

    The last frame has no successor, so its entry is NaN.
    """
    values = np.asarray(values, dtype=np.float64)
    out = np.full(values.shape, np.nan)
    out[:-1] = values[1:]
    return out


def resample_indices(frame_ns: Int64Array, interval_ns: int) -> Int64Array:
    """Indices of the frames to keep so that they are about ``interval_ns`` apart.

    Lays a grid of target times ``t0 + k * interval_ns`` over the sorted stamps and keeps,
    for each target, the nearest frame within half an interval (none inside a gap). O(F)
    however long the log is. Never
    invents a frame: the result is a strictly increasing subset of ``range(F)``; a log
    slower than the target keeps every frame.
    """
    frame_ns = np.asarray(frame_ns, dtype=np.int64)
    if frame_ns.size < 2 or interval_ns <= 0:
        return np.arange(frame_ns.size, dtype=np.int64)
    offset = frame_ns - frame_ns[0]
    slot = (offset + interval_ns // 2) // interval_ns  # the nearest target of each frame
    distance = np.abs(offset - slot * interval_ns)
    inside = np.flatnonzero(slot * interval_ns <= offset[-1])  # targets within the log
    order = inside[np.lexsort((inside, distance[inside], slot[inside]))]
    first_in_slot = np.ones(order.size, dtype=bool)
    first_in_slot[1:] = slot[order][1:] != slot[order][:-1]
    return np.sort(order[first_in_slot]).astype(np.int64)


def monotonic_mask(stamps: Int64Array) -> npt.NDArray[np.bool_]:
    """``(F,)`` True for stamps later than every stamp before them (drops repeats and returns)."""
    stamps = np.asarray(stamps, dtype=np.int64)
    if stamps.size == 0:
        return np.zeros(0, dtype=bool)
    running = np.maximum.accumulate(stamps)
    mask = np.ones(stamps.size, dtype=bool)
    mask[1:] = stamps[1:] > running[:-1]
    return mask


@dataclass
class Gap:
    """A camera interval longer than :data:`GAP_FACTOR` times the median."""

    start_ns: int
    end_ns: int

    @property
    def seconds(self) -> float:
        return (self.end_ns - self.start_ns) / 1e9


@dataclass
class DataQuality:
    """What alignment found wrong with the streams."""

    camera_messages: int = 0
    frames: int = 0
    median_frame_interval_ns: int = 0
    gaps: list[Gap] = field(default_factory=list)
    duplicate_stamps: int = 0
    backwards_stamps: int = 0
    frames_without_command: int = 0
    command_messages: int = 0
    nonfinite_commands: int = 0
    resampled_away: int = 0
    undecodable_frames: int = 0
    #: Steering messages whose payload could not be decoded (skipped).
    undecodable_commands: int = 0
    #: Frames where the vehicle stood still (:func:`standing_mask`): not judged.
    standing_frames: int = 0

    def as_dict(self) -> dict[str, object]:
        return {
            "camera_messages": self.camera_messages,
            "frames": self.frames,
            "median_frame_interval_ns": self.median_frame_interval_ns,
            "gaps": [
                {"start_ns": g.start_ns, "end_ns": g.end_ns, "seconds": round(g.seconds, 6)}
                for g in self.gaps
            ],
            "duplicate_stamps": self.duplicate_stamps,
            "backwards_stamps": self.backwards_stamps,
            "frames_without_command": self.frames_without_command,
            "command_messages": self.command_messages,
            "nonfinite_commands": self.nonfinite_commands,
            "resampled_away": self.resampled_away,
            "undecodable_frames": self.undecodable_frames,
            "undecodable_commands": self.undecodable_commands,
            "standing_frames": self.standing_frames,
        }


def standing_mask(speed: FloatArray) -> npt.NDArray[np.bool_]:
    """``(F,)`` frames whose speed ``(F,)`` is under :data:`STANDING_M_S` either way (NaN, an
    unknown speed: not standing)."""
    with np.errstate(invalid="ignore"):
        return np.abs(speed) < STANDING_M_S


def is_speed(values: FloatArray | None) -> bool:
    """Whether a drive's speed field ``(C,)`` says how fast the vehicle went: it must reach
    :data:`MOVING_M_S` somewhere, for a command that steers only leaves its speed at 0."""
    if values is None or not np.isfinite(values).any():
        return False
    return bool(np.nanmax(np.abs(values)) >= MOVING_M_S)


def find_gaps(frame_ns: Int64Array) -> list[Gap]:
    """Intervals between consecutive (sorted) frames longer than 1.5x the median interval."""
    frame_ns = np.asarray(frame_ns, dtype=np.int64)
    median = median_interval(frame_ns)
    if median == 0:
        return []
    steps = np.diff(frame_ns)
    where = np.flatnonzero(steps > GAP_FACTOR * median)
    return [Gap(int(frame_ns[i]), int(frame_ns[i + 1])) for i in where]


def count_stamp_faults(stamps: Int64Array) -> tuple[int, int]:
    """(duplicates, backwards): stamps equal to, or earlier than, the latest one before them."""
    stamps = np.asarray(stamps, dtype=np.int64)
    if stamps.size < 2:
        return 0, 0
    running = np.maximum.accumulate(stamps)[:-1]
    later = stamps[1:]
    return int(np.sum(later == running)), int(np.sum(later < running))


def gap_flags(frame_ns: Int64Array, gaps: list[Gap]) -> npt.NDArray[np.bool_]:
    """``(F,)`` True for each frame that directly follows a gap (its history spans the gap)."""
    frame_ns = np.asarray(frame_ns, dtype=np.int64)
    flags = np.zeros(frame_ns.size, dtype=bool)
    ends = np.asarray([g.end_ns for g in gaps], dtype=np.int64)
    if ends.size:
        flags[np.isin(frame_ns, ends)] = True
    return flags
