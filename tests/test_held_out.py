"""The tail's false-alarm rate updated by the alarms of drives it was not fitted on."""

from __future__ import annotations

import math

import numpy as np
import pytest

from anomon_forensics.detection.held_out import (
    LEAST_SPREAD,
    log_spreads,
    updated_rate,
)

Z90 = 1.6448536269514722


def naive_posterior_quantiles(
    rate: float,
    spreads: tuple[float, float],
    alarms: int,
    hours: float,
    quantiles: list[float],
) -> list[float]:
    """The same posterior on a fine grid of the rate itself (not its log), with the
    belief's density written out: prior(lambda) * lambda^n * exp(-lambda * T), the prior a
    log-normal of one spread below the median and of the other above, each holding half."""
    rates = np.linspace(1e-6, 200.0, 2_000_001)
    sigma = np.where(rates < rate, spreads[0], spreads[1])
    prior = np.exp(-0.5 * ((np.log(rates) - math.log(rate)) / sigma) ** 2) / (sigma * rates)
    density = prior * rates**alarms * np.exp(-rates * hours)
    cumulative = np.cumsum(density)
    cumulative /= cumulative[-1]
    return [float(rates[np.searchsorted(cumulative, q)]) for q in quantiles]


@pytest.mark.parametrize(
    ("rate", "low", "high", "alarms", "hours"),
    [
        (0.25, 0.03, 2.0, 1, 8 / 60),
        (0.25, 0.03, 2.0, 0, 8 / 60),
        (1.0, 0.2, 6.0, 3, 0.5),
        (0.25, 0.00023, 5.2, 1, 8 / 60),  # a lopsided bootstrap interval
        (0.5, 0.0, 3.0, 2, 0.2),  # an interval from zero
    ],
)
def test_the_update_equals_the_posterior_computed_on_the_rate_itself(
    rate: float, low: float, high: float, alarms: int, hours: float
) -> None:
    belief = updated_rate(rate, low, high, alarms, hours)
    median, lowest, highest = naive_posterior_quantiles(
        rate, log_spreads(rate, low, high), alarms, hours, [0.5, 0.05, 0.95]
    )
    assert belief.per_hour == pytest.approx(median, rel=0.02)
    assert belief.low == pytest.approx(lowest, rel=0.02)
    assert belief.high == pytest.approx(highest, rel=0.02)


def test_each_side_of_the_interval_gives_its_own_spread() -> None:
    low, high = 0.5 * math.exp(-Z90 * 2.0), 0.5 * math.exp(Z90 * 0.9)
    assert log_spreads(0.5, low, high) == pytest.approx((2.0, 0.9), rel=1e-6)
    # Where the interval starts at zero, its upper side gives both.
    assert log_spreads(0.5, 0.0, high) == pytest.approx((0.9, 0.9), rel=1e-6)
    # A point interval: the least spread, which a few held-out alarms hardly move.
    assert log_spreads(0.5, 0.5, 0.5) == (LEAST_SPREAD, LEAST_SPREAD)
    assert updated_rate(0.5, 0.5, 0.5, 3, 0.1).per_hour == pytest.approx(0.5, rel=0.01)


def test_without_held_out_driving_the_belief_is_unchanged() -> None:
    belief = updated_rate(0.25, 0.05, 1.5, 0, 0.0)
    assert (belief.per_hour, belief.low, belief.high) == (0.25, 0.05, 1.5)
    # A moment of it: the posterior is the belief itself, its median and ends as given.
    belief = updated_rate(0.25, 0.00023, 5.2, 0, 1e-9)
    assert (belief.per_hour, belief.low, belief.high) == pytest.approx(
        (0.25, 0.00023, 5.2), rel=0.02
    )


def test_one_alarm_moves_a_loose_tail_more_than_a_tight_one() -> None:
    """One alarm in 8 minutes is a rate of 7.5 per hour at face value, 0.4-35 at 90 %: it
    lifts a tail known to within a factor of 2 a little and one known to within 60 a lot,
    and neither to the 7.5."""
    tight = updated_rate(0.25, 0.125, 0.5, 1, 8 / 60)
    loose = updated_rate(0.25, 0.03, 2.0, 1, 8 / 60)
    assert 0.25 < tight.per_hour < loose.per_hour < 7.5
    assert tight.per_hour < 0.5
    # No alarm in those minutes lowers the estimate, but hardly: 8 minutes say little.
    quiet = updated_rate(0.25, 0.03, 2.0, 0, 8 / 60)
    assert 0.9 * 0.25 < quiet.per_hour < 0.25


def test_much_held_out_driving_outweighs_the_tail() -> None:
    """400 alarms in 40 hours say 10 per hour, whatever the tail expected."""
    for rate in (0.25, 40.0):
        belief = updated_rate(rate, rate / 3, rate * 3, 400, 40.0)
        assert belief.per_hour == pytest.approx(10.0, rel=0.05)
        assert belief.low < 10.0 < belief.high
