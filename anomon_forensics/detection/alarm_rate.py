"""Calibrate a channel's trigger for a number of false alarms per hour of nominal driving.

For each candidate rule (CUSUM at several reference levels, or k-of-n for every k), the
alarm level is set where the tail fitted to the nominal evidence's episode peaks (``tail.py``)
expects the target rate; of those, the rule most sensitive to a persistent fault is kept: the
one alarming on the smallest constant score within :data:`HORIZON_S`. Rules whose tail could
be fitted (enough episodes to extrapolate) are preferred to those set above the highest peak
by a margin, and rules a fault can set off to those it cannot: a rule alarming only on scores
beyond the channel's ``reach`` (for a monitor, its candidate grid's span: no recorded command
inside the grid lies farther from the curve's minimum) would never fire, whatever its
estimate says.

The CUSUM candidates share one tail shape: that of the candidate with the most episodes. Each
candidate's own shape rests on its ten largest episodes and comes out anywhere from 0 to the
cap, so the candidate alarming soonest was mostly the one whose few exceedances happened to
fit a light tail, and its level did not hold on driving it had not seen (``bench/results.md``,
"Calibration met by the rest of the calibration driving"); each keeps its own scale.

The estimate is stored with a 90 % interval (whole drives resampled, so that a tail that one
drive's roads hold is seen as the chance it is), the minutes of driving it rests on, and a
leave-one-drive-out check (each drive in turn is left out, the rest calibrate, and its alarms
are counted). The alarms of the drives left out update the tail's estimate and interval by
Bayes' rule (``held_out.py``): they are driving the tail was not fitted on, but only minutes
of it, so one alarm there moves a tight tail a little and a loose one more; the tail's own
figure is kept beside the estimate. Each drive's minutes are weighed by how often its own
rule alarms against the calibrated one, by the calibrated tail (``level_weight``): left out,
the drive that holds the largest episodes leaves a rule set under them, whose alarm on it is
what a lower level raises, not the calibrated one. It is called supported only where a tail
was fitted, its interval stays within :data:`SUPPORT_FACTOR` of the target, and the drives
left out agree.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from .held_out import updated_rate
from .tail import TailFit, fit_tail, poisson_at_most, rate_interval
from .triggers import TriggerRule, cusum, kth_largest

FloatArray = npt.NDArray[np.float64]

#: A persistent fault should alarm within this time: the sensitivity the rules are ranked by.
HORIZON_S = 1.0
#: CUSUM reference levels tried, as quantiles of the nominal frames' scores. A high reference
#: makes nominal excursions short, so the level over it stays low and a large fault alarms
#: at once; a low one gathers a small persistent excess. Which wins depends on the monitor and
#: the vehicle, so all are tried.
CUSUM_QUANTILES = (0.8, 0.9, 0.95, 0.98, 0.99, 0.995)
#: The CUSUM must gather at least this much evidence (in reference units) to alarm.
MIN_CUSUM_LEVEL = 1.0
#: k-of-n episodes are runs of the window's k-th largest score over this quantile of it.
KOFN_EPISODE_QUANTILE = 0.9
#: An estimate whose interval or leave-one-out rate exceeds the target this many times over
#: is not supported by the data.
SUPPORT_FACTOR = 5.0
#: Drives left out that raised alarms this unlikely under the fitted tail contradict it.
HELD_OUT_SIGNIFICANCE = 0.05


def episode_peaks(statistics: Sequence[FloatArray], base: float) -> FloatArray:
    """``(P,)`` the peak of every maximal run of ``statistic > base``, run by run and drive by
    drive (a run never spans two drives)."""
    peaks: list[FloatArray] = []
    for statistic in statistics:
        above = statistic > base
        edges = np.flatnonzero(np.diff(np.concatenate([[0], above.astype(np.int8), [0]])))
        if edges.size:
            peaks.append(np.maximum.reduceat(statistic, edges[::2])[: edges.size // 2])
    return np.concatenate(peaks) if peaks else np.zeros(0)


@dataclass(frozen=True)
class FalseAlarmEstimate:
    """Expected false alarms per hour of a calibrated rule on nominal driving like the
    calibration's, with a 90 % interval, the driving it rests on and the leave-one-out check."""

    target_per_hour: float
    per_hour: float
    low: float
    high: float
    minutes: float
    drives: int
    episodes: int
    leave_one_out_alarms: int | None
    leave_one_out_minutes: float | None
    supported: bool
    note: str
    #: The fitted tail's own rate, before the drives left out updated it (None: there was no
    #: such check, or a calibration from before the update, whose ``per_hour`` is the tail's
    #: unless the drives left out contradicted it).
    tail_per_hour: float | None = None
    #: The drives left out's minutes weighed by how often each one's rule alarms against the
    #: calibrated rule (``level_weight``): the driving their alarms are counted over when they
    #: update the tail (None: no check, or a calibration from before the weighing, which
    #: counted them over ``leave_one_out_minutes``).
    leave_one_out_exposure_minutes: float | None = None

    @property
    def leave_one_out_per_hour(self) -> float | None:
        if not self.leave_one_out_minutes or self.leave_one_out_alarms is None:
            return None
        return self.leave_one_out_alarms / (self.leave_one_out_minutes / 60.0)

    def sentence(self) -> str:
        text = (
            f"expected false alarms per hour: {self.per_hour:.2g}, 90 % interval "
            f"{self.low:.2g}-{self.high:.2g}, from {self.minutes:.0f} min of nominal driving"
        )
        notes = []
        if self.tail_per_hour is not None and self.leave_one_out_alarms:
            minutes = self.leave_one_out_minutes or 0.0
            exposure = self.leave_one_out_exposure_minutes
            weighed = ""
            if exposure is not None and abs(exposure - minutes) > 0.1 * minutes:
                weighed = f", which count as {exposure:.2g} min at this rule's level"
            notes.append(
                f"the fitted tail's {self.tail_per_hour:.2g} per hour, updated by the "
                f"{self.leave_one_out_alarms} alarm(s) that drives left out of the calibration "
                f"in turn raised in {minutes:.0f} min{weighed}"
            )
        if self.note:
            notes.append(self.note)
        return text + (f" ({'; '.join(notes)})" if notes else "")

    def as_dict(self) -> dict[str, Any]:
        return {**asdict(self), "leave_one_out_per_hour": self.leave_one_out_per_hour}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> FalseAlarmEstimate:
        names = cls.__dataclass_fields__
        return cls(**{k: v for k, v in values.items() if k in names})


@dataclass(frozen=True)
class ChannelCalibration:
    rule: TriggerRule
    estimate: FalseAlarmEstimate
    #: The smallest constant score that alarms within HORIZON_S.
    sensitivity: float

    def as_dict(self) -> dict[str, Any]:
        return {
            "trigger": self.rule.as_dict(),
            "false_alarms": self.estimate.as_dict(),
            "sensitivity": self.sensitivity,
        }


@dataclass(frozen=True)
class _Candidate:
    rule: TriggerRule
    #: The CUSUM's reference quantile, or k.
    choice: float
    tail: TailFit
    statistics: list[FloatArray]
    #: Episodes are the runs of the statistic over this.
    episode_base: float


def _cusum_candidate(
    scores: list[FloatArray], quantile: float, per_hour: float, hours: float, floor: float, ns: int
) -> _Candidate:
    pooled = np.concatenate([s[np.isfinite(s)] for s in scores])
    reference = max(floor, float(np.quantile(pooled, quantile)), 1e-12)
    statistics = [cusum(s, reference) for s in scores]
    tail = fit_tail(episode_peaks(statistics, 0.0), hours)
    return _with_tail(
        _Candidate(
            TriggerRule("cusum", reference, 0.0, interval_ns=ns), quantile, tail, statistics, 0.0
        ),
        tail,
        per_hour,
    )


def _with_tail(candidate: _Candidate, tail: TailFit, per_hour: float) -> _Candidate:
    """The CUSUM candidate with ``tail`` and the level it sets for ``per_hour``."""
    level = max(MIN_CUSUM_LEVEL, tail.level_for(per_hour))
    return replace(candidate, rule=replace(candidate.rule, level=level), tail=tail)


def _shape_source(candidates: list[_Candidate]) -> _Candidate | None:
    """The fitted candidate with the most episodes (of equal counts, the lowest reference):
    None where fewer than two are fitted and there is nothing to share."""
    fitted = [c for c in candidates if c.tail.fitted]
    if len(fitted) < 2:
        return None
    return max(fitted, key=lambda c: (c.tail.peaks.size, -c.choice))


def _shared_shape(candidates: list[_Candidate], per_hour: float) -> list[_Candidate]:
    """The CUSUM candidates with one tail shape: that of the fitted candidate with the most
    episodes (of equal counts, the lowest reference), each keeping its own scale."""
    source = _shape_source(candidates)
    if source is None:
        return candidates
    shape = source.tail.shape
    return [
        _with_tail(c, c.tail.with_shape(shape), per_hour) if c.tail.fitted else c
        for c in candidates
    ]


def _kofn_candidate(
    scores: list[FloatArray], k: int, n: int, per_hour: float, hours: float, floor: float, ns: int
) -> _Candidate:
    statistics = [kth_largest(s, k, n) for s in scores]
    pooled = np.concatenate(statistics)
    base = float(np.quantile(pooled, KOFN_EPISODE_QUANTILE))
    tail = fit_tail(episode_peaks(statistics, base), hours)
    threshold = max(floor, tail.level_for(per_hour), base)
    rule = TriggerRule("k-of-n", threshold, 0.0, k, n, ns)
    return _Candidate(rule, float(k), tail, statistics, base)


def _hours(score: FloatArray, interval_ns: int) -> float:
    """The driving behind a drive's scored frames."""
    return int(np.isfinite(score).sum()) * interval_ns / 3.6e12


def _sensitivity(rule: TriggerRule, frames_per_horizon: float) -> float:
    return rule.steady_score(frames_per_horizon)


def _fit(
    scores: list[FloatArray],
    rule: str,
    per_hour: float,
    floor: float,
    interval_ns: int,
    window: int,
    choice: float | None = None,
) -> list[_Candidate]:
    """Every candidate of ``rule`` (only ``choice``, a quantile or k, when given)."""
    hours = sum(_hours(s, interval_ns) for s in scores)
    if rule == "cusum":
        # Every reference is fitted, even for one choice: the shape they share depends on all.
        candidates = _shared_shape(
            [
                _cusum_candidate(scores, q, per_hour, hours, floor, interval_ns)
                for q in CUSUM_QUANTILES
            ],
            per_hour,
        )
        return [c for c in candidates if choice is None or c.choice == choice]
    ks = range(1, window + 1) if choice is None else (int(choice),)
    return [_kofn_candidate(scores, k, window, per_hour, hours, floor, interval_ns) for k in ks]


@dataclass(frozen=True)
class _HeldOut:
    """What the drives left out in turn raised: ``alarms`` in ``minutes`` of driving, and
    ``exposure``: those minutes weighed by how much more often each drive's own rule alarms
    than the calibrated one (their alarms are evidence about a rule of their own level)."""

    alarms: int
    minutes: float
    exposure: float


def _rule_level(rule: TriggerRule) -> float:
    """The statistic's value a rule alarms over: a CUSUM's level, a k-of-n's threshold."""
    return rule.level if rule.rule == "cusum" else rule.reference


def level_weight(tail: TailFit, level: float, own_level: float) -> float:
    """How many times as often, by ``tail``, a rule alarming over ``own_level`` alarms as one
    alarming over ``level`` (1 where the tail cannot tell)."""
    at_level, at_own = tail.rate(level), tail.rate(own_level)
    if not (math.isfinite(at_level) and math.isfinite(at_own) and at_level > 0 and at_own > 0):
        return 1.0
    return at_own / at_level


def _leave_one_out(
    scores: list[FloatArray],
    best: _Candidate,
    rule: str,
    per_hour: float,
    floor: float,
    interval_ns: int,
    window: int,
) -> _HeldOut | None:
    """Alarms on each drive left out while the others calibrate, those drives' minutes, and
    the minutes weighed by each rule's level against ``best``'s on ``best``'s tail: a drive
    holding the largest episodes, left out, leaves a rule set lower than the one calibrated on
    every drive, and what that lower rule raises says less about the calibrated one."""
    if len(scores) < 2:
        return None
    count, minutes, exposure = 0, 0.0, 0.0
    level = _rule_level(best.rule)
    for index, left_out in enumerate(scores):
        rest = [s for i, s in enumerate(scores) if i != index]
        if not any(np.isfinite(s).any() for s in rest) or not np.isfinite(left_out).any():
            continue
        (candidate,) = _fit(rest, rule, per_hour, floor, interval_ns, window, best.choice)
        count += len(candidate.rule.alarm_spans(left_out))
        drive_minutes = int(np.isfinite(left_out).sum()) * interval_ns / 6e10
        minutes += drive_minutes
        exposure += drive_minutes * level_weight(best.tail, level, _rule_level(candidate.rule))
    return _HeldOut(count, minutes, exposure)


def calibrate_channel(
    scores: Sequence[FloatArray],
    interval_ns: int,
    per_hour: float,
    *,
    rule: str = "cusum",
    floor: float = 0.0,
    window: int = 10,
    reach: float | None = None,
    fault_score: float | None = None,
) -> ChannelCalibration:
    """Calibrate ``rule`` on the nominal ``scores`` (one ``(F,)`` array per drive, NaN where
    unscored) for ``per_hour`` false alarms per hour; no reference or threshold under
    ``floor``; ``reach``: the largest score a fault can give the channel (None: unbounded);
    ``fault_score``: the persistent score that the weaker faults the channel is for give (None:
    not known). A rule needing more to alarm within :data:`HORIZON_S` is kept, but noted as
    one that can miss them."""
    drives = [np.asarray(s, dtype=np.float64) for s in scores if np.isfinite(s).any()]
    if not drives:
        raise ValueError("no scored nominal frame to calibrate on")
    frames_per_horizon = HORIZON_S * 1e9 / interval_ns
    candidates = _fit(drives, rule, per_hour, floor, interval_ns, window)

    def preference(candidate: _Candidate) -> tuple[bool, bool, float]:
        sensitivity = _sensitivity(candidate.rule, frames_per_horizon)
        beyond = reach is not None and sensitivity > reach
        return beyond, not candidate.tail.fitted, sensitivity

    best = min(candidates, key=preference)
    sensitivity = _sensitivity(best.rule, frames_per_horizon)
    level = _rule_level(best.rule)
    tail = best.tail
    expected = tail.rate(level)
    per_drive = [
        (episode_peaks([s], best.episode_base), _hours(d, interval_ns))
        for s, d in zip(best.statistics, drives, strict=True)
    ]
    source = _shape_source(candidates) if rule == "cusum" and tail.fitted else None
    shape_from = None
    if source is not None:  # the interval refits the shape as the level's was: shared
        shape_from = [episode_peaks([s], source.episode_base) for s in source.statistics]
    low, high = rate_interval(per_drive, level, shape_from=shape_from)
    check = _leave_one_out(drives, best, rule, per_hour, floor, interval_ns, window)
    tail_rate = None
    if check is not None:
        tail_rate = expected
        belief = updated_rate(expected, low, high, check.alarms, check.exposure / 60.0)
        expected, low, high = belief.per_hour, belief.low, belief.high
    minutes = tail.hours * 60.0
    estimate = FalseAlarmEstimate(
        target_per_hour=per_hour,
        per_hour=expected,
        low=low,
        high=high,
        minutes=minutes,
        drives=len(drives),
        episodes=tail.exceedances,
        leave_one_out_alarms=None if check is None else check.alarms,
        leave_one_out_minutes=None if check is None else check.minutes,
        leave_one_out_exposure_minutes=None if check is None else check.exposure,
        supported=True,
        note="",
        tail_per_hour=tail_rate,
    )
    note = support_note(estimate, tail.fitted, int(tail.peaks.size))
    if reach is not None and sensitivity > reach:  # the worse news: faults will be missed
        note = (
            f"no rule reaching {estimate.target_per_hour:g} false alarm(s) per hour can be set "
            f"off by a fault: alarming within {HORIZON_S:g} s needs a persistent score of "
            f"{sensitivity:.3g}, more than the {reach:.3g} this channel can reach; calibrate on "
            "more nominal driving or allow more false alarms"
        )
    elif fault_score is not None and sensitivity > fault_score:
        needs = (
            f"needs a persistent score of {sensitivity:.3g}, more than the {fault_score:g}"
            if math.isfinite(sensitivity)
            else f"needs more than any persistent score, such as the {fault_score:g}"
        )
        missed = (
            f"alarming within {HORIZON_S:g} s {needs} that some of the faults this channel is "
            "for give: those can be missed; calibrate on more nominal driving"
        )
        note = f"{note}; {missed}" if note else missed
    estimate = FalseAlarmEstimate(**{**asdict(estimate), "supported": not note, "note": note})
    return ChannelCalibration(best.rule, estimate, sensitivity)


def contradicts(per_hour: float, alarms: int, minutes: float) -> bool:
    """Whether ``alarms`` in ``minutes`` of held-out driving are too many for ``per_hour``:
    at least that many would be seen less often than :data:`HELD_OUT_SIGNIFICANCE`."""
    if alarms == 0 or not minutes > 0:
        return False
    at_least = 1.0 - poisson_at_most(alarms - 1, per_hour * minutes / 60.0)
    return at_least < HELD_OUT_SIGNIFICANCE


def support_note(estimate: FalseAlarmEstimate, fitted: bool, episodes: int) -> str:
    """Why the data cannot support the target, in plain words; empty when it can."""
    target = f"{estimate.target_per_hour:g} false alarm(s) per hour"
    if not fitted:
        return (
            f"the data cannot support {target}: {episodes} episodes of nominal evidence in "
            f"{estimate.minutes:.0f} min are too few to extrapolate; the level is set above "
            "the highest seen; calibrate on more nominal driving"
        )
    limit = SUPPORT_FACTOR * estimate.target_per_hour
    if estimate.high > limit:
        return (
            f"the data cannot support {target}: its 90 % interval reaches "
            f"{estimate.high:.2g} per hour from {estimate.minutes:.0f} min of nominal driving; "
            "calibrate on more nominal driving"
        )
    held_out = estimate.leave_one_out_per_hour
    if held_out is not None and held_out > limit and (estimate.leave_one_out_alarms or 0) >= 2:
        return (
            f"the data cannot support {target}: drives left out of the calibration in turn "
            f"raised {held_out:.2g} per hour; calibrate on more nominal driving"
        )
    return ""
