"""CFAM's deviation on the nominal commands' scale: the blurred distribution, the cross-fitted
calibration scores, the stored scale and the channel that triggers on it."""

from __future__ import annotations

import numpy as np
import pytest

from anomon_forensics.calibration import describe
from anomon_forensics.detection.calibrate import (
    SCALED_FLOOR,
    calibrate_monitor,
    stored_command_scale,
)
from anomon_forensics.detection.channels import DetectionOptions, deviation_channel
from anomon_forensics.detection.command_scale import (
    SAMPLES,
    CommandScale,
    cross_fitted_deviations,
    fit_scale,
)
from anomon_forensics.scoring.drive_pass import MonitorScores

INTERVAL_NS = 50_000_000


def naive_share_below(commands: np.ndarray, x: float, step: float) -> float:
    """Each command spread evenly over ``command +- step``: the share of that mass below x."""
    samples = np.quantile(commands, np.linspace(0, 1, SAMPLES))
    return float(np.clip((x - samples + step) / (2 * step), 0, 1).mean())


def test_the_scale_is_the_blurred_share_of_nominal_commands_below() -> None:
    rng = np.random.default_rng(3)
    commands = np.concatenate([rng.normal(0, 0.05, 4000), rng.uniform(-3, 3, 400)])
    scale = fit_scale([commands[:2000], commands[2000:]], 0.2)
    points = np.array([-4.0, -2.5, -0.15, 0.0, 0.03, 0.4, 2.9, 4.0])
    expected = [naive_share_below(commands, x, 0.2) for x in points]
    np.testing.assert_allclose(scale.share_below(points), expected, atol=1e-9)
    assert scale.share_below(np.array([-1e9]))[0] == 0.0
    assert scale.share_below(np.array([1e9]))[0] == 1.0
    assert np.isnan(scale.share_below(np.array([np.nan]))[0])
    assert (np.diff(scale.share_below(np.linspace(-5, 5, 500))) >= 0).all()


def test_a_point_mass_is_spread_over_one_step_either_way() -> None:
    scale = fit_scale([np.zeros(100)], 0.5)
    np.testing.assert_allclose(
        scale.share_below(np.array([-0.5, -0.25, 0.0, 0.25, 0.5])), [0, 0.25, 0.5, 0.75, 1]
    )


def test_a_bend_counts_less_than_as_many_units_across_straight_ahead() -> None:
    rng = np.random.default_rng(4)
    # Mostly near straight ahead, a few sharp bends: as a controller drives.
    commands = np.concatenate([rng.normal(0, 0.3, 9000), rng.normal(4, 0.5, 300)])
    scale = fit_scale([commands], 0.1)
    in_bend = scale.deviation(np.array([5.0]), np.array([4.0]))[0]
    across_straight = scale.deviation(np.array([-0.5]), np.array([0.5]))[0]
    assert in_bend < 0.03 < 0.8 < across_straight
    # Symmetric and bounded by the whole distribution.
    assert scale.deviation(np.array([4.0]), np.array([5.0]))[0] == pytest.approx(in_bend)
    assert 0 <= scale.deviation(np.array([-100.0]), np.array([100.0]))[0] <= 1


def test_each_calibration_drive_is_measured_on_the_others_scale() -> None:
    rng = np.random.default_rng(5)
    recorded = [rng.normal(0, 1 + i, 300) for i in range(3)]
    best = [r + rng.normal(0, 0.1, r.size) for r in recorded]
    found = cross_fitted_deviations(recorded, best, 0.05)
    for i in range(3):
        others = fit_scale([r for j, r in enumerate(recorded) if j != i], 0.05)
        np.testing.assert_allclose(found[i], others.deviation(recorded[i], best[i]))
    alone = cross_fitted_deviations(recorded[:1], best[:1], 0.05)
    np.testing.assert_allclose(
        alone[0], fit_scale(recorded[:1], 0.05).deviation(*recorded[:1], *best[:1])
    )


def test_the_scale_round_trips_through_the_model_file() -> None:
    scale = fit_scale([np.linspace(-1, 1, 50)], 0.1)
    again = CommandScale.from_dict(scale.as_dict())
    np.testing.assert_array_equal(again.knots, scale.knots)
    np.testing.assert_array_equal(again.levels, scale.levels)


def drives(rng: np.random.Generator) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
    recorded = [
        np.sin(np.linspace(0, 6, 1200) + i) * 2 + rng.normal(0, 0.05, 1200) for i in range(4)
    ]
    best = [r + rng.normal(0, 0.1, r.size) for r in recorded]
    return recorded, best, [np.abs(r - b) for r, b in zip(recorded, best, strict=True)]


def scaled_section(
    recorded: list[np.ndarray], best: list[np.ndarray], deviations: list[np.ndarray]
) -> dict:  # type: ignore[type-arg]
    """The detection section calibrated on these drives' commands, one grid step 0.3."""
    commands = list(zip(recorded, best, strict=True))
    return calibrate_monitor(deviations, None, INTERVAL_NS, 1.0, floor=0.3, commands=commands)


def test_calibration_with_commands_stores_the_scale_and_sets_the_rule_on_it() -> None:
    recorded, best, deviations = drives(np.random.default_rng(6))
    section = scaled_section(recorded, best, deviations)
    scale = stored_command_scale({"detection": section})
    assert scale is not None
    np.testing.assert_allclose(scale.levels, fit_scale(recorded, 0.3).levels)
    assert scale.lead == fit_scale(recorded, 0.3, INTERVAL_NS).lead  # fitted at the frame rate
    expected = calibrate_monitor(
        cross_fitted_deviations(recorded, best, 0.3, INTERVAL_NS),
        None,
        INTERVAL_NS,
        1.0,
        floor=SCALED_FLOOR,
        reach=1.0,
    )
    assert section["deviation"] == expected["deviation"]
    plain = calibrate_monitor(deviations, None, INTERVAL_NS, 1.0, floor=0.3)
    assert "command_scale" not in plain
    assert stored_command_scale({"detection": plain}) is None


def scores(model: dict, recorded: np.ndarray, best: np.ndarray) -> MonitorScores:
    frames = recorded.size
    deviation = np.abs(recorded - best)
    deviation[:3] = np.nan  # frames the monitor did not score
    return MonitorScores(
        "cfam",
        np.linspace(-3, 3, 7),
        np.zeros((frames, 7), dtype=np.float32),
        best,
        deviation,
        np.full(frames, np.nan),
        np.full(frames, np.nan),
        model,
    )


def test_the_channel_triggers_on_the_scaled_deviation_where_the_model_has_a_scale() -> None:
    recorded, best, deviations = drives(np.random.default_rng(7))
    section = scaled_section(recorded, best, deviations)
    steering = recorded[0].copy()
    guess = best[0].copy()
    guess[600:640] = 0.0  # the curve's minimum says straight ahead where the drive turned
    scaled = deviation_channel(
        scores({"detection": section}, steering, guess), DetectionOptions(), INTERVAL_NS, steering
    )
    scale = stored_command_scale({"detection": section})
    assert scale is not None
    np.testing.assert_allclose(scaled.score[3:], scale.deviation(steering, guess, INTERVAL_NS)[3:])
    assert np.isnan(scaled.score[:3]).all()
    in_units = np.abs(steering - guess)
    in_units[:3] = np.nan
    np.testing.assert_array_equal(scaled.deviation, in_units)  # frames.csv keeps the units
    assert (scaled.anomalous == (np.nan_to_num(scaled.score) > scaled.threshold)).all()
    assert scaled.threshold < 1.0  # a share of nominal commands
    assert scaled.score_unit == "share-of-nominal-commands"  # as summary.json names it
    plain = {"detection": calibrate_monitor(deviations, None, INTERVAL_NS, 1.0, floor=0.3)}
    unscaled = deviation_channel(
        scores(plain, steering, guess), DetectionOptions(), INTERVAL_NS, steering
    )
    assert unscaled.scaled is None
    assert unscaled.score_unit == "steering"
    np.testing.assert_array_equal(unscaled.score, unscaled.deviation)


def test_calibrate_says_the_deviation_rule_is_on_the_command_scale() -> None:
    recorded, best, deviations = drives(np.random.default_rng(8))
    section = scaled_section(recorded, best, deviations)
    scaled = describe({"detection": section})
    assert scaled[0].startswith("deviation: CUSUM")
    assert "(a share of nominal commands)" in scaled[0]
    # what alarms within a second is the sensitivity the rule was chosen by
    within_1s = section["deviation"]["cusum"]["sensitivity"]
    assert f"alarms on a steady score of {within_1s:.3g} within 1 s, of " in scaled[0]
    plain = calibrate_monitor(deviations, None, INTERVAL_NS, 1.0, floor=0.3)
    assert "share of nominal commands" not in describe({"detection": plain})[0]
    # in steering units, set against the span of the monitor's candidates
    steering = {"low": -0.3, "high": 0.3, "grid_size": 15}
    in_units = describe({"detection": plain, "steering": steering})[0]
    assert "(steering units; the candidates span 0.6), alarms on a steady score of" in in_units
