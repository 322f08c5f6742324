from __future__ import annotations

from pathlib import Path

import pytest
from typer.testing import CliRunner

from anomon_forensics import demo
from anomon_forensics.cli import app
from anomon_forensics.shipped import CFAM, SFAM


@pytest.mark.skipif(not (CFAM.is_file() and SFAM.is_file()), reason="no shipped monitors")
def test_demo_writes_reports_with_the_shipped_monitors(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # The demo's drives, shortened: the same scenarios, so the test stays quick.
    monkeypatch.setattr(
        demo,
        "DRIVES",
        (
            ("incident.mcap", "late-right+actuator-stuck", 40.0, 5),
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
