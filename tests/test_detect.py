from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from anomon_forensics.detection import alarm_rate
from anomon_forensics.detection import calibrate as calibration
from anomon_forensics.detection.alarm_rate import calibrate_channel, contradicts, episode_peaks
from anomon_forensics.detection.calibrate import calibrate_monitor, legacy_fields, stored_rule
from anomon_forensics.detection.channels import sensor_detail
from anomon_forensics.detection.sensor import (
    SensorNorm,
    between_drive_spread,
    change_lag,
    cross_fitted_scores,
    curve_features,
    fit_norm,
)
from anomon_forensics.detection.tail import (
    SHAPE_RANGE,
    fit_gpd,
    fit_tail,
    gpd_log_likelihood,
    gpd_scale,
    poisson_upper,
    rate_interval,
)
from anomon_forensics.detection.triggers import (
    TriggerRule,
    cusum,
    cusum_naive,
    k_of_n,
    kth_largest,
)
from anomon_forensics.evaluation.metrics import alarm_onsets
from anomon_forensics.scoring.drive_pass import MonitorScores
from anomon_forensics.scoring.images import image_detail

INTERVAL_NS = 50_000_000  # 20 Hz


def nominal(rng: np.random.Generator, frames: int, phi: float = 0.8) -> np.ndarray:
    """A correlated nominal score: |AR(1)|, scaled like a deviation."""
    noise = rng.normal(size=frames)
    values = np.zeros(frames)
    for index in range(1, frames):
        values[index] = phi * values[index - 1] + noise[index]
    return np.abs(values) * 0.05


def test_cusum_closed_form_equals_the_recursion() -> None:
    rng = np.random.default_rng(0)
    score = rng.exponential(1.0, 5000)
    score[::37] = np.nan  # unscored frames add no evidence
    for gain in (1.0, 0.25):
        np.testing.assert_allclose(cusum(score, 1.3, gain), cusum_naive(score, 1.3, gain))
        for cap in (2.0, 8.0):
            capped = cusum(score, 1.3, gain, cap)
            np.testing.assert_allclose(capped, cusum_naive(score, 1.3, gain, cap))
            assert capped.max() <= cap


def test_cusum_alarms_at_once_on_a_large_deviation_and_soon_on_a_small_one() -> None:
    rule = TriggerRule("cusum", reference=0.1, level=5.0)
    score = np.full(100, 0.05)
    score[50] = 0.7  # 6 references over: over the level in one frame
    assert np.flatnonzero(rule.fires(score)).tolist() == [50, 51, 52]  # then it decays
    score = np.full(100, 0.05)
    score[40:] = 0.2  # one reference over per frame: five frames to the level
    fired = np.flatnonzero(rule.fires(score))
    assert fired[0] == 44
    assert rule.onset(score, 44) == 40


def test_a_cusum_alarm_ends_soon_after_its_fault_however_large() -> None:
    rule = TriggerRule("cusum", reference=0.1, level=5.0)
    score = np.full(200, 0.05)
    score[50:90] = 2.0  # 20 references: evidence far past the level
    fired = np.flatnonzero(rule.fires(score))
    assert fired[0] == 50
    # Held at twice the level, the evidence falls back under it 10 frames after the fault.
    assert fired[-1] == 89 + 10


def test_a_high_cusum_level_still_ends_its_alarm_within_its_hold_after_the_fault() -> None:
    # At 20 Hz, half a second of evidence is 10 frames' worth: held under 500 + 10, not 1000.
    rule = TriggerRule("cusum", reference=0.1, level=500.0, interval_ns=50_000_000)
    assert rule.cap == 510.0
    score = np.full(400, 0.05)  # half the reference: the evidence falls 0.5 a frame
    score[50:90] = 20.0
    fired = np.flatnonzero(rule.fires(score))
    assert fired[0] == 52
    assert fired[-1] == 89 + 20  # a second after the fault, not 20 s
    # The same span of time at twice the frame rate.
    fast = np.repeat(score, 2)
    fired_fast = np.flatnonzero(rule.at_interval(25_000_000).fires(fast))
    assert fired_fast[-1] == 2 * 90 - 1 + 40
    # A low level keeps its cap of twice the level.
    assert TriggerRule("cusum", 0.1, level=5.0, interval_ns=50_000_000).cap == 10.0


def test_kth_largest_agrees_with_counting_frames() -> None:
    rng = np.random.default_rng(1)
    score = rng.uniform(size=400)
    for k in (1, 3, 10):
        rule = TriggerRule("k-of-n", reference=0.7, k=k, n=10)
        counted = k_of_n(score > 0.7, k, 10)
        assert np.array_equal(rule.fires(score), counted)
        assert np.array_equal(kth_largest(score, k, 10) > 0.7, counted)


@pytest.mark.parametrize(
    ("k", "n", "calibrated", "analysed", "expected"),
    [
        (9, 10, 50, 50, (9, 10)),  # same rate
        (9, 10, 50, None, (9, 10)),  # analysis rate unknown
        (9, 10, None, 50, (9, 10)),  # old model file: interval not recorded
        (9, 10, 200, 50, (36, 40)),  # a 5 Hz window read at 20 Hz spans 40 frames
        (9, 10, 50, 200, (3, 3)),  # and a 20 Hz window read at 5 Hz spans 2.5, rounded
        (2, 10, 50, 200, (1, 3)),
    ],
)
def test_a_window_keeps_its_span_and_share_at_another_rate(
    k: int, n: int, calibrated: int | None, analysed: int | None, expected: tuple[int, int]
) -> None:
    rule = TriggerRule("k-of-n", 0.1, k=k, n=n, interval_ns=calibrated)
    scaled = rule.at_interval(analysed)
    assert (scaled.k, scaled.n) == expected


def test_cusum_gathers_evidence_at_the_same_rate_per_second_at_any_frame_rate() -> None:
    rule = TriggerRule("cusum", 0.1, 4.0, interval_ns=200_000_000)  # calibrated at 5 Hz
    slow = np.full(20, 0.2)  # 5 Hz: one reference over per frame
    fast = np.full(80, 0.2)  # the same 4 s at 20 Hz
    first_slow = np.flatnonzero(rule.fires(slow))[0]
    first_fast = np.flatnonzero(rule.at_interval(50_000_000).fires(fast))[0]
    assert (first_slow + 1) * 0.2 == pytest.approx((first_fast + 1) * 0.05)


def first_alarm(rule: TriggerRule, steady: float, frames: int) -> int | None:
    """The frame a steady score first raises ``rule``'s alarm within ``frames`` frames."""
    fired = np.flatnonzero(rule.fires(np.full(frames, steady)))
    return int(fired[0]) if fired.size else None


@pytest.mark.parametrize(
    "rule",
    [
        TriggerRule("cusum", 0.1, 4.0, interval_ns=INTERVAL_NS),
        TriggerRule("cusum", 11.5, 17.7, interval_ns=200_000_000).at_interval(INTERVAL_NS),
        TriggerRule("k-of-n", 0.3, k=4, n=10, interval_ns=INTERVAL_NS),
    ],
)
def test_the_steady_score_is_the_weakest_that_alarms_within_its_time(rule: TriggerRule) -> None:
    for frames in (1, 5, 20, 40):
        steady = rule.steady_score(frames)
        if not np.isfinite(steady):  # k-of-n: its k frames do not fit
            assert frames < rule.k
            assert first_alarm(rule, 1e9, frames) is None
            continue
        hit = first_alarm(rule, steady * (1 + 1e-9), frames)
        assert hit is not None
        assert hit < frames
        assert first_alarm(rule, steady * (1 - 1e-6), frames) is None
    # 20 frames of 50 ms: the same steady score within one second, said in words
    assert f"of {rule.steady_score(20):.3g} within 1 s" in rule.steady_text(INTERVAL_NS)


def test_a_k_of_n_rule_whose_k_frames_take_longer_sees_no_steady_score_that_soon() -> None:
    rule = TriggerRule("k-of-n", 0.3, k=30, n=40, interval_ns=INTERVAL_NS)
    assert rule.steady_score(20) == np.inf
    assert rule.steady_score(30) == 0.3


def test_gpd_fit_recovers_the_parameters() -> None:
    rng = np.random.default_rng(2)
    for shape, scale in ((0.0, 1.0), (0.3, 2.0), (-0.2, 1.0)):
        uniform = rng.uniform(size=20_000)
        if shape == 0:
            sample = -scale * np.log(uniform)
        else:
            sample = scale / shape * (uniform**-shape - 1)
        fitted_shape, fitted_scale = fit_gpd(sample)
        assert fitted_shape == pytest.approx(shape, abs=0.05)
        assert fitted_scale == pytest.approx(scale, rel=0.05)


def test_the_tail_extrapolates_a_known_rate() -> None:
    rng = np.random.default_rng(3)
    hours = 10.0
    peaks = rng.exponential(1.0, 2000)  # 200 episodes per hour, P(peak > x) = exp(-x)
    tail = fit_tail(peaks, hours)
    assert tail.rate(7.0) == pytest.approx(200 * np.exp(-7.0), rel=0.5)
    level = tail.level_for(0.5)
    assert tail.rate(level) == pytest.approx(0.5, rel=1e-6)
    assert level == pytest.approx(np.log(400), rel=0.1)


def test_a_tail_that_fits_as_bounded_is_extrapolated_as_exponential() -> None:
    """A few minutes of driving cannot tell a bounded tail from a light one: a bounded fit
    would set a rare level just above the highest peak seen."""
    rng = np.random.default_rng(5)
    shape, scale = -0.4, 1.0  # bounded: no excess above scale / 0.4 = 2.5
    peaks = scale / shape * (rng.uniform(size=60) ** -shape - 1)
    assert fit_gpd(peaks[peaks > np.quantile(peaks, 0.8)] - np.quantile(peaks, 0.8))[0] < 0
    tail = fit_tail(peaks, 0.1)
    assert tail.fitted
    assert tail.shape == 0.0
    excess = np.sort(peaks)[-tail.exceedances :] - tail.base
    assert tail.scale == pytest.approx(excess.mean())
    level = tail.level_for(0.25)
    assert level > peaks.max()
    assert tail.rate(level) == pytest.approx(0.25, rel=1e-6)


def test_the_scale_for_a_held_shape_is_the_likelihoods_maximum() -> None:
    rng = np.random.default_rng(7)
    excess = rng.pareto(3.0, 40) + 1e-3
    assert gpd_scale(excess, 0.0) == pytest.approx(excess.mean())
    for shape in (0.2, 0.6, 1.0):
        scale = gpd_scale(excess, shape)
        grid = scale * np.linspace(0.5, 1.5, 2001)  # the naive path: a fine grid around it
        values = [gpd_log_likelihood(excess, shape, s) for s in grid]
        assert scale == pytest.approx(grid[int(np.argmax(values))], rel=1e-3)


def test_cusum_candidates_share_the_shape_of_the_one_with_most_episodes() -> None:
    """Each reference's own shape rests on its ten largest episodes; the calibration would
    keep whichever happened to fit the lightest tail."""
    rng = np.random.default_rng(8)
    drives = [np.abs(rng.standard_t(2, 6000)) for _ in range(4)]  # heavy-tailed nominal scores
    hours = sum(d.size for d in drives) * INTERVAL_NS / 3.6e12
    candidates = alarm_rate._fit(drives, "cusum", 0.25, 0.0, INTERVAL_NS, 10)
    fitted = [c for c in candidates if c.tail.fitted]
    assert len(fitted) >= 2
    most = max(fitted, key=lambda c: (c.tail.peaks.size, -c.choice))
    own = fit_tail(episode_peaks(most.statistics, 0.0), hours)
    own_shapes = {fit_tail(episode_peaks(c.statistics, 0.0), hours).shape for c in fitted}
    assert len(own_shapes) > 1  # the references alone disagree
    for candidate in fitted:
        assert candidate.tail.shape == pytest.approx(own.shape)
        alone = fit_tail(episode_peaks(candidate.statistics, 0.0), hours).with_shape(own.shape)
        assert candidate.tail.scale == pytest.approx(alone.scale)
        assert candidate.rule.level == pytest.approx(max(1.0, alone.level_for(0.25)))
    (one,) = alarm_rate._fit(drives, "cusum", 0.25, 0.0, INTERVAL_NS, 10, most.choice)
    assert one.rule == most.rule  # one choice alone is fitted as among all of them


def test_poisson_upper_bound() -> None:
    assert poisson_upper(0, 0.05) == pytest.approx(-np.log(0.05), rel=1e-6)  # 3.0
    assert poisson_upper(5, 0.05) == pytest.approx(10.513, rel=1e-3)


def test_a_level_above_every_peak_is_not_called_safe() -> None:
    """Too few episodes to fit: the Poisson interval and median of the count over the level."""
    peaks = np.array([0.5, 1.0, 2.0])
    low, high = rate_interval([(peaks, 0.1)], 3.0)
    assert low == 0.0
    assert high == pytest.approx(poisson_upper(0, 0.05) / 0.1, rel=1e-6)  # 30 per hour
    assert fit_tail(peaks, 0.1).rate(3.0) == pytest.approx(np.log(2) / 0.1, rel=1e-6)
    low, high = rate_interval([(peaks, 0.1)], 0.7)  # two seen over it
    assert (low, high) == pytest.approx((0.3554 / 0.1, 6.2958 / 0.1), rel=1e-3)


def test_the_interval_widens_when_one_drive_holds_the_tail() -> None:
    """A drive's episodes come from one road: resampling whole drives shows how much the
    rate depends on which roads were driven."""
    rng = np.random.default_rng(15)
    spread = [(rng.exponential(1.0, 100), 0.25) for _ in range(4)]
    held = [(p.copy(), h) for p, h in spread]
    held[0] = (np.concatenate([held[0][0], rng.uniform(6.0, 9.0, 20)]), 0.25)
    even = [(np.concatenate([p, rng.uniform(6.0, 9.0, 5)]), h) for p, h in spread]
    low_held, high_held = rate_interval(held, 6.0)
    low_even, high_even = rate_interval(even, 6.0)
    assert high_held - low_held > 1.5 * (high_even - low_even)


def test_held_out_alarms_too_many_for_the_tail_contradict_it() -> None:
    assert contradicts(0.25, 1, 8.0)  # 0.033 expected in 8 min: one is seen 3 % of the time
    assert not contradicts(2.0, 3, 60.0)  # 2 expected in an hour: three is ordinary
    assert not contradicts(0.25, 0, 8.0)


def test_drives_left_out_that_alarm_raise_the_expected_rate() -> None:
    """A tail fitted on four drives promises the target; each drive left out in turn shows a
    burst the other three never held: the estimate moves from the tail's towards what the
    drives left out raised, as ``held_out.updated_rate`` combines them."""
    rng = np.random.default_rng(6)
    drives = [nominal(rng, 2_400) for _ in range(4)]  # 8 min at 20 Hz
    drives[1][1_000:1_010] = 3.0  # one drive's burst, far over anything else
    drives[3][500:505] = 2.0
    result = calibrate_channel(drives, INTERVAL_NS, 0.25)
    estimate = result.estimate
    assert estimate.leave_one_out_alarms is not None
    assert estimate.leave_one_out_alarms >= 1
    tail_rate = estimate.tail_per_hour  # at most the target: no level under the burst
    assert tail_rate is not None
    assert 0 < tail_rate <= 0.25 * (1 + 1e-6)
    held_out_rate = estimate.leave_one_out_per_hour
    assert held_out_rate is not None
    assert tail_rate < estimate.per_hour < held_out_rate
    assert estimate.low <= estimate.per_hour <= estimate.high
    assert "updated by the" in estimate.sentence()
    # An hour of nominal driving for 2 per hour: the drives left out agree with the tail.
    calm = calibrate_channel([nominal(rng, 12_000) for _ in range(6)], INTERVAL_NS, 2.0)
    assert calm.estimate.tail_per_hour == pytest.approx(2.0, rel=1e-6)
    assert calm.estimate.per_hour == pytest.approx(2.0, rel=0.3)


def test_held_out_minutes_are_weighed_by_their_rules_levels() -> None:
    """A rule set lower than the calibrated one alarms more often: by the tail, as many times
    as its rate over the calibrated level's; the weight is 1 where the tail cannot tell."""
    rng = np.random.default_rng(8)
    statistics = [cusum(nominal(rng, 12_000), 0.1) for _ in range(6)]
    tail = fit_tail(episode_peaks(statistics, 0.0), 6 * 12_000 * INTERVAL_NS / 3.6e12)
    assert tail.fitted
    level = tail.level_for(1.0)
    assert alarm_rate.level_weight(tail, level, level) == pytest.approx(1.0)
    lower = alarm_rate.level_weight(tail, level, 0.8 * level)
    assert lower == pytest.approx(tail.rate(0.8 * level) / tail.rate(level))
    assert lower > 1.0 > alarm_rate.level_weight(tail, level, 1.2 * level)
    few = fit_tail(np.array([1.0, 2.0, 3.0]), 0.1)  # too few episodes for a tail
    assert alarm_rate.level_weight(few, 4.0, 40.0) == 1.0  # above all seen, either way
    assert alarm_rate.level_weight(replace(tail, hours=0.0), level, level / 2) == 1.0


def test_a_burst_left_out_counts_over_the_minutes_of_the_calibrated_rule(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The drive holding the largest burst, left out, leaves a rule set under it; its alarm is
    counted over more minutes than the drive's own, and moves the estimate less than unweighed."""
    rng = np.random.default_rng(6)
    drives = [nominal(rng, 2_400) for _ in range(4)]
    drives[1][1_000:1_010] = 3.0
    drives[3][500:505] = 2.0
    estimate = calibrate_channel(drives, INTERVAL_NS, 0.25).estimate
    assert estimate.leave_one_out_alarms
    assert estimate.leave_one_out_minutes
    exposure = estimate.leave_one_out_exposure_minutes
    assert exposure is not None
    assert exposure > estimate.leave_one_out_minutes
    monkeypatch.setattr(alarm_rate, "level_weight", lambda tail, level, own: 1.0)
    unweighed = calibrate_channel(drives, INTERVAL_NS, 0.25).estimate
    assert unweighed.leave_one_out_exposure_minutes == pytest.approx(
        unweighed.leave_one_out_minutes
    )
    assert unweighed.leave_one_out_alarms == estimate.leave_one_out_alarms
    assert estimate.tail_per_hour == unweighed.tail_per_hour
    assert estimate.tail_per_hour < estimate.per_hour < unweighed.per_hour


def test_episodes_never_span_two_drives() -> None:
    first, second = np.zeros(10), np.zeros(10)
    first[-2:] = [1.0, 2.0]
    second[:2] = [3.0, 1.0]
    assert episode_peaks([first, second], 0.0).tolist() == [2.0, 3.0]
    assert episode_peaks([np.concatenate([first, second])], 0.0).tolist() == [3.0]


@pytest.mark.parametrize("rule", ["cusum", "k-of-n"])
def test_calibrated_rate_holds_on_unseen_nominal_driving(rule: str) -> None:
    rng = np.random.default_rng(4)
    calibration = [nominal(rng, 12_000) for _ in range(6)]  # one hour, in six drives
    result = calibrate_channel(calibration, INTERVAL_NS, 2.0, rule=rule)
    unseen = [nominal(rng, 72_000) for _ in range(4)]  # four hours
    measured = sum(alarm_onsets(result.rule.fires(d)) for d in unseen) / 4
    estimate = result.estimate
    assert estimate.tail_per_hour == pytest.approx(2.0, rel=0.05)  # the level is the target's
    # The drives left out update the tail's figure towards what they raised.
    held_out = estimate.leave_one_out_per_hour
    assert held_out is not None
    assert min(2.0, held_out) <= estimate.per_hour <= max(2.0, held_out)
    assert estimate.low <= measured <= estimate.high
    assert 0.5 <= measured <= 6.0  # within a factor of 3 of the target, on unseen drives
    assert result.estimate.minutes == pytest.approx(60.0)
    assert result.estimate.leave_one_out_alarms is not None


def test_too_little_data_is_said_plainly() -> None:
    rng = np.random.default_rng(5)
    result = calibrate_channel([nominal(rng, 600)], INTERVAL_NS, 0.1)  # 30 s for 1 in 10 hours
    assert not result.estimate.supported
    assert "cannot support 0.1 false alarm(s) per hour" in result.estimate.note


def test_no_reference_under_the_floor() -> None:
    rng = np.random.default_rng(6)
    drives = [nominal(rng, 4000) * 0.01 for _ in range(3)]  # far finer than the grid
    for rule in ("cusum", "k-of-n"):
        result = calibrate_channel(drives, INTERVAL_NS, 1.0, rule=rule, floor=0.05)
        assert result.rule.reference >= 0.05


def test_sensor_score_flags_a_frozen_and_a_flat_curve() -> None:
    rng = np.random.default_rng(7)
    grid = np.linspace(-1, 1, 15)
    centres = np.cumsum(rng.normal(0, 0.05, 600)).clip(-0.8, 0.8)
    curves = (grid[None, :] - centres[:, None]) ** 2 + rng.uniform(0, 0.02, (600, 1))
    norm = fit_norm([curves[:400]])
    test = curves[400:].copy()
    test[50:80] = test[49]  # frozen: the same curve again and again
    test[120:150] = 0.3  # flat: the image says nothing about the command
    score = norm.score(test)
    nominal_high = np.nanmax(norm.score(curves[:400]))
    assert score[51:80].min() > nominal_high
    assert score[121:150].min() > nominal_high
    features = curve_features(test)
    assert features.shape == (200, 4)
    assert np.isnan(features[:, 3]).all()  # no image detail given
    again = SensorNorm.from_dict(norm.as_dict())
    np.testing.assert_array_equal(again.score(test), score)


def _camera_curves(rng: np.random.Generator, frames: int) -> np.ndarray:
    """``(frames, 15)`` curves of a 30 Hz camera that now and then delivers a frame twice
    (one frame in seven), as some camera drivers do: the curve repeats for one frame."""
    grid = np.linspace(-1, 1, 15)
    centres = np.cumsum(rng.normal(0, 0.02, frames)).clip(-0.8, 0.8)
    curves = (grid[None, :] - centres[:, None]) ** 2 + rng.uniform(0, 0.02, (frames, 1))
    repeated = np.arange(7, frames, 7)
    curves[repeated] = curves[repeated - 1]
    return curves


def test_the_curve_change_is_taken_over_a_span_of_time() -> None:
    step = 33_333_333  # a 30 Hz camera
    assert change_lag(0.2, step) == 6
    assert change_lag(0.2, 100_000_000) == 2  # 10 Hz
    assert change_lag(0.2, 400_000_000) == 1  # a step longer than the span: the next one
    assert change_lag(None, step) == 1  # files calibrated before the span
    assert change_lag(0.2, 0) == 1  # a drive whose frames share one stamp
    rng = np.random.default_rng(13)
    drives = [_camera_curves(rng, 900) for _ in range(3)]
    spanned = fit_norm(drives, None, step)
    assert spanned.change_span_s == pytest.approx(0.2)
    assert spanned.lag(step) == 6
    assert spanned.lag(step, 6) == 6  # a monitor stepping every 6 frames: one of its steps
    unseen = _camera_curves(rng, 300)
    unseen[150:] = unseen[149]  # then the camera freezes
    # A frame delivered twice is no frozen camera over 0.2 s; frozen that long, it is.
    score = spanned.score(unseen, spanned.lag(step))
    assert np.nanmax(score[:150]) < 5.0
    assert score[150 + 6 :].min() > 2.5 * np.nanmax(score[:150])
    # Over one step, as before the span, every repeated frame changes as little as a frozen
    # camera: one in seven nominal frames widens the norm until the freeze scores no higher.
    stepwise = fit_norm(drives)
    assert stepwise.change_span_s is None
    assert stepwise.lag(step) == 1
    before = stepwise.score(unseen)
    assert before[150 + 6 :].min() <= before[np.arange(7, 150, 7)].max() + 1e-9
    # The span is kept in the model file; a file without it scores the change over one step.
    assert SensorNorm.from_dict(spanned.as_dict()).change_span_s == pytest.approx(0.2)
    assert "change_span_s" not in stepwise.as_dict()
    crossed = cross_fitted_scores(drives, None, step)
    others = replace(spanned, centre=fit_norm(drives[1:], None, step).centre)
    np.testing.assert_array_equal(crossed[0], others.score(drives[0], 6))


def test_image_detail_is_the_mean_neighbour_difference() -> None:
    grey = np.array([[0, 3], [6, 9]], dtype=np.uint8)
    image = np.repeat(grey[None, :, :, None], 3, axis=3)  # (1, 2, 2, 3)
    # across: |3 - 0| and |9 - 6|; down: |6 - 0| and |9 - 3|
    assert image_detail(image).tolist() == [4.5]


def test_the_detail_feature_flags_a_noisy_camera_the_curves_miss() -> None:
    rng = np.random.default_rng(11)
    curves = [_bowls(rng, 400, 0.1) for _ in range(3)]
    details = [6.0 * np.exp(rng.normal(0, 0.1, 400)) for _ in range(3)]
    norm = fit_norm(curves, details)
    assert norm.centre.size == 4
    test_curves = _bowls(rng, 100, 0.1)  # the curves look nominal throughout
    test_detail = 6.0 * np.exp(rng.normal(0, 0.1, 100))
    test_detail[20:40] *= 4.0  # pixel noise
    test_detail[60:80] *= 0.2  # dusk or fog: less detail is no sensor fault by itself
    test_detail[85:95] = 0.0  # a blank frame (black, white, covered): a fault
    score = norm.score(test_curves, 1, test_detail)
    nominal_high = max(np.nanmax(norm.score(c, 1, d)) for c, d in zip(curves, details, strict=True))
    assert score[20:40].min() > 1.5 * nominal_high
    assert score[85:95].min() > 10 * nominal_high
    assert np.nanmax(np.delete(score, np.r_[20:40, 85:95])) < 1.5 * nominal_high
    # Blank frames among the nominal ones do not move the norm: they are no nominal detail.
    blanked = [d.copy() for d in details]
    blanked[1][100:130] = 0.0
    without = [d.copy() for d in details]
    without[1][100:130] = np.nan
    for field in ("floor", "centre", "scale"):
        np.testing.assert_array_equal(
            getattr(fit_norm(curves, blanked), field), getattr(fit_norm(curves, without), field)
        )
    # A norm from before the detail feature reads the curves only, detail given or not.
    old = fit_norm(curves)
    assert old.centre.size == 3
    np.testing.assert_array_equal(old.score(test_curves, 1, test_detail), old.score(test_curves))
    crossed = cross_fitted_scores(curves, details)
    others = SensorNorm(norm.floor, fit_norm(curves[1:], details[1:]).centre, norm.scale)
    np.testing.assert_array_equal(crossed[0], others.score(curves[0], 1, details[0]))


def test_a_sensor_norm_says_where_its_detail_is_measured() -> None:
    """New calibrations read the detail at the camera's size; a file calibrated before that
    keeps reading the monitor's input image, as it was calibrated on."""
    rng = np.random.default_rng(12)
    curves = [_bowls(rng, 200, 0.1) for _ in range(2)]
    stored = fit_norm(curves, [np.full(200, 6.0), np.full(200, 7.0)]).as_dict()
    assert stored["detail_at"] == "camera"
    legacy = {k: v for k, v in stored.items() if k != "detail_at"}
    assert SensorNorm.from_dict(stored).detail_at == "camera"
    assert SensorNorm.from_dict(legacy).detail_at == "input"
    frames = curves[0].shape[0]
    on_input, at_camera = np.full(frames, 2.0), np.full(frames, 20.0)

    def scores(norm: dict[str, object]) -> MonitorScores:
        return MonitorScores(
            "cfam",
            np.linspace(-1, 1, 15),
            curves[0].astype(np.float32),
            np.zeros(frames),
            np.zeros(frames),
            on_input,
            at_camera,
            {"detection": {"sensor": {"norm": norm}}},
        )

    assert sensor_detail(scores(stored)) is at_camera
    assert sensor_detail(scores(legacy)) is on_input


def _bowls(rng: np.random.Generator, frames: int, level: float) -> np.ndarray:
    """``(frames, 15)`` nominal-looking curves whose best fit sits at ``level``."""
    grid = np.linspace(-1, 1, 15)
    centres = rng.normal(0, 0.3, (frames, 1))
    return level * np.exp(rng.normal(0, 0.05, (frames, 1))) + (grid[None, :] - centres) ** 2


def test_the_sensor_scale_counts_how_far_drives_differ() -> None:
    rng = np.random.default_rng(9)
    alike = [_bowls(rng, 500, 0.1) for _ in range(4)]
    apart = [_bowls(rng, 500, level) for level in (0.05, 0.1, 0.2, 0.4)]
    within = fit_norm(alike).scale[0]
    # The best fit's log moves by log 2 from drive to drive: the 90 % upper bound of its
    # standard deviation from four drives (three degrees of freedom) is added.
    between = np.std(np.log([0.05, 0.1, 0.2, 0.4]), ddof=1) * np.sqrt(3 / 0.5844)
    assert fit_norm(apart).scale[0] == pytest.approx(np.hypot(within, between), rel=0.15)


def test_the_between_drive_bound_follows_the_chi_square_quantiles() -> None:
    centres = np.array([[0.0], [1.0], [2.0]])
    assert between_drive_spread(centres)[0] == pytest.approx(1.0 * np.sqrt(2 / 0.2107))
    assert between_drive_spread(centres[:1]).tolist() == [0.0]
    # Past the table, the approximation joins it smoothly: the factor shrinks towards one.
    many = np.arange(40.0)[:, None]
    factor = between_drive_spread(many)[0] / np.std(many, ddof=1)
    assert 1.0 < factor < np.sqrt(10 / 4.8652)


def test_cross_fitted_scores_score_each_drive_by_the_others() -> None:
    rng = np.random.default_rng(10)
    drives = [_bowls(rng, 300, level) for level in (0.1, 0.1, 0.1, 0.3)]
    scores = cross_fitted_scores(drives)
    whole = fit_norm(drives)
    for i, curve in enumerate(drives):
        centre = fit_norm([c for j, c in enumerate(drives) if j != i]).centre
        others = SensorNorm(whole.floor, centre, whole.scale)
        np.testing.assert_array_equal(scores[i], others.score(curve))
    # The odd drive looks worse to the others than to a norm that has seen it.
    assert np.nanmedian(scores[3]) > np.nanmedian(fit_norm(drives).score(drives[3]))
    single = cross_fitted_scores(drives[:1])
    np.testing.assert_array_equal(single[0], fit_norm(drives[:1]).score(drives[0]))


def test_a_monitor_section_round_trips_through_the_model_record() -> None:
    rng = np.random.default_rng(8)
    deviations = [nominal(rng, 3000) for _ in range(3)]
    grid = np.linspace(-1, 1, 15)
    curves = [(grid[None, :] - rng.normal(0, 0.3, (3000, 1))) ** 2 for _ in range(3)]
    section = calibrate_monitor(deviations, curves, INTERVAL_NS, 1.0, floor=0.01)
    record = {"detection": section, **legacy_fields(section)}
    cusum_rule = stored_rule(record)
    assert cusum_rule is not None
    assert cusum_rule.rule == "cusum"
    kofn = stored_rule(record, rule="k-of-n")
    assert kofn is not None
    assert record["threshold"] == kofn.reference
    assert record["window"] == {"k": kofn.k, "n": kofn.n, "interval_ns": INTERVAL_NS}
    sensor = stored_rule(record, "sensor")
    assert sensor is not None
    targets = [
        section[c]["cusum"]["false_alarms"]["target_per_hour"] for c in ("deviation", "sensor")
    ]
    # Half the analysis's budget for this monitor, shared by its channels.
    assert sum(targets) == pytest.approx(0.5)
    legacy = stored_rule({"threshold": 0.2, "window": {"k": 3, "n": 10}})
    assert legacy == TriggerRule("k-of-n", 0.2, 0.0, 3, 10, None)


def _heavy_tailed(rng: np.random.Generator, frames: int) -> np.ndarray:
    """Small deviations with rare long excursions (a monitor unsure in sharp bends): a
    low CUSUM reference gathers huge nominal evidence there."""
    score = np.abs(rng.normal(0.0, 0.005, frames))
    for start in rng.choice(frames - 40, 4, replace=False):
        score[start : start + 30] += rng.uniform(0.05, 0.15)
    return score


def test_a_rule_no_fault_can_set_off_is_not_chosen() -> None:
    rng = np.random.default_rng(11)
    drives = [_heavy_tailed(rng, 2400) for _ in range(4)]  # 8 min at 20 Hz
    unbounded = calibrate_channel(drives, INTERVAL_NS, 0.25)
    reach = 0.25  # no deviation of a fault exceeds the candidate grid's span
    bounded = calibrate_channel(drives, INTERVAL_NS, 0.25, reach=reach)
    assert bounded.sensitivity <= reach
    assert bounded.sensitivity <= unbounded.sensitivity
    # a fault at the reach, held for a second, alarms
    fault = np.concatenate([np.abs(rng.normal(0, 0.005, 200)), np.full(20, reach)])
    assert bounded.rule.fires(fault)[-1]


def test_a_channel_that_cannot_reach_its_level_says_so() -> None:
    rng = np.random.default_rng(12)
    drives = [_heavy_tailed(rng, 2400) for _ in range(4)]
    result = calibrate_channel(drives, INTERVAL_NS, 0.25, reach=0.01)
    assert result.sensitivity > 0.01
    assert not result.estimate.supported
    assert "can be set off by a fault" in result.estimate.note


def test_a_rule_that_needs_more_than_its_faults_give_is_kept_but_noted() -> None:
    rng = np.random.default_rng(13)
    drives = [_heavy_tailed(rng, 2400) for _ in range(4)]
    plain = calibrate_channel(drives, INTERVAL_NS, 0.25)
    beyond = calibrate_channel(drives, INTERVAL_NS, 0.25, fault_score=plain.sensitivity / 2)
    # the same rule and estimate: the note only tells what it can miss
    assert beyond.rule == plain.rule
    assert beyond.estimate.per_hour == plain.estimate.per_hour
    assert not beyond.estimate.supported
    assert f"persistent score of {plain.sensitivity:.3g}" in beyond.estimate.note
    assert "can be missed" in beyond.estimate.note
    within = calibrate_channel(drives, INTERVAL_NS, 0.25, fault_score=plain.sensitivity * 2)
    assert within.estimate.note == plain.estimate.note
    assert within.estimate.supported == plain.estimate.supported


def test_the_sensor_channel_is_checked_against_what_camera_faults_give(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(8)
    deviations = [nominal(rng, 3000) for _ in range(3)]
    grid = np.linspace(-1, 1, 15)
    curves = [(grid[None, :] - rng.normal(0, 0.3, (3000, 1))) ** 2 for _ in range(3)]

    def sensor_notes(fault_score: float) -> list[str]:
        monkeypatch.setattr(calibration, "SENSOR_FAULT_SCORE", fault_score)
        section = calibrate_monitor(deviations, curves, INTERVAL_NS, 1.0, floor=0.01)
        return [section["sensor"][r]["false_alarms"]["note"] for r in ("cusum", "k-of-n")]

    # Camera faults giving less than any rule needs: both rules say they can miss them.
    assert all("can be missed" in note for note in sensor_notes(1e-3))
    assert not any("can be missed" in note for note in sensor_notes(1e9))


def test_a_rule_no_persistent_score_sets_off_in_time_is_noted_in_words(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(15)
    drives = [_heavy_tailed(rng, 2400) for _ in range(4)]
    monkeypatch.setattr(alarm_rate, "_sensitivity", lambda rule, frames: np.inf)
    result = calibrate_channel(drives, INTERVAL_NS, 0.25, fault_score=10.0)
    assert "needs more than any persistent score, such as the 10 " in result.estimate.note
    assert "inf" not in result.estimate.note


def test_a_tail_heavier_than_the_cap_is_extrapolated_at_the_cap() -> None:
    """A few long episodes fit a shape of 1 or more, and a level extrapolated at it lies far
    beyond anything a fault reaches; the tail is extrapolated at the cap instead."""
    rng = np.random.default_rng(11)
    peaks = rng.uniform(size=400) ** -1.2 - 1.0  # a GPD of shape 1.2
    unbounded = fit_gpd(np.sort(peaks)[-80:] - np.sort(peaks)[-81])
    assert unbounded[0] == pytest.approx(SHAPE_RANGE[1])  # the fit itself stops at the cap
    tail = fit_tail(peaks, 200.0)  # over 200 hours the level lies among the peaks seen
    assert tail.shape == pytest.approx(SHAPE_RANGE[1]) == pytest.approx(0.5)
    assert tail.rate(tail.level_for(0.25)) == pytest.approx(0.25, rel=1e-6)


def test_no_level_lies_under_a_peak_the_driving_exceeds_too_often() -> None:
    """A shape lent by another candidate can put the level for a rare rate under peaks that
    the calibration's own minutes hold: those minutes would contradict the target."""
    rng = np.random.default_rng(12)
    peaks = rng.uniform(size=60) ** -0.5 - 1.0  # heavy: a lent exponential shape is too light
    hours = 8 / 60
    light = fit_tail(peaks, hours).with_shape(0.0)
    extrapolated = light.base + light.scale * np.log(light.exceedances / hours / 0.25)
    assert extrapolated < peaks.max()  # the lent shape alone would alarm on this driving
    level = light.level_for(0.25)  # 0.25 per hour allows none of 8 minutes' peaks
    assert level > peaks.max()
    assert level == pytest.approx(peaks.max())
    assert int(np.count_nonzero(peaks >= level)) == 0
    # Over 8 hours 0.25 per hour is twice in the driving seen: the tail interpolates.
    many = fit_tail(peaks, 8.0).with_shape(0.0)
    inside = many.base + many.scale * np.log(many.exceedances / 8.0 / 0.25)
    assert many.level_for(0.25) == pytest.approx(inside)
