"""The false alarms a channel's own rule costs at the highest level catching every fault."""

from __future__ import annotations

import numpy as np
import pytest

from anomon_forensics.detection.triggers import TriggerRule
from anomon_forensics.evaluation.frontier import (
    STEP,
    FaultEvent,
    detects_all,
    false_alarms_at_full_recall,
    full_recall_threshold,
    with_threshold,
)

INTERVAL_NS = 100_000_000  # 10 Hz
STAMPS = np.arange(100, dtype=np.int64) * INTERVAL_NS
GRACE_NS = 500_000_000


def fault(rule: TriggerRule, height: float, frames: int = 10) -> FaultEvent:
    """A drive with a fault from 5 s: ``frames`` frames at ``height``, zero elsewhere."""
    score = np.zeros(100)
    score[50 : 50 + frames] = height
    return FaultEvent(rule, score, STAMPS, 50 * INTERVAL_NS, (50 + frames) * INTERVAL_NS)


def nominal(*spikes: float) -> np.ndarray:
    score = np.zeros(100)
    for index, height in enumerate(spikes):
        score[10 + 20 * index] = height
    return score


@pytest.mark.parametrize(
    "rule", [TriggerRule("cusum", 1.0, 2.0), TriggerRule("k-of-n", 1.5, 0.0, 3, 5)]
)
def test_the_level_found_is_the_highest_that_catches_every_fault(rule: TriggerRule) -> None:
    events = [fault(rule, 3.0), fault(rule, 2.0, frames=4)]
    value = full_recall_threshold(events, GRACE_NS)
    assert value is not None
    assert detects_all(value, events, GRACE_NS)
    assert not detects_all(value / (1 - STEP), events, GRACE_NS)  # one step higher misses one


def test_a_separable_score_costs_no_false_alarm() -> None:
    rule = TriggerRule("cusum", 1.0, 2.0)
    # The smaller fault's CUSUM climbs by 1 a frame to 10; nominal spikes reach 1 and 3.
    events = [fault(rule, 3.0), fault(rule, 2.0)]
    drives = [(rule, nominal(2.0, 4.0)), (rule, nominal(1.5))]
    assert full_recall_threshold(events, GRACE_NS) == pytest.approx(10.0)
    assert false_alarms_at_full_recall(events, drives, 0.5, GRACE_NS) == 0.0


def test_a_fault_smaller_than_nominal_spikes_costs_them_all() -> None:
    rule = TriggerRule("cusum", 1.0, 2.0)
    events = [fault(rule, 1.5, frames=4)]  # its CUSUM reaches 4 x 0.5 = 2
    drives = [(rule, nominal(4.0, 5.0)), (rule, nominal(2.0, 3.5, 9.0))]  # peaks 3, 4, 1, 2.5, 8
    value = full_recall_threshold(events, GRACE_NS)
    assert value == pytest.approx(2.0)
    # Over 2: the spikes of 4, 5, 3.5 and 9 (peaks 3, 4, 2.5, 8), not the one of 2 (peak 1).
    assert false_alarms_at_full_recall(events, drives, 0.25, GRACE_NS) == pytest.approx(16.0)
    # The same count as the rule at that level raises on each drive by itself.
    at = with_threshold(rule, value)
    assert sum(len(at.alarm_spans(s)) for _, s in drives) == 4


def test_no_level_catches_a_fault_that_never_raises_the_score() -> None:
    rule = TriggerRule("cusum", 1.0, 2.0)
    events = [fault(rule, 3.0), fault(rule, 0.5)]
    assert full_recall_threshold(events, GRACE_NS) is None
    drives = [(rule, nominal(4.0))]
    assert np.isnan(false_alarms_at_full_recall(events, drives, 0.5, GRACE_NS))
    assert full_recall_threshold([], GRACE_NS) is None


def test_the_k_of_n_threshold_is_what_is_lowered() -> None:
    rule = TriggerRule("k-of-n", 9.0, 0.0, 3, 5)
    events = [fault(rule, 2.0, frames=3)]
    value = full_recall_threshold(events, GRACE_NS)
    assert value == pytest.approx(2.0 * (1 - STEP))  # just under the fault's frames
    assert with_threshold(rule, value).reference == value
    assert with_threshold(rule, value).k == 3
