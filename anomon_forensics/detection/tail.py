"""Peaks over threshold: how often a nominal score's rare excursions go higher than any seen.

The exceedances of a statistic's episode peaks over a high base level follow a generalized
Pareto distribution (Pickands-Balkema-de Haan; used for streaming anomaly thresholds by SPOT,
Siffer et al., KDD 2017). Fitted by maximum likelihood, it extrapolates the rate of alarms at
levels that a few minutes of nominal driving never reach.

The interval resamples whole drives: one drive's episodes come from one road, and its sharp
bends give several at once, so a tail that one drive holds is seen as the chance it is.

A tail is never extrapolated as bounded. A few minutes of driving cannot tell a bounded tail
(shape < 0) from a light unbounded one, and the few exceedances they give often fit a bounded
one by chance: its end point then lies just above the highest peak seen, and a level set there
is promised to be nearly never exceeded. Where the fit's shape comes out negative, the
exponential tail (shape 0) fitted to the same exceedances is used instead: it keeps the rate
falling with the level at the pace the exceedances show, without an end.

Nor is a tail extrapolated as heavier than :data:`SHAPE_RANGE` allows (0.5). The dozen largest
peaks of a few minutes often fit a shape of 1 or more: a CUSUM gathers long bends into single
episodes, and an episode the length of a bend looks like an extreme of a heavy tail.
Extrapolated to a quarter of an alarm an hour at such a shape, every level lay beyond what a
fault could reach, and more driving made it worse (``bench/results.md``, "A lighter tail and no
level under a peak seen"). On the folds of two vehicles' calibration driving, a shape of 0.5
predicted how many peaks of the other minutes passed one and two times the highest fitted
(``python bench/tail_shape.py``); SFAM's deviation came out lighter, and keeps its own.

A rate rarer than once in the calibration's minutes is never given a level under the highest
peak they hold (:meth:`TailFit.level_for`): one peak over it in 8 minutes is a 1-in-30 chance at
0.25 an hour, so such a level contradicts the driving it was fitted on. A shape lent by another
candidate (``alarm_rate``'s shared shape), or the cap, could put it there.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Fewest exceedances a tail is fitted on; fewer make the fit a guess.
MIN_EXCEEDANCES = 10
#: Share of the episode peaks taken as exceedances (at least MIN_EXCEEDANCES, at most 200).
EXCEEDANCE_SHARE = 0.2
#: The shape is kept inside this range: outside it one extreme peak, or a few long episodes,
#: decide the whole fit (the module docstring).
SHAPE_RANGE = (-0.5, 0.5)


def gpd_log_likelihood(excess: FloatArray, shape: float, scale: float) -> float:
    """Log-likelihood of ``excess (E,) >= 0`` under GPD(shape, scale)."""
    if scale <= 0:
        return -math.inf
    if abs(shape) < 1e-9:
        return float(-excess.size * math.log(scale) - excess.sum() / scale)
    terms = 1.0 + shape * excess / scale
    if (terms <= 0).any():
        return -math.inf
    return float(-excess.size * math.log(scale) - (1.0 + 1.0 / shape) * np.log(terms).sum())


def fit_gpd(excess: FloatArray) -> tuple[float, float]:
    """Maximum-likelihood ``(shape, scale)`` of a GPD fitted to ``excess (E,) > 0``.

    Grimshaw's reduction: with ``theta = shape / scale`` the likelihood's maximum over the
    other parameter has the closed form ``shape = mean(log(1 + theta * excess))``, so the fit is
    a one-dimensional search over ``theta``, here on a dense grid refined once."""
    excess = np.asarray(excess, dtype=np.float64)
    mean = float(excess.mean())
    if mean <= 0:
        return 0.0, 1e-12
    top = float(excess.max())

    def profile(theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        logs = np.log1p(theta[:, None] * excess[None, :]).mean(axis=1)  # shape for each theta
        shape = np.clip(logs, *SHAPE_RANGE)
        scale = np.where(np.abs(theta) > 1e-12, shape / np.where(theta == 0, 1, theta), mean)
        return shape, scale

    def best_of(theta: FloatArray) -> tuple[float, float, float]:
        shape, scale = profile(theta)
        scores = [
            gpd_log_likelihood(excess, float(k), float(s)) if s > 0 else -math.inf
            for k, s in zip(shape, scale, strict=True)
        ]
        index = int(np.argmax(scores))
        return float(theta[index]), float(shape[index]), float(scale[index])

    negative = -(1.0 - np.geomspace(1e-4, 1.0, 120)[::-1][:-1]) / top  # (-1/top, 0)
    positive = np.geomspace(1e-4, 1e3, 160) / mean
    theta, _, _ = best_of(np.concatenate([negative, [0.0], positive]))
    fine = np.linspace(theta * 0.9, theta * 1.1, 41)  # refine around the coarse maximum
    _, shape, scale = best_of(np.concatenate([fine[fine > -1.0 / top], [theta]]))
    if gpd_log_likelihood(excess, 0.0, mean) >= gpd_log_likelihood(excess, shape, scale):
        return 0.0, mean  # the exponential tail (shape 0) fits at least as well
    return shape, scale


def gpd_scale(excess: FloatArray, shape: float) -> float:
    """The maximum-likelihood scale of a GPD of a given ``shape >= 0`` fitted to ``excess (E,)
    > 0``: the mean for the exponential; otherwise the one root of the likelihood's score
    ``(1 + 1/shape) * sum(t / (1 + t)) = E`` with ``t = shape * excess / scale``, whose left
    side falls from ``E (1 + 1/shape)`` to 0 as the scale grows, found by bisection of its
    logarithm."""
    excess = np.asarray(excess, dtype=np.float64)
    mean = float(excess.mean())
    if shape < 1e-9:
        return mean

    def surplus(scale: float) -> float:
        t = shape * excess / scale
        return float((1.0 + 1.0 / shape) * (t / (1.0 + t)).sum()) - excess.size

    low, high = math.log(mean * 1e-6), math.log(mean * 1e6)
    for _ in range(100):
        middle = (low + high) / 2
        low, high = (middle, high) if surplus(math.exp(middle)) > 0 else (low, middle)
    return math.exp((low + high) / 2)


def gpd_survival(excess: FloatArray | float, shape: float, scale: float) -> FloatArray:
    """P(X > excess) under GPD(shape, scale); ``excess >= 0``."""
    x = np.maximum(np.asarray(excess, dtype=np.float64), 0.0)
    if abs(shape) < 1e-9:
        return np.asarray(np.exp(-x / scale))
    base = np.maximum(1.0 + shape * x / scale, 0.0)
    return np.asarray(np.where(base > 0, base ** (-1.0 / shape), 0.0))


@dataclass(frozen=True)
class TailFit:
    """The rate of episodes whose peak exceeds a level: empirical up to the base level ``base``,
    a fitted GPD above it. ``peaks`` are every episode's peak, ``hours`` the driving they came
    from."""

    peaks: FloatArray
    hours: float
    base: float
    exceedances: int
    shape: float
    scale: float

    @property
    def fitted(self) -> bool:
        return self.exceedances >= MIN_EXCEEDANCES

    def with_shape(self, shape: float) -> TailFit:
        """The same exceedances fitted with the tail's shape held at ``shape >= 0``: only the
        scale is estimated again (an unfitted tail is returned as it is)."""
        if not self.fitted:
            return self
        excess = self.peaks[self.peaks > self.base] - self.base
        return replace(self, shape=shape, scale=gpd_scale(excess, shape))

    def rate(self, level: float) -> float:
        """Episodes per hour whose peak exceeds ``level``. Without a fitted tail, the
        median-unbiased Poisson rate of those seen (0.69 / hours where none was: a level
        above every peak of a few minutes is not a rate of zero)."""
        if self.hours <= 0:
            return math.inf
        count = int(np.count_nonzero(self.peaks > level))
        if not self.fitted:
            return poisson_upper(count, 0.5) / self.hours
        if level < self.base:
            return count / self.hours
        base_rate = self.exceedances / self.hours
        return float(base_rate * gpd_survival(level - self.base, self.shape, self.scale))

    def level_for(self, per_hour: float) -> float:
        """The lowest level whose episodes exceed it at most ``per_hour`` times an hour."""
        if self.peaks.size == 0:
            return 0.0
        if not self.fitted:  # no tail to extrapolate: above everything seen, by a margin
            top = float(self.peaks.max())
            return top + max(abs(top), 1e-9) * 0.5
        base_rate = self.exceedances / self.hours
        if per_hour >= base_rate:
            ordered = np.sort(self.peaks)[::-1]
            allowed = math.floor(per_hour * self.hours)
            return float(ordered[min(allowed, ordered.size - 1)])
        ratio = base_rate / per_hour
        if abs(self.shape) < 1e-9:
            level = self.base + self.scale * math.log(ratio)
        else:
            level = self.base + self.scale / self.shape * (ratio**self.shape - 1.0)
        return max(level, self.above_seen(per_hour))

    def above_seen(self, per_hour: float) -> float:
        """Just above the highest peak where ``per_hour`` is rarer than once in these hours: a
        rate the driving seen would not show is never set under a peak it did show (0 where
        the rate is within the driving, and the tail interpolates)."""
        if per_hour * self.hours >= 1.0 or self.peaks.size == 0:
            return 0.0
        return float(np.nextafter(self.peaks.max(), math.inf))


def fit_tail(peaks: FloatArray, hours: float) -> TailFit:
    """Fit the tail of episode ``peaks (P,)`` observed over ``hours`` of driving."""
    peaks = np.sort(np.asarray(peaks, dtype=np.float64))
    count = peaks.size
    take = min(count - 1, max(MIN_EXCEEDANCES, min(200, round(EXCEEDANCE_SHARE * count))))
    if take < MIN_EXCEEDANCES:
        return TailFit(peaks, hours, float(peaks.max(initial=0.0)), 0, 0.0, 1.0)
    base = float(peaks[count - take - 1])
    excess = peaks[count - take :] - base
    excess = excess[excess > 0]
    if excess.size < MIN_EXCEEDANCES:
        return TailFit(peaks, hours, float(peaks.max()), 0, 0.0, 1.0)
    shape, scale = fit_gpd(excess)
    if shape < 0:  # never extrapolated as bounded (module docstring)
        shape, scale = 0.0, float(excess.mean())
    return TailFit(peaks, hours, base, int(excess.size), shape, scale)


def poisson_at_most(count: int, mu: float) -> float:
    """P(N <= count) for N Poisson with mean ``mu`` (0 for a negative count)."""
    if count < 0:
        return 0.0
    term = total = math.exp(-mu)
    for i in range(1, count + 1):
        term *= mu / i
        total += term
    return total


def poisson_upper(count: int, probability: float) -> float:
    """The mean ``mu`` under which seeing at most ``count`` events has ``probability``
    (one-sided upper confidence bound of a Poisson mean: 3.0 for 0 events at 0.05)."""
    low, high = 0.0, count + 10.0 * math.sqrt(count + 1) + 10.0
    for _ in range(100):  # bisection: P(N <= count) falls as mu grows
        middle = (low + high) / 2
        below = poisson_at_most(count, middle) > probability
        low, high = (middle, high) if below else (low, middle)
    return (low + high) / 2


def poisson_rate_interval(count: int, hours: float, coverage: float = 0.9) -> tuple[float, float]:
    """The exact (Garwood) interval of the rate behind ``count`` events in ``hours``."""
    tail = (1.0 - coverage) / 2
    low = poisson_upper(count - 1, 1.0 - tail) / hours if count else 0.0
    return low, poisson_upper(count, tail) / hours


def rate_interval(
    drives: Sequence[tuple[FloatArray, float]],
    level: float,
    coverage: float = 0.9,
    resamples: int = 200,
    seed: int = 0,
    shape_from: Sequence[FloatArray] | None = None,
) -> tuple[float, float]:
    """A bootstrap interval of the rate of episodes over ``level`` from ``drives``, each its
    episode peaks and hours. With two drives or more, whole drives are resampled; with one,
    its episodes (their number Poisson about the observed one). The tail is fitted again
    each time. ``shape_from``: per drive, the episode peaks of another statistic whose tail
    gives this one its shape (``alarm_rate``'s shared shape): resampled with the same drives,
    it gives the shape each time. Where no tail can be fitted, the exact Poisson interval of
    the count over the level, so that a level above every peak seen is not called safe."""
    rng = np.random.default_rng(seed)
    peaks = np.concatenate([p for p, _ in drives]) if drives else np.zeros(0)
    hours = sum(h for _, h in drives)
    tail = (1.0 - coverage) / 2
    if not fit_tail(peaks, hours).fitted and hours > 0:
        return poisson_rate_interval(int(np.count_nonzero(peaks > level)), hours, coverage)
    rates = []
    pooled_shaping = None if shape_from is None else np.concatenate(list(shape_from))
    shaping = pooled_shaping
    for _ in range(resamples):
        if len(drives) >= 2:
            picked = rng.integers(0, len(drives), len(drives))
            sample = np.concatenate([drives[i][0] for i in picked])
            span = sum(drives[i][1] for i in picked)
            if shape_from is not None:
                shaping = np.concatenate([shape_from[i] for i in picked])
        else:
            sample = rng.choice(peaks, int(rng.poisson(peaks.size)), replace=True)
            span = hours
            if pooled_shaping is not None:
                shaping = rng.choice(
                    pooled_shaping, int(rng.poisson(pooled_shaping.size)), replace=True
                )
        if not (sample.size and span > 0):
            rates.append(0.0)
            continue
        fit = fit_tail(sample, span)
        if shaping is not None:
            shaper = fit_tail(shaping, span)
            if shaper.fitted:
                fit = fit.with_shape(shaper.shape)
        rates.append(fit.rate(level))
    low, high = np.quantile(np.asarray(rates), [tail, 1.0 - tail])
    return float(low), float(high)
