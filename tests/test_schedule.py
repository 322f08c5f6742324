from __future__ import annotations

import itertools
import math

import pytest

from anomon_forensics.train.schedule import scheduled_rate


def test_a_constant_rate_stays_and_a_cosine_falls_to_zero_by_the_last_step() -> None:
    assert [scheduled_rate("constant", 1e-3, s, 10) for s in (0, 5, 10)] == [1e-3] * 3
    rates = [scheduled_rate("cosine", 1e-3, s, 10) for s in range(11)]
    assert rates[0] == pytest.approx(1e-3)
    assert rates[5] == pytest.approx(5e-4)
    assert rates[10] == pytest.approx(0.0, abs=1e-18)
    assert all(a > b for a, b in itertools.pairwise(rates))
    assert rates[2] == pytest.approx(1e-3 * 0.5 * (1 + math.cos(math.pi * 0.2)))
    assert scheduled_rate("cosine", 1e-3, 12, 10) == pytest.approx(0.0, abs=1e-18)


def test_an_unknown_schedule_is_refused() -> None:
    with pytest.raises(ValueError, match="cosine"):
        scheduled_rate("linear", 1e-3, 0, 10)
