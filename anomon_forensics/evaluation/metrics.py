"""Detection metrics: frame-level ROC, event recall and latency, false alarms."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def roc_auc(positive: FloatArray, negative: FloatArray) -> float:
    """Area under the ROC curve of scores ``positive`` against ``negative`` (higher means
    anomalous): the probability that a random positive outscores a random negative, ties
    counted half (the Mann-Whitney statistic). NaN when either side is empty."""
    if positive.size == 0 or negative.size == 0:
        return float("nan")
    scores = np.concatenate([positive, negative])
    order = np.argsort(scores, kind="mergesort")
    ranks = np.empty(scores.size)
    sorted_scores = scores[order]
    # Average rank within each run of tied scores.
    starts = np.flatnonzero(np.concatenate([[True], sorted_scores[1:] != sorted_scores[:-1]]))
    ends = np.concatenate([starts[1:], [scores.size]])
    for start, end in zip(starts, ends, strict=True):
        ranks[order[start:end]] = (start + end + 1) / 2.0
    rank_sum = ranks[: positive.size].sum()
    return float(
        (rank_sum - positive.size * (positive.size + 1) / 2) / (positive.size * negative.size)
    )


def hit_rate(positive: FloatArray, negative: FloatArray, false_positive_rate: float) -> float:
    """Share of ``positive`` above the ``1 - false_positive_rate`` quantile of ``negative``."""
    if positive.size == 0 or negative.size == 0:
        return float("nan")
    threshold = np.quantile(negative, 1.0 - false_positive_rate)
    return float(np.mean(positive > threshold))


def roc_curve(positive: FloatArray, negative: FloatArray) -> tuple[FloatArray, FloatArray]:
    """False- and true-positive rates ``(K,)`` over every threshold, from (0, 0) to (1, 1)."""
    thresholds = np.unique(np.concatenate([positive, negative]))[::-1]
    pos, neg = np.sort(positive), np.sort(negative)
    tpr = 1.0 - np.searchsorted(pos, thresholds, side="left") / max(pos.size, 1)
    fpr = 1.0 - np.searchsorted(neg, thresholds, side="left") / max(neg.size, 1)
    return np.concatenate([[0.0], fpr, [1.0]]), np.concatenate([[0.0], tpr, [1.0]])


@dataclass(frozen=True)
class EventOutcome:
    detected: bool
    #: Seconds from fault onset to the first triggered frame (NaN when missed).
    latency_s: float


def event_outcome(
    trigger: BoolArray, stamp_ns: npt.NDArray[np.int64], start_ns: int, end_ns: int, grace_ns: int
) -> EventOutcome:
    """Whether an alarm went off inside ``[start_ns, end_ns + grace_ns]``, and how soon.

    An alarm is a rising edge of the trigger: one already raised before the fault began is
    not a detection of it."""
    onsets = np.diff(np.concatenate([[False], trigger]).astype(np.int8)) == 1
    inside = onsets & (stamp_ns >= start_ns) & (stamp_ns <= end_ns + grace_ns)
    if not inside.any():
        return EventOutcome(False, float("nan"))
    first = int(np.argmax(inside))
    return EventOutcome(True, (int(stamp_ns[first]) - start_ns) / 1e9)


def alarm_onsets(trigger: BoolArray) -> int:
    """How many separate alarms: rising edges of the trigger."""
    fired = trigger.astype(np.int8)
    return int(np.count_nonzero(np.diff(np.concatenate([[0], fired])) == 1))
