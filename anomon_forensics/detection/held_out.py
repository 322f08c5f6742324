"""The fitted tail's false-alarm rate, updated by the alarms of drives it was not fitted on.

``alarm_rate`` checks each calibration by leaving each drive out in turn and counting the
alarms it raises under the rule the others calibrate. Those few minutes are evidence about
the rate, but little: one alarm in 8 minutes is a rate anywhere from 0.4 to 35 per hour (90 %
interval). Taking that one alarm's 7.5 per hour as the estimate whenever it contradicts the
tail, and ignoring it otherwise, swings the estimate between the two; on five simulated
vehicles' unseen drives it made the pooled prediction 5 times too high
(``bench/results.md``, Generalisation).

Instead the two are combined by Bayes' rule. The tail's estimate and its bootstrap interval
are read as a belief about the log of the rate: median the estimate, and each end of the
interval its 5 % or 95 % point, a normal spread fitted to each side apart (a bootstrap over a
few drives is lopsided: a resample without the drive that holds the tail gives a rate near
zero, which says nothing about how high the rate may be). The held-out count is a Poisson
observation of the rate over the held-out hours. The estimate is the posterior median and
the interval its 90 % range, so a few held-out alarms move a well-supported tail little and a
loose one more, and many alarms in much held-out driving outweigh either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

#: The least spread of either side: where an end of the interval is the estimate itself, the
#: held-out count hardly moves it that way, as the interval claims, and arithmetic stays finite.
LEAST_SPREAD = 0.01
#: Points of the posterior's grid over the log rate.
GRID_POINTS = 4001


@dataclass(frozen=True)
class RateBelief:
    """A rate per hour and its interval."""

    per_hour: float
    low: float
    high: float


def log_spreads(rate: float, low: float, high: float, coverage: float = 0.9) -> tuple[float, float]:
    """The normal spreads of the log rate below and above its median ``log(rate)`` that put
    ``low`` and ``high`` at the central ``coverage`` range's ends; where ``low`` is 0, the
    upper spread serves both sides. At least :data:`LEAST_SPREAD` each."""
    z = NormalDist().inv_cdf(0.5 + coverage / 2)
    if not (rate > 0 and math.isfinite(high) and high > 0):
        return LEAST_SPREAD, LEAST_SPREAD
    above = max(math.log(max(high, rate) / rate) / z, LEAST_SPREAD)
    if not low > 0:
        return above, above
    below = max(math.log(rate / min(low, rate)) / z, LEAST_SPREAD)
    return below, above


def updated_rate(
    rate: float, low: float, high: float, alarms: int, hours: float, coverage: float = 0.9
) -> RateBelief:
    """The belief about a rate per hour (median ``rate``, 90 % range ``low``-``high``) after
    ``alarms`` were seen in ``hours`` of driving: the posterior median and central
    ``coverage`` range. Unchanged where there was no such driving or no finite belief."""
    if not (hours > 0 and rate > 0 and math.isfinite(rate)):
        return RateBelief(rate, low, high)
    centre = math.log(rate)
    below, above = log_spreads(rate, low, high, coverage)
    # The grid covers the belief and the count's own likelihood alike, far into both tails.
    seen = math.log((alarms + 0.5) / hours)
    start = min(centre, seen) - 10 * below - 5.0
    stop = max(centre, seen) + 10 * above + 5.0
    log_rate = np.linspace(start, stop, GRID_POINTS)
    # The belief's density over the log rate: half a normal of each spread either side of the
    # median, each scaled to hold half the mass; times the Poisson likelihood
    # lambda^n e^(-lambda T).
    spread = np.where(log_rate < centre, below, above)
    log_density = (
        -0.5 * ((log_rate - centre) / spread) ** 2
        - np.log(spread)
        + alarms * log_rate
        - np.exp(log_rate) * hours
    )
    weight = np.exp(log_density - log_density.max())
    cumulative = np.cumsum(weight)
    cumulative /= cumulative[-1]
    tail = (1.0 - coverage) / 2
    at = np.searchsorted(cumulative, [0.5, tail, 1.0 - tail])
    median, lowest, highest = np.exp(log_rate[np.minimum(at, GRID_POINTS - 1)])
    return RateBelief(float(median), float(lowest), float(highest))
