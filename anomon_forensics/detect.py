"""Deviations -> thresholds -> windowed trigger -> incidents (DESIGN.md section 9)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

BoolArray = npt.NDArray[np.bool_]


def resolution_floor(record: Mapping[str, Any]) -> float:
    """One step of a monitor's candidate grid: a curve's minimum is not resolved more finely
    than that, so no threshold is set under it."""
    steering = record["steering"]
    return (float(steering["high"]) - float(steering["low"])) / (int(steering["grid_size"]) - 1)


def stored_trigger(record: Mapping[str, Any]) -> tuple[float, int, int]:
    """A model file's calibrated threshold and its k-of-n window: ``(threshold, k, n)``."""
    window = record["window"]
    return float(record["threshold"]), int(window["k"]), int(window["n"])


def window_interval_ns(record: Mapping[str, Any]) -> int | None:
    """The frame interval the stored k-of-n window was calibrated at (None: not recorded)."""
    interval = record["window"].get("interval_ns")
    return None if interval is None else int(interval)


def window_at(
    k: int, n: int, calibrated_ns: int | None, analysed_ns: int | None
) -> tuple[int, int]:
    """A k-of-n window calibrated at one frame interval, for frames ``analysed_ns`` apart:
    the same span of time and the same share of it."""
    if not calibrated_ns or not analysed_ns or calibrated_ns == analysed_ns:
        return k, n
    ratio = calibrated_ns / analysed_ns
    scaled_n = max(1, math.floor(n * ratio + 0.5))
    return min(scaled_n, max(1, math.ceil(k * scaled_n / n))), scaled_n


def calibrate_threshold(deviation: npt.NDArray[np.float64], false_alarm_rate: float) -> float:
    """The deviation exceeded by at most ``false_alarm_rate`` of held-back nominal frames."""
    finite = deviation[np.isfinite(deviation)]
    if finite.size == 0:
        raise ValueError("no held-back frame to calibrate the threshold on")
    return float(np.quantile(finite, 1.0 - false_alarm_rate, method="higher"))


def trigger(anomalous: BoolArray, k: int, n: int) -> BoolArray:
    """``(F,)`` True where at least ``k`` of the last ``n`` frames (this one included) are
    anomalous (paper Fig. 4)."""
    counts = np.convolve(anomalous.astype(np.int64), np.ones(n, dtype=np.int64))[: anomalous.size]
    return counts >= k


def calibrate_window(anomalous: BoolArray, n: int, min_k: int = 2) -> int:
    """The smallest ``k >= min_k`` for which the held-back nominal frames never trigger."""
    for k in range(min_k, n + 1):
        if not trigger(anomalous, k, n).any():
            return k
    return n


@dataclass(frozen=True)
class Calibration:
    threshold: float
    k: int
    n: int
    false_alarm_rate: float
    frames: int
    anomalous_fraction: float

    def as_dict(self) -> dict[str, float | int]:
        return {
            "threshold": self.threshold,
            "k": self.k,
            "n": self.n,
            "false_alarm_rate": self.false_alarm_rate,
            "calibration_frames": self.frames,
            "anomalous_fraction": self.anomalous_fraction,
        }


def quiet_threshold(deviation: npt.NDArray[np.float64], n: int) -> float:
    """The lowest threshold at which no ``n`` consecutive frames are all over it: the
    largest, over every run of ``n`` frames, of the run's smallest deviation."""
    values = np.nan_to_num(deviation, nan=0.0)
    if values.size < n:
        return float(values.max(initial=0.0))
    runs = np.lib.stride_tricks.sliding_window_view(values, n)
    return float(runs.min(axis=1).max())


def calibrate(
    deviation: npt.NDArray[np.float64] | Sequence[npt.NDArray[np.float64]],
    false_alarm_rate: float = 0.01,
    n: int = 10,
    floor: float = 0.0,
) -> Calibration:
    """Threshold at the target frame false-alarm rate (never under ``floor``), then the
    smallest k of n for which the nominal frames never trigger. Where even n of n triggers
    (anomalous frames come in long runs), the threshold is raised until n of n stays quiet.

    ``deviation`` is one ``(F,)`` array or one per drive: a window never spans two drives."""
    drives = [deviation] if isinstance(deviation, np.ndarray) else list(deviation)
    threshold = max(calibrate_threshold(np.concatenate(drives), false_alarm_rate), floor)
    anomalous = [np.nan_to_num(d, nan=0.0) > threshold for d in drives]
    k = max(calibrate_window(a, n) for a in anomalous)
    if any(trigger(a, n, n).any() for a in anomalous):
        threshold = max(quiet_threshold(d, n) for d in drives)
        anomalous = [np.nan_to_num(d, nan=0.0) > threshold for d in drives]
    frames = sum(int(d.size) for d in drives)
    share = float(sum(int(a.sum()) for a in anomalous) / max(frames, 1))
    return Calibration(threshold, k, n, false_alarm_rate, frames, share)
