"""Frames that steer beyond a monitor's training range: found, counted per incident, said."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import assert_valid_summary
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.detection.coverage import beyond_range, coverage_warnings, mark_incidents
from anomon_forensics.detection.incidents import Incident
from anomon_forensics.models.checkpoint import load_model, save_model

#: A range of -0.1 .. 0.1 over 11 candidates: one grid step is 0.02.
RECORD = {"steering": {"low": -0.1, "high": 0.1, "grid_size": 11}}


class _Channel:
    def __init__(self, record: dict[str, object]) -> None:
        self.model = record


def _incident(first: int, last: int) -> Incident:
    return Incident(1, ["cfam"], first, last, 0, 0, 0.0, 0.0, 1.0, {"cfam": 1.0})


def test_a_command_more_than_one_grid_step_past_the_range_is_beyond_it() -> None:
    steering = np.array([0.0, 0.1, 0.119, 0.121, -0.125, np.nan, -0.1])
    np.testing.assert_array_equal(
        beyond_range(steering, RECORD), [False, False, False, True, True, False, False]
    )


def test_incidents_get_their_share_of_frames_beyond_each_range() -> None:
    steering = np.zeros(20)
    steering[5:10] = 0.2
    wide = {"steering": {"low": -0.5, "high": 0.5, "grid_size": 11}}
    monitors = {"cfam": _Channel(RECORD), "sfam": _Channel(wide)}
    incidents = [_incident(0, 9), _incident(12, 15)]
    mark_incidents(incidents, monitors, steering)  # type: ignore[arg-type]
    assert incidents[0].beyond_training_range == {"cfam": 0.5}  # SFAM's range holds 0.2
    assert incidents[1].beyond_training_range == {}
    assert incidents[0].as_dict()["beyond_training_range"] == {"cfam": 0.5}


def test_the_drive_warns_of_the_time_it_steers_beyond_a_range() -> None:
    steering = np.zeros(100)
    steering[:25] = -0.3
    monitors = {"cfam": _Channel(RECORD)}
    lines = coverage_warnings(Path("d.mcap"), monitors, steering, 50_000_000)  # type: ignore[arg-type]
    assert len(lines) == 1
    assert "1.2 s of the drive (25.0% of its frames)" in lines[0]
    assert "CFAM model was trained on (-0.1 .. 0.1)" in lines[0]
    assert coverage_warnings(Path("d.mcap"), monitors, np.zeros(100), 50_000_000) == []  # type: ignore[arg-type]


def _rescaled(model: Path, out: Path, factor: float) -> dict[str, object]:
    """``model`` with its steering range scaled by ``factor`` about its middle, at ``out``."""
    record = load_model(model, "cfam")
    low, high = record["steering"]["low"], record["steering"]["high"]
    middle, half = (low + high) / 2, factor * (high - low) / 2
    record["steering"] = {**record["steering"], "low": middle - half, "high": middle + half}
    header = ("format", "version", "kind")
    save_model(out, "cfam", {k: v for k, v in record.items() if k not in header})
    return record


def test_calibrate_says_how_long_each_drive_steers_beyond_the_range(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    drive = tiny_monitors["nominal"]
    narrowed, widened = tmp_path / "narrowed.pt", tmp_path / "widened.pt"
    _rescaled(tiny_monitors["cfam"], narrowed, 0.5)
    _rescaled(tiny_monitors["cfam"], widened, 2.0)
    runner = CliRunner()
    plain = runner.invoke(
        app, ["calibrate", str(widened), str(drive), "--out", str(tmp_path / "a.pt")]
    )
    assert plain.exit_code == 0, plain.stderr
    assert "frames scored\n" in plain.stderr  # nothing beyond twice the range
    result = runner.invoke(
        app, ["calibrate", str(narrowed), str(drive), "--out", str(tmp_path / "b.pt")]
    )
    assert result.exit_code == 0, result.stderr
    assert "s steer beyond the range it was trained on" in result.stderr


def test_analyze_reports_the_frames_beyond_a_narrowed_range(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    """A CFAM whose range is narrowed to the middle of the drive's commands: summary.json,
    stderr and the report say how much lies beyond it, consistent with frames.csv."""
    narrowed = tmp_path / "cfam.pt"
    record = _rescaled(tiny_monitors["cfam"], narrowed, 0.5)
    out = tmp_path / "report"
    # A low threshold, so that some incident lies beyond the range: on its command scale CFAM
    # counts a deviation in the sharpest commands little.
    options = ["--cfam", str(narrowed), "--cfam-threshold", "0.02"]
    result = CliRunner().invoke(
        app, ["analyze", str(tiny_monitors["faulty"]), "--out", str(out), *options]
    )
    assert result.exit_code == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert_valid_summary(summary)
    frames = pd.read_csv(out / "frames.csv")
    beyond = beyond_range(frames["steering"].to_numpy(dtype=float), record)
    assert beyond.any()
    np.testing.assert_array_equal(frames["cfam_beyond_range"], beyond.astype(int))
    assert (frames["sfam_beyond_range"] == 0).all()  # no SFAM in this analysis
    assert any("beyond the range the CFAM model was trained on" in w for w in summary["warnings"])
    assert "beyond the range the CFAM model" in result.stderr
    for incident in summary["incidents"]:
        rows = (frames["stamp_ns"] >= incident["start_ns"]) & (
            frames["stamp_ns"] <= incident["end_ns"]
        )
        assert int(rows.sum()) == incident["frames"]
        share = float(beyond[rows.to_numpy()].mean())
        assert incident["beyond_training_range"].get("cfam", 0.0) == pytest.approx(share, abs=1e-4)
    assert any(i["beyond_training_range"] for i in summary["incidents"])
    assert "steer beyond the range CFAM was trained on" in (out / "index.html").read_text()
