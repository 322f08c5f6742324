"""How many false alarms a channel's score costs to catch every fault of a kind.

Calibration places a rule's alarm level from nominal driving alone; whether a miss or a false
alarm comes from that placement or from the score itself is a separate question. Keeping the
channel's own rule (its CUSUM reference, or its k-of-n window) and lowering only its alarm
level (the CUSUM's level, the k-of-n threshold) from the highest the faults reach, the first
level at which every fault of the kind is detected gives the false alarms per hour the rule
then raises on the nominal drives. Zero means some level separates the faults from nominal
driving; a rate far above the target means no placement of that rule can meet both.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from anomon_forensics.detection.triggers import TriggerRule

from .metrics import event_outcome

#: Each step lowers the level by this share of it: the search's resolution.
STEP = 0.03
#: The search stops at this share of the highest level the faults reach.
LOWEST_SHARE = 0.01


@dataclass(frozen=True)
class FaultEvent:
    """One fault window on one drive: the channel's rule there, its score ``(F,)`` and the
    frames' stamps."""

    rule: TriggerRule
    score: npt.NDArray[np.float64]
    stamp_ns: npt.NDArray[np.int64]
    start_ns: int
    end_ns: int


def with_threshold(rule: TriggerRule, value: float) -> TriggerRule:
    """The same rule alarming at ``value``: the CUSUM's level, or the k-of-n threshold."""
    return replace(rule, level=value) if rule.rule == "cusum" else replace(rule, reference=value)


def _highest_reached(events: Sequence[FaultEvent], grace_ns: int) -> float:
    """The lowest, over the events, of the statistic's highest value inside each window:
    no level above it detects them all."""
    peaks = []
    for event in events:
        # Uncapped: a CUSUM's cap follows its level; the k-of-n statistic ignores its threshold.
        free = with_threshold(event.rule, math.inf)
        inside = (event.stamp_ns >= event.start_ns) & (event.stamp_ns <= event.end_ns + grace_ns)
        statistic = free.statistic(event.score)[inside]
        peaks.append(float(statistic.max()) if statistic.size else 0.0)
    return min(peaks)


def detects_all(value: float, events: Sequence[FaultEvent], grace_ns: int) -> bool:
    """Whether every event's rule, alarming at ``value``, detects it."""
    for e in events:
        fired = with_threshold(e.rule, value).fires(e.score)
        if not event_outcome(fired, e.stamp_ns, e.start_ns, e.end_ns, grace_ns).detected:
            return False
    return True


def full_recall_threshold(events: Sequence[FaultEvent], grace_ns: int) -> float | None:
    """The highest alarm level (within :data:`STEP`) at which every event is detected; None
    where none down to :data:`LOWEST_SHARE` of the highest the events reach is."""
    if not events:
        return None
    top = _highest_reached(events, grace_ns)
    if not top > 0:
        return None
    value = top
    while value >= top * LOWEST_SHARE:
        if detects_all(value, events, grace_ns):
            return value
        value *= 1.0 - STEP
    return None


def false_alarms_at_full_recall(
    events: Sequence[FaultEvent],
    nominal: Sequence[tuple[TriggerRule, npt.NDArray[np.float64]]],
    hours: float,
    grace_ns: int,
) -> float:
    """False alarms per hour on the ``nominal`` drives (each its rule and score ``(F,)``;
    ``hours`` of driving) at :func:`full_recall_threshold`; NaN where no level detects every
    event."""
    value = full_recall_threshold(events, grace_ns)
    if value is None or not hours > 0:
        return float("nan")
    alarms = sum(len(with_threshold(rule, value).alarm_spans(s)) for rule, s in nominal)
    return alarms / hours
