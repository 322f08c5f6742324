"""CFAM's minimum met by the commands that follow it: the fast path against the naive one,
what is forgiven and what is not, the lead at any frame rate and in the model file."""

from __future__ import annotations

import numpy as np
import pytest

from anomon_forensics.detection.command_lead import (
    LEAD_S,
    RATE_MARGIN,
    CommandLead,
    fit_lead,
    naive_gaps,
)
from anomon_forensics.detection.command_scale import CommandScale, fit_scale
from anomon_forensics.monitors import _check_thresholds


def bend(hz: float, seconds: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """``(times, command)``: straight, a smooth bend between 6 and 12 s, straight again."""
    t = np.arange(0, seconds, 1 / hz)
    command = np.clip((t - 6) / 1.5, 0, 1) * np.clip((12 - t) / 1.5, 0, 1) * 0.4
    return t, command


@pytest.mark.parametrize("interval_ns", [33_333_333, 100_000_000, 200_000_000])
def test_the_fast_path_equals_the_naive_one(interval_ns: int) -> None:
    rng = np.random.default_rng(int(interval_ns % 97))
    frames = 400
    recorded = np.cumsum(rng.normal(0, 0.02, frames))
    recorded[rng.integers(0, frames, 8)] += rng.choice([-1.0, 1.0], 8)  # jumps
    recorded[rng.integers(0, frames, 6)] = np.nan  # frames with no command
    recorded_share = 1 / (1 + np.exp(-recorded))
    best_share = np.clip(recorded_share + rng.normal(0, 0.1, frames), 0, 1)
    best_share[rng.integers(0, frames, 6)] = np.nan  # frames the monitor did not score
    recorded_share[np.isnan(recorded)] = np.nan
    lead = CommandLead(0.5, 0.3 / (interval_ns / 1e9))
    fast = lead.gaps(recorded, recorded_share, best_share, interval_ns)
    naive = naive_gaps(lead, recorded, recorded_share, best_share, interval_ns)
    np.testing.assert_allclose(fast, naive, equal_nan=True)
    assert (np.nan_to_num(fast) <= np.nan_to_num(np.abs(recorded_share - best_share))).all()
    assert np.isnan(fast).sum() == np.isnan(np.abs(recorded_share - best_share)).sum()


def scaled(hz: float) -> tuple[CommandScale, np.ndarray, int]:
    """A scale fitted on nominal bends at ``hz``, the bend's times and the frame interval."""
    t, command = bend(hz)
    interval_ns = round(1e9 / hz)
    return fit_scale([command, -command], 0.01, interval_ns), t, interval_ns


@pytest.mark.parametrize("hz", [10.0, 30.0])
def test_a_minimum_that_leads_a_smooth_command_is_met(hz: float) -> None:
    scale, t, interval_ns = scaled(hz)
    _, command = bend(hz)
    ahead = np.interp(t + 0.3, t, command)  # CFAM turns 0.3 s before the controller does
    plain = CommandScale(scale.knots, scale.levels)
    assert plain.deviation(command, ahead).max() > 0.2  # into and out of the bend
    assert scale.deviation(command, ahead, interval_ns).max() < 0.02
    # A minimum 0.8 s ahead is met only for the first half second of its lead.
    far = np.interp(t + 0.8, t, command)
    assert scale.deviation(command, far, interval_ns).max() > 0.1
    # Without the frames' interval there is no lead: the frame's own command only.
    np.testing.assert_array_equal(scale.deviation(command, ahead), plain.deviation(command, ahead))


@pytest.mark.parametrize("hz", [10.0, 30.0])
def test_a_held_command_and_its_release_are_not_forgiven(hz: float) -> None:
    scale, t, interval_ns = scaled(hz)
    _, good = bend(hz)
    stale = good.copy()
    window = (t >= 10.0) & (t < 12.5)
    stale[window] = good[np.argmax(window)]  # the command stops updating, then is released
    found = scale.deviation(stale, good, interval_ns)  # CFAM's minimum follows the road
    plain = CommandScale(scale.knots, scale.levels).deviation(stale, good)
    np.testing.assert_array_equal(found[window], plain[window])
    assert found[window].max() > 0.3


def test_the_fastest_smooth_change_is_measured_per_second() -> None:
    _, slow = bend(10.0)
    _, fast = bend(30.0)
    at_10 = fit_lead([slow], 100_000_000)
    at_30 = fit_lead([fast], 33_333_333)
    assert at_10 is not None
    assert at_30 is not None
    assert at_10.seconds == at_30.seconds == LEAD_S
    assert at_10.max_rate == pytest.approx(RATE_MARGIN * 0.4 / 1.5, rel=0.05)
    assert at_30.max_rate == pytest.approx(at_10.max_rate, rel=0.05)
    assert at_10.frames(100_000_000) == 5
    assert at_30.frames(33_333_333) == 15
    assert at_10.frames(0) == 0
    assert fit_lead([np.full(5, np.nan)], 100_000_000) is None
    assert fit_lead([slow], 0) is None


def test_the_lead_round_trips_and_a_damaged_one_is_refused() -> None:
    scale = scaled(10.0)[0]
    again = CommandScale.from_dict(scale.as_dict())
    assert again.lead == scale.lead is not None
    old = {k: v for k, v in scale.as_dict().items() if k != "lead"}
    assert CommandScale.from_dict(old).lead is None  # calibrated before the lead
    damaged = {**scale.as_dict(), "lead": {"seconds": float("nan"), "max_rate": 1.0}}
    with pytest.raises(ValueError, match="command lead"):
        CommandScale.from_dict(damaged)
    record = {"threshold": 0.1, "detection": {"command_scale": damaged}}
    with pytest.raises(ValueError, match="command lead"):
        _check_thresholds(record)  # analyze says so in one line (test_verdict.py)
