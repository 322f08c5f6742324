"""Deviations -> thresholds -> windowed trigger -> incidents (DESIGN.md section 9)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

BoolArray = npt.NDArray[np.bool_]


def stored_trigger(record: Mapping[str, Any]) -> tuple[float, int, int]:
    """A model file's calibrated threshold and its k-of-n window: ``(threshold, k, n)``."""
    window = record["window"]
    return float(record["threshold"]), int(window["k"]), int(window["n"])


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
    deviation: npt.NDArray[np.float64], false_alarm_rate: float = 0.01, n: int = 10
) -> Calibration:
    """Threshold at the target frame false-alarm rate, then the smallest k of n for which
    the held-back frames never trigger. Where even n of n triggers (anomalous frames come in
    long runs), the threshold is raised until n of n stays quiet."""
    threshold = calibrate_threshold(deviation, false_alarm_rate)
    anomalous = np.nan_to_num(deviation, nan=0.0) > threshold
    k = calibrate_window(anomalous, n)
    if trigger(anomalous, n, n).any():
        threshold = quiet_threshold(deviation, n)
        anomalous = np.nan_to_num(deviation, nan=0.0) > threshold
    return Calibration(
        threshold, k, n, false_alarm_rate, int(deviation.size), float(anomalous.mean())
    )
