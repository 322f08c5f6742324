from __future__ import annotations

import numpy as np
import pytest

from anomon_forensics.detect import calibrate, quiet_threshold, trigger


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
