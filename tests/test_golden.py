"""No behaviour change: the stored golden drive, analysed with the stored tiny monitors, gives
the stored ``summary.json`` and ``frames.csv`` (``tests/fixtures/make_golden.py``)."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import pandas as pd
from conftest import assert_nested_close, assert_valid_summary
from make_golden import GOLDEN, analyze_golden


def test_the_golden_analysis_is_unchanged(tmp_path: Path) -> None:
    summary, frames = analyze_golden(tmp_path / "report")
    assert_valid_summary(json.loads((tmp_path / "report" / "summary.json").read_text()))
    expected = json.loads((GOLDEN / "summary.json").read_text())
    # Float tolerance: the same network on another CPU's kernels differs in the last digits,
    # and the files round to six of them. The sensor score differs more (0.2 % at its peak
    # between an Intel and an AMD machine): it divides a curve's change between frames, a
    # difference of nearly equal curves, by a small robust spread.
    actual_sensor, expected_sensor = sensor_peaks(summary), sensor_peaks(expected)
    assert_nested_close(actual_sensor, expected_sensor, rel=SENSOR_REL, abs_=2e-6)
    assert_nested_close(summary, expected, rel=1e-4, abs_=2e-6)
    actual_frames = pd.read_csv(io.StringIO(frames))
    expected_frames = pd.read_csv(GOLDEN / "frames.csv")
    pd.testing.assert_series_equal(
        actual_frames.pop("sensor_score"), expected_frames.pop("sensor_score"), rtol=SENSOR_REL
    )
    pd.testing.assert_frame_equal(actual_frames, expected_frames, rtol=1e-3, atol=2e-6)


#: How far the sensor score may differ from the stored one (see above).
SENSOR_REL = 5e-3


def sensor_peaks(summary: dict[str, Any]) -> list[float]:
    """Take the incidents' sensor peaks out of ``summary`` (in place) and return them, to be
    compared at the sensor score's own tolerance. Each incident's overall peak, the largest
    of its monitors' (both rounded alike), is checked as such and taken out too."""
    peaks = []
    for incident in summary["incidents"]:
        by_monitor = incident["peak_deviation_by_monitor"]
        assert incident.pop("peak_deviation") == max(by_monitor.values())
        if "sensor" in by_monitor:
            peaks.append(by_monitor.pop("sensor"))
    return peaks
