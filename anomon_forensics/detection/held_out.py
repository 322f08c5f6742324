"""The fitted tail's false-alarm rate, updated by the alarms of drives it was not fitted on.

``alarm_rate`` checks each calibration by leaving each drive out in turn and counting the
alarms it raises under the rule the others calibrate. Those few minutes are evidence about
the rate, but little: one alarm in 8 minutes is a rate anywhere from 0.4 to 35 per hour (90 %
interval). Taking that one alarm's 7.5 per hour as the estimate whenever it contradicts the
tail, and ignoring it otherwise, swings the estimate between the two; on five simulated
vehicles' unseen drives it made the pooled prediction 5 times too high
(``bench/results.md``, Generalisation).

Instead the two are combined by Bayes' rule. The tail's estimate and its bootstrap interval
are read as a log-normal belief about the rate (median the estimate, the interval its 90 %
range); the held-out count is a Poisson observation of that rate over the held-out hours.
The estimate is the posterior median and the interval its 90 % range, so few held-out
alarms move a well-supported tail little and a loose one much, and many alarms in much
held-out driving dominate either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

#: The least log-normal spread: where the interval is a point, the held-out count hardly
#: moves the estimate, as the interval claims, and the arithmetic stays finite.
LEAST_SPREAD = 0.01
#: Points of the posterior's grid over the log rate.
GRID_POINTS = 4001


@dataclass(frozen=True)
class RateBelief:
    """A rate per hour and its interval."""

    per_hour: float
    low: float
    high: float


def log_normal_spread(rate: float, low: float, high: float, coverage: float = 0.9) -> float:
    """The log-normal ``sigma`` whose central ``coverage`` range is ``low``-``high`` about
    the median ``rate`` (from the upper side alone where ``low`` is 0), at least
    :data:`LEAST_SPREAD`."""
    z = NormalDist().inv_cdf(0.5 + coverage / 2)
    if not (rate > 0 and math.isfinite(high) and high > 0):
        return LEAST_SPREAD
    if low > 0:
        spread = (math.log(high) - math.log(low)) / (2 * z)
    else:
        spread = math.log(max(high, rate) / rate) / z
    return max(spread, LEAST_SPREAD)


def updated_rate(
    rate: float, low: float, high: float, alarms: int, hours: float, coverage: float = 0.9
) -> RateBelief:
    """The belief about a rate per hour (median ``rate``, 90 % range ``low``-``high``) after
    ``alarms`` were seen in ``hours`` of driving: the posterior median and central
    ``coverage`` range. Unchanged where there was no such driving or no finite belief."""
    if not (hours > 0 and rate > 0 and math.isfinite(rate)):
        return RateBelief(rate, low, high)
    centre, sigma = math.log(rate), log_normal_spread(rate, low, high, coverage)
    # The grid covers the belief and the count's own likelihood alike, far into both tails.
    seen = math.log((alarms + 0.5) / hours)
    start = min(centre, seen) - 10 * sigma - 5.0
    stop = max(centre, seen) + 10 * sigma + 5.0
    log_rate = np.linspace(start, stop, GRID_POINTS)
    # Density over log rate: the normal belief times the Poisson likelihood lambda^n e^-lambda*T.
    log_density = (
        -0.5 * ((log_rate - centre) / sigma) ** 2 + alarms * log_rate - np.exp(log_rate) * hours
    )
    weight = np.exp(log_density - log_density.max())
    cumulative = np.cumsum(weight)
    cumulative /= cumulative[-1]
    tail = (1.0 - coverage) / 2
    at = np.searchsorted(cumulative, [0.5, tail, 1.0 - tail])
    median, lowest, highest = np.exp(log_rate[np.minimum(at, GRID_POINTS - 1)])
    return RateBelief(float(median), float(lowest), float(highest))
