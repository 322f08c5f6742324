from __future__ import annotations

import numpy as np
import pytest

from anomon_forensics.detect import calibrate, quiet_threshold, trigger, window_at


def test_isolated_outliers_keep_the_quantile_and_a_small_k() -> None:
    deviation = np.full(1000, 0.1)
    deviation[::100] = 1.0  # 1 % isolated outliers
    calibration = calibrate(deviation, false_alarm_rate=0.02, n=10)
    assert calibration.threshold == pytest.approx(0.1)
    assert calibration.k == 2  # one outlier per window at most
    anomalous = deviation > calibration.threshold
    assert not trigger(anomalous, calibration.k, calibration.n).any()


def test_a_long_nominal_run_over_the_quantile_raises_the_threshold() -> None:
    rng = np.random.default_rng(0)
    deviation = rng.uniform(0.0, 0.1, 2000)
    deviation[500:530] = np.linspace(0.5, 0.8, 30)  # one long excursion in nominal driving
    calibration = calibrate(deviation, false_alarm_rate=0.01, n=10)
    assert calibration.k == 10
    # The lowest threshold at which no 10 frames in a row exceed it: the excursion's 21st value.
    assert calibration.threshold == pytest.approx(deviation[520])
    assert calibration.threshold == quiet_threshold(deviation, 10)
    assert not trigger(deviation > calibration.threshold, 10, 10).any()
    assert trigger(deviation > calibration.threshold - 1e-9, 10, 10).any()


def test_a_window_never_spans_two_drives() -> None:
    # Each drive ends (or starts) with a short burst; joined, the two bursts would make one run.
    first = np.zeros(100)
    first[-3:] = 1.0
    second = np.zeros(100)
    second[:3] = 1.0
    per_drive = calibrate([first, second], false_alarm_rate=0.05, n=10)
    joined = calibrate(np.concatenate([first, second]), false_alarm_rate=0.05, n=10)
    assert per_drive.threshold == joined.threshold == 0.0
    assert per_drive.k == 4  # three in a row inside one drive
    assert joined.k == 7  # six in a row across the seam
    assert per_drive.frames == 200
    assert per_drive.anomalous_fraction == pytest.approx(0.03)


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
def test_window_at_keeps_the_span_and_the_share(
    k: int, n: int, calibrated: int | None, analysed: int | None, expected: tuple[int, int]
) -> None:
    assert window_at(k, n, calibrated, analysed) == expected


def test_no_threshold_under_the_floor() -> None:
    deviation = np.linspace(0.0, 0.01, 500)  # a model far finer than its candidate grid
    calibration = calibrate(deviation, false_alarm_rate=0.01, n=10, floor=0.05)
    assert calibration.threshold == 0.05
    assert calibration.k == 2  # nothing over it
    assert calibration.anomalous_fraction == 0.0
