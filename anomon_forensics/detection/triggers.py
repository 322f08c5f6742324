"""Trigger rules: when a channel's per-frame score becomes an alarm.

``cusum`` (default): a one-sided CUSUM (Page 1954) on the score normalised by its reference
level ``r``: ``S_t = max(0, S_{t-1} + g (x_t / r - 1))``, alarm while ``S_t >= h``. A frame at
the reference adds nothing, one below it takes evidence away, one far above it alarms at once
(``x >= r (1 + h / g)``), and a small persistent excess alarms after ``h / (g (x / r - 1))``
frames. ``g`` is the ratio of the analysed to the calibrated frame interval, so the evidence
grows at the same rate per second at any frame rate.

The statistic is held under the alarm level plus :data:`HOLD_S` seconds of evidence (and under
:data:`CAP` times the level), so that an alarm ends within about that long after its fault
does, however large the fault was and however high the level: held at twice a level of 526,
the van's CFAM stayed in alarm for 13 s after a deviation of 0.7 s, and the incident pointed
at 15 s of road.

``k-of-n`` (the paper's Fig. 4): alarm while at least ``k`` of the last ``n`` frames exceed the
threshold ``r``.

Unscored frames (NaN) add no evidence: they count as a score of zero.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import partial
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
RULES = ("cusum", "k-of-n")
#: The CUSUM statistic is held under this many alarm levels...
CAP = 2.0
#: ...and under the level plus this many seconds' worth of evidence (one per calibrated
#: frame interval: what the statistic loses in that time with no evidence).
HOLD_S = 0.5


def cusum(
    score: FloatArray, reference: float, gain: float = 1.0, cap: float = math.inf
) -> FloatArray:
    """``(F,)`` the one-sided CUSUM statistic of ``score (F,)``, held under ``cap``.

    Without a cap, by Lindley's recursion in closed form: with ``C`` the running sum of the
    increments, ``S_t = C_t - min(0, min C_{..t})``; where that reaches the cap, frame by frame
    from there."""
    increments = gain * (np.nan_to_num(score, nan=0.0) / max(reference, 1e-12) - 1.0)
    total = np.cumsum(increments)
    free = total - np.minimum(np.minimum.accumulate(total), 0.0)
    over = np.flatnonzero(free > cap)
    if over.size == 0:
        return free
    out = free.copy()
    level = cap
    out[over[0]] = cap
    for index in range(over[0] + 1, out.size):
        level = min(cap, max(0.0, level + increments[index]))
        out[index] = level
    return out


def cusum_naive(
    score: FloatArray, reference: float, gain: float = 1.0, cap: float = math.inf
) -> FloatArray:
    """Reference path of :func:`cusum`: the recursion frame by frame."""
    out = np.zeros(score.size)
    level = 0.0
    for index, value in enumerate(np.nan_to_num(score, nan=0.0)):
        level = min(cap, max(0.0, level + gain * (value / max(reference, 1e-12) - 1.0)))
        out[index] = level
    return out


def kth_largest(score: FloatArray, k: int, n: int) -> FloatArray:
    """``(F,)`` the k-th largest score of the last ``n`` frames (fewer at the start, where
    the missing frames count as zero): at least ``k`` of them exceed ``x`` exactly when this
    does."""
    values = np.concatenate([np.zeros(n - 1), np.nan_to_num(score, nan=0.0)])
    windows = np.lib.stride_tricks.sliding_window_view(values, n)  # (F, n)
    return np.partition(windows, n - k, axis=1)[:, n - k]


def k_of_n(anomalous: BoolArray, k: int, n: int) -> BoolArray:
    """``(F,)`` True where at least ``k`` of the last ``n`` frames (this one included) are
    anomalous."""
    counts = np.convolve(anomalous.astype(np.int64), np.ones(n, dtype=np.int64))[: anomalous.size]
    return counts >= k


@dataclass(frozen=True)
class TriggerRule:
    """A calibrated rule over one channel's score.

    ``reference``: the CUSUM's reference level, or the k-of-n frame threshold; a frame over
    it is an anomalous frame. ``level``: the CUSUM's alarm level ``h`` (unused by k-of-n).
    ``interval_ns``: the frame interval it was calibrated at; ``gain``: see the module."""

    rule: str
    reference: float
    level: float = 0.0
    k: int = 1
    n: int = 1
    interval_ns: int | None = None
    gain: float = 1.0

    def anomalous(self, score: FloatArray) -> BoolArray:
        return np.nan_to_num(score, nan=0.0) > self.reference

    def statistic(self, score: FloatArray) -> FloatArray:
        """``(F,)`` the evidence the rule compares with its level: CUSUM's ``S``, or the
        k-th largest score of the window."""
        if self.rule == "cusum":
            return cusum(score, self.reference, self.gain, self.cap)
        return kth_largest(score, self.k, self.n)

    @property
    def cap(self) -> float:
        """What the CUSUM statistic is held under: :data:`CAP` levels, or the level plus
        :data:`HOLD_S` seconds of frames at the calibrated interval if that is lower (with no
        evidence, the statistic falls one per calibrated frame's worth of time)."""
        if not self.interval_ns:
            return CAP * self.level
        return min(CAP * self.level, self.level + HOLD_S * 1e9 / self.interval_ns)

    def fires(self, score: FloatArray) -> BoolArray:
        """``(F,)`` True while the alarm is raised."""
        if self.rule == "cusum":
            return self.statistic(score) >= self.level
        return k_of_n(self.anomalous(score), self.k, self.n)

    def onset(self, score: FloatArray, alarm: int) -> int:
        """The first frame of the evidence behind the alarm raised at frame ``alarm``: the
        start of the CUSUM's excursion, or the window's first anomalous frame."""
        if self.rule == "cusum":
            statistic = self.statistic(score[: alarm + 1])
            resting = np.flatnonzero(statistic[:alarm] <= 0)
            return int(resting[-1]) + 1 if resting.size else 0
        first = max(0, alarm - self.n + 1)
        return first + int(np.argmax(self.anomalous(score[first : alarm + 1])))

    def alarm_spans(self, score: FloatArray) -> list[tuple[int, int]]:
        """The alarms it raises on ``score (F,)``, each from the start of its evidence to its
        last fired frame (:func:`alarm_runs`)."""
        return alarm_runs(self.fires(score), partial(self.onset, score))

    def steady_score(self, frames: float) -> float:
        """The smallest score that, held steady, raises the alarm within ``frames`` frames
        (at least one): the weakest persistent fault the rule sees that soon. A score just
        over the reference for k-of-n, if its ``k`` frames fit (inf where they do not)."""
        frames = max(frames, 1.0)
        if self.rule == "cusum":
            return self.reference * (1.0 + self.level / (self.gain * frames))
        return self.reference if self.k <= frames else math.inf

    def steady_text(self, interval_ns: int, seconds: Sequence[float] = (1.0, 2.0)) -> str:
        """:meth:`steady_score` within each of ``seconds`` on frames ``interval_ns`` apart,
        in words: "alarms on a steady score of 0.36 within 1 s, of 0.24 within 2 s"."""
        parts = [
            f"of {self.steady_score(s * 1e9 / interval_ns):.3g} within {s:g} s" for s in seconds
        ]
        return "alarms on a steady score " + ", ".join(parts)

    def at_interval(self, analysed_ns: int | None) -> TriggerRule:
        """The same rule for frames ``analysed_ns`` apart: the same span of time."""
        calibrated = self.interval_ns
        if not calibrated or not analysed_ns or calibrated == analysed_ns:
            return self
        if self.rule == "cusum":
            return replace(self, gain=analysed_ns / calibrated)
        ratio = calibrated / analysed_ns
        n = max(1, math.floor(self.n * ratio + 0.5))
        return replace(self, k=min(n, max(1, math.ceil(self.k * n / self.n))), n=n)

    def describe(self) -> str:
        if self.rule == "cusum":
            return f"CUSUM over {self.reference:.4g}, alarm at {self.level:.3g}"
        return f"{self.k} of {self.n} frames over {self.reference:.4g}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "rule": self.rule,
            "reference": self.reference,
            "level": self.level,
            "k": self.k,
            "n": self.n,
            "interval_ns": self.interval_ns,
        }

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TriggerRule:
        rule = str(values["rule"])
        if rule not in RULES:
            raise ValueError(f"unknown trigger rule {rule!r}")
        interval = values.get("interval_ns")
        reference, level = float(values["reference"]), float(values.get("level", 0.0))
        if not (math.isfinite(reference) and math.isfinite(level)):
            raise ValueError(f"trigger levels {reference}, {level} are not finite numbers")
        return cls(
            rule=rule,
            reference=reference,
            level=level,
            k=int(values.get("k", 1)),
            n=int(values.get("n", 1)),
            interval_ns=None if interval is None else int(interval),
        )


def alarm_runs(fired: BoolArray, onset: Callable[[int], int]) -> list[tuple[int, int]]:
    """One channel's alarms as ``(first, last)`` frame indices: each maximal run of ``fired
    (F,)`` reaching back to where the evidence behind it began (``onset`` of the run's first
    frame), runs that then overlap or touch merged. A trigger that drops for a few frames
    within one build-up of evidence is one alarm, as it is one incident in the report."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], fired.astype(np.int8), [0]])))
    runs: list[tuple[int, int]] = []
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        first = min(onset(int(start)), int(start))
        if runs and first <= runs[-1][1] + 1:
            runs[-1] = (runs[-1][0], int(stop) - 1)
        else:
            runs.append((first, int(stop) - 1))
    return runs
