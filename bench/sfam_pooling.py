"""SFAM's curves pooled over the last frames about the recorded command: measured, not adopted.

    python bench/sfam_pooling.py [--vehicles shipped van]

One frame's curve locates the command that best explains it only roughly, and
``|recorded - best|`` turns that scatter into a positive deviation on every nominal frame. An
actuator fault moves the best command the same way for many frames in a row (a bias by a
constant, low friction towards straight, a stuck wheel towards where it stuck). Re-expressing
each curve as a function of the offset from its frame's recorded command and averaging the
last ``window`` frames' curves would keep that common offset and average the scatter away
before the magnitude is taken (coherent integration, where CUSUM on per-frame deviations
integrates after it).

This bench prints, per vehicle of ``bench/calibration_replay.py`` (whose cache of SFAM scored
alone it reads: run ``calibration_replay.py --monitors sfam`` first), the frame AUROC and the
hits at 1 % false positives of each actuator fault's frames against the unseen nominal frames,
with the deviation of each frame alone and pooled over 0.25 to 2 s. The event-level figures
(calibrated, triggered as ``evaluate`` does) come from
``calibration_replay.py --monitors sfam --sfam-pooling-s 0 0.25 0.5 1``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from anomon_forensics.evaluation.metrics import hit_rate, roc_auc
from anomon_forensics.scoring.energy import curve_minimum

#: The share of the window's scored frames that must cover an offset for it to count.
MIN_COVERAGE = 0.5


def offset_grid(grid: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """``(2N - 1,)`` offsets from the recorded command, in ``grid``'s step, spanning every
    offset a command inside ``grid: (N,)`` can have."""
    step = float(grid[1] - grid[0])
    return step * np.arange(-(grid.size - 1), grid.size, dtype=np.float64)


def offset_curves(
    curves: npt.NDArray[np.floating],
    grid: npt.NDArray[np.float64],
    recorded: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """``curves: (F, N)`` over an equally spaced ``grid: (N,)`` -> ``(F, 2N - 1)``: each curve
    at ``recorded + offset`` (linear between candidates), less its own minimum so that frames
    of different curve levels weigh alike; NaN where that command lies outside the grid or the
    frame was not scored."""
    values = np.asarray(curves, dtype=np.float64)
    frames, size = values.shape
    step = float(grid[1] - grid[0])
    position = (recorded[:, None] + offset_grid(grid)[None, :] - grid[0]) / step
    # Commands on the grid's ends stay inside despite rounding.
    inside = (position > -1e-9) & (position < size - 1 + 1e-9) & np.isfinite(position)
    position = np.where(inside, np.clip(position, 0, size - 1), 0.0)
    low = np.minimum(np.floor(position).astype(np.int64), size - 2)
    frac = position - low
    rows = np.arange(frames)[:, None]
    shifted = values[rows, low] * (1 - frac) + values[rows, low + 1] * frac
    shifted = np.where(inside, shifted, np.nan)
    floor = np.nanmin(np.where(np.isfinite(shifted), shifted, np.inf), axis=1, keepdims=True)
    return np.where(np.isfinite(floor), shifted - floor, np.nan)


def pooled_offsets(
    curves: npt.NDArray[np.floating],
    grid: npt.NDArray[np.float64],
    recorded: npt.NDArray[np.float64],
    window: int,
) -> npt.NDArray[np.float64]:
    """``(F,)``: per frame, the offset from the recorded command at which the mean of the
    offset curves of the last ``window`` frames (this one included) is lowest; NaN where this
    frame was not scored. An offset counts where at least half of the window's scored frames
    reach it."""
    if window < 1:
        raise ValueError("a pooling window holds at least one frame")
    shifted = offset_curves(curves, grid, recorded)
    present = np.isfinite(shifted)
    scored = np.asarray(present.any(axis=1))
    sums = _trailing_sum(np.where(present, shifted, 0.0), window)
    counts = _trailing_sum(present.astype(np.float64), window)
    frames_scored = _trailing_sum(scored.astype(np.float64), window)[:, None]
    covered = (counts >= MIN_COVERAGE * frames_scored) & (counts > 0)
    pooled = np.where(covered, sums / np.maximum(counts, 1), np.inf)
    best = curve_minimum(pooled, offset_grid(grid))
    return np.where(scored & np.isfinite(pooled).any(axis=1), best, np.nan)


def pooled_deviation(
    curves: npt.NDArray[np.floating],
    grid: npt.NDArray[np.float64],
    recorded: npt.NDArray[np.float64],
    window: int,
) -> npt.NDArray[np.float64]:
    """``(F,)`` ``|pooled offset|``: how far the last ``window`` frames together put the best
    command from the recorded ones (``window`` 1: ``|recorded - best|`` of each frame alone,
    up to the interpolation of its curve at the recorded command)."""
    return np.abs(pooled_offsets(curves, grid, recorded, window))


def _trailing_sum(values: npt.NDArray[np.float64], window: int) -> npt.NDArray[np.float64]:
    """Sum over axis 0 of the last ``window`` rows, this one included (fewer at the start)."""
    total = np.cumsum(values, axis=0)
    out = total.copy()
    out[window:] -= total[:-window]
    return out


ACTUATOR_FAULTS = ("actuator-stuck", "actuator-bias", "low-friction")
POOLING_S = (0.0, 0.25, 0.5, 1.0, 2.0)
LAGS_S = (0.2, 0.5, 1.0, 2.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", nargs="+", default=["shipped", "van"])
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import calibration_replay

    for vehicle in args.vehicles:
        sets = calibration_replay.vehicle_sets(vehicle, 16.0, ("sfam",))
        if sets is None:
            print(f"{vehicle}: no trained SFAM; skipped")
            continue
        folder = calibration_replay.evaluation_cache(vehicle, sets[0]) / "sfam"
        drives = [calibration_replay.load_cached(p) for p in sorted(folder.glob("*.npz"))]
        if not drives:
            print(f"{vehicle}: no SFAM scores in {folder}; run calibration_replay.py first")
            continue
        print(f"{vehicle}: frame AUROC / hits at 1 % FPR of SFAM's deviation")
        for seconds in POOLING_S:
            pooled = [calibration_replay.pooled(d, seconds) for d in drives]
            cells = _separation(drives, [d.deviation for d in pooled])
            print(f"  pooled over {seconds:4g} s: {cells}", flush=True)
        for name, reading in READINGS.items():
            cells = _separation(drives, [reading(d) for d in drives])
            print(f"  {name}: {cells}", flush=True)
        print("  autocorrelation of the nominal frames' signed offset (best - recorded):")
        print("  " + ", ".join(_autocorrelation(drives, lag) for lag in LAGS_S), flush=True)


def _separation(drives: list[Any], scores: list[npt.NDArray[np.float64]]) -> str:
    """Frame AUROC and hits at 1 % FPR of each actuator fault's frames against every nominal
    frame, ``scores`` one ``(F,)`` per drive."""
    negative = np.concatenate(
        [s[np.isfinite(s)] for d, s in zip(drives, scores, strict=True) if not d.faults]
    )
    cells = []
    for kind in ACTUATOR_FAULTS:
        inside = [
            s[(d.stamp_ns >= int(f["start_ns"])) & (d.stamp_ns <= int(f["end_ns"]))]
            for d, s in zip(drives, scores, strict=True)
            for f in d.faults
            if f.get("kind") == kind
        ]
        positive = np.concatenate(inside)
        positive = positive[np.isfinite(positive)]
        auroc, hits = roc_auc(positive, negative), hit_rate(positive, negative, 0.01)
        cells.append(f"{kind} {auroc:.3f} / {hits:.2f}")
    return "   ".join(cells)


def recorded_excess(drive: Any, over_range: bool = False) -> npt.NDArray[np.float64]:
    """``(F,)`` the curve at the recorded command less its minimum (optionally over the
    curve's range): how much worse the recorded command explains the frame than the best."""
    shifted = offset_curves(drive.curves, drive.grid, drive.recorded)  # less its minimum
    zero = drive.grid.size - 1  # the column of offset 0
    excess = shifted[:, zero]
    if over_range:
        values = np.asarray(drive.curves, dtype=np.float64)
        finite = np.isfinite(values)
        top = np.where(finite, values, -np.inf).max(axis=1)
        bottom = np.where(finite, values, np.inf).min(axis=1)
        excess = excess / np.maximum(top - bottom, 1e-9)
    return np.where(np.isfinite(drive.deviation), excess, np.nan)


READINGS = {
    "the recorded command's DSSIM over the best": recorded_excess,
    "the same over the curve's range": lambda drive: recorded_excess(drive, over_range=True),
}


def _autocorrelation(drives: list[Any], lag_s: float) -> str:
    """Mean over the nominal drives of the correlation of each frame's own offset with the
    one ``lag_s`` later: how much of the nominal scatter persists over a pooling window."""
    values = []
    for drive in drives:
        if drive.faults:
            continue
        offsets = pooled_offsets(drive.curves, drive.grid, drive.recorded, 1)
        lag = max(1, round(lag_s * 1e9 / drive.interval_ns))
        now, later = offsets[:-lag], offsets[lag:]
        both = np.isfinite(now) & np.isfinite(later)
        values.append(np.corrcoef(now[both], later[both])[0, 1])
    return f"{lag_s:g} s: {np.mean(values):.2f}"


if __name__ == "__main__":
    main()
