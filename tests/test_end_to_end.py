"""End to end with the shipped monitors: a controller fault is caught in its window by CFAM,
and a nominal drive passes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.shipped import CFAM, SFAM
from anomon_forensics.simulate import SimConfig, simulate

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not (CFAM.is_file() and SFAM.is_file()), reason="no shipped monitors"),
]


def analyze(log: Path, out: Path) -> dict:  # type: ignore[type-arg]
    result = CliRunner().invoke(
        app,
        ["analyze", str(log), "--out", str(out), "--cfam", str(CFAM), "--sfam", str(SFAM)],
    )
    assert result.exit_code == 0, result.stderr
    return json.loads((out / "summary.json").read_text())


def test_a_late_turn_is_caught_and_a_nominal_drive_passes(tmp_path: Path) -> None:
    faulty = tmp_path / "late-right.mcap"
    # 20 s hold the fault (13.5-15.5 s into the drive) and the seconds after it.
    truth = simulate(faulty, SimConfig(scenario="late-right", seconds=20, seed=5))
    nominal = tmp_path / "nominal.mcap"
    simulate(nominal, SimConfig(seconds=15, seed=200))

    (fault,) = truth["fault_intervals"]
    summary = analyze(faulty, tmp_path / "faulty-report")
    assert summary["verdict"] == "incident"
    caught = [
        incident
        for incident in summary["incidents"]
        if "cfam" in incident["monitors"]
        and incident["start_s"] <= fault["end_s"] + 0.5
        and incident["end_s"] >= fault["start_s"]
    ]
    assert caught, (fault, summary["incidents"])

    summary = analyze(nominal, tmp_path / "nominal-report")
    assert summary["verdict"] == "pass", summary["incidents"]
    assert summary["monitors"]["cfam"]["frames_scored"] > 250
    assert summary["monitors"]["sfam"]["frames_scored"] > 250
