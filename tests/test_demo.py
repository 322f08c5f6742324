from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from anomon_forensics import demo
from anomon_forensics.cli import app
from anomon_forensics.shipped import CFAM, SFAM


@pytest.mark.slow
@pytest.mark.skipif(not (CFAM.is_file() and SFAM.is_file()), reason="no shipped monitors")
def test_demo_writes_reports_with_the_shipped_monitors(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The demo's drives, shortened: the same scenarios, so the test stays quick.
    monkeypatch.setattr(
        demo,
        "DRIVES",
        (
            ("incident.mcap", "late-right+actuator-stuck", 30.0, 5),  # faults at 7.6 and 22.3 s
            ("nominal.mcap", "nominal", 8.0, 200),
        ),
    )
    result = CliRunner().invoke(app, ["demo", "--out", str(tmp_path / "demo")])
    assert result.exit_code == 0, result.stderr
    report = tmp_path / "demo" / "report"
    assert (report / "index.html").is_file()
    assert (report / "incident.mcap" / "summary.json").is_file()
    assert (report / "nominal.mcap" / "index.html").is_file()
    assert "open" in result.stdout
    assert "index.html" in result.stdout
    # Each simulated fault is said to be caught or missed, by the channel meant to catch it.
    for kind, channel in (("late-right", "CFAM"), ("actuator-stuck", "SFAM")):
        lines = [
            line
            for line in result.stdout.splitlines()
            if line.startswith("incident.mcap: ") and f" {kind} at " in line
        ]
        assert len(lines) == 1, result.stdout
        assert lines[0].startswith("incident.mcap: caught ") or " MISSED " in lines[0]
        assert f"({channel}" in lines[0] or f"no {channel} alarm" in lines[0]


def test_caught_or_missed_matches_incidents_to_faults() -> None:
    truth = {
        "fault_intervals": [
            {"kind": "late-right", "start_s": 10.0, "end_s": 12.0, "monitors": ["cfam"]},
            {"kind": "actuator-stuck", "start_s": 30.0, "end_s": 32.0, "monitors": ["sfam"]},
        ]
    }
    incident = {"id": 1, "start_s": 10.4, "end_s": 11.0, "monitors": ["cfam", "sfam"]}
    stray = {"id": 2, "start_s": 50.0, "end_s": 51.0, "monitors": ["sensor"]}
    summary = {"input": {"name": "d.mcap"}, "incidents": [incident, stray]}
    assert demo.caught_or_missed(summary, truth) == [
        "d.mcap: caught late-right at 10.0-12.0 s (CFAM, incident #1 from 10.40 s)",
        "d.mcap: MISSED actuator-stuck at 30.0-32.0 s: no SFAM alarm in its window; see Known "
        "limits in the README",
        "d.mcap: false alarm #2 at 50.00 s (SENSOR)",
    ]
