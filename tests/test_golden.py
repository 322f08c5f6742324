"""No behaviour change: the stored golden drive, analysed with the stored tiny monitors, gives
the stored ``summary.json`` and ``frames.csv`` (``tests/fixtures/make_golden.py``)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pandas as pd
from conftest import assert_nested_close, assert_valid_summary
from make_golden import GOLDEN, analyze_golden


def test_the_golden_analysis_is_unchanged(tmp_path: Path) -> None:
    summary, frames = analyze_golden(tmp_path / "report")
    assert_valid_summary(json.loads((tmp_path / "report" / "summary.json").read_text()))
    expected = json.loads((GOLDEN / "summary.json").read_text())
    # Float tolerance: the same network on another CPU's kernels differs in the last digits,
    # and the files round to six of them.
    assert_nested_close(summary, expected, rel=1e-4, abs_=2e-6)
    actual_frames = pd.read_csv(io.StringIO(frames))
    expected_frames = pd.read_csv(GOLDEN / "frames.csv")
    pd.testing.assert_frame_equal(actual_frames, expected_frames, rtol=1e-3, atol=2e-6)
