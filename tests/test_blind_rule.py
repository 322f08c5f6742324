"""A calibrated deviation rule that no fault can set off: told, not hidden behind a PASS."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.detection.calibrate import grid_span, unreachable_note
from anomon_forensics.models.checkpoint import load_model, save_model

NOTE = "no rule reaching 0.25 false alarm(s) per hour can be set off by a fault"


def _needing(record: dict[str, Any], sensitivity: float, rule: str = "cusum") -> dict[str, Any]:
    """``record`` whose deviation rule ``rule`` needs ``sensitivity`` to alarm within 1 s."""
    out = copy.deepcopy(record)
    part = out["detection"]["deviation"][rule]
    part["sensitivity"] = sensitivity
    part["false_alarms"]["note"] = NOTE
    return out


def test_a_rule_beyond_the_grids_reach_is_told(tiny_monitors: dict[str, Path]) -> None:
    record = load_model(tiny_monitors["cfam"], "cfam")
    assert "command_scale" in record["detection"]  # CFAM's deviation is a share, at most 1
    assert unreachable_note(_needing(record, 0.5)) is None
    assert unreachable_note(_needing(record, 1.41)) == NOTE
    # Under another rule than the file's default, that rule's own calibration counts.
    assert unreachable_note(_needing(record, 1.41), "k-of-n") is None
    assert unreachable_note(_needing(record, 1.41, "k-of-n"), "k-of-n") == NOTE
    # In steering units the reach is the candidate grid's span.
    steering = _needing(record, 0.9 * grid_span(record))
    del steering["detection"]["command_scale"]
    assert unreachable_note(steering) is None
    steering["detection"]["deviation"]["cusum"]["sensitivity"] = 1.1 * grid_span(record)
    assert unreachable_note(steering) == NOTE
    # Files from before the detection section do not tell.
    assert unreachable_note({k: v for k, v in record.items() if k != "detection"}) is None


def test_analyze_warns_that_a_blind_monitors_silence_says_nothing(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    record = _needing(load_model(tiny_monitors["cfam"], "cfam"), 5.0)
    blind = tmp_path / "cfam.pt"
    header = ("format", "version", "kind")
    save_model(blind, "cfam", {k: v for k, v in record.items() if k not in header})
    runner = CliRunner()
    drive = str(tiny_monitors["nominal"])
    result = runner.invoke(
        app, ["analyze", drive, "--out", str(tmp_path / "a"), "--cfam", str(blind)]
    )
    assert result.exit_code == 0, result.stderr
    line = (
        f"warning: {blind}: a drive without a CFAM alarm says nothing of controller faults: {NOTE}"
    )
    assert line in result.stderr.splitlines()
    # A threshold of the user's own is not the calibration's rule: nothing to say.
    own = ["--cfam", str(blind), "--cfam-threshold", "0.5"]
    result = runner.invoke(app, ["analyze", drive, "--out", str(tmp_path / "b"), *own])
    assert result.exit_code == 0, result.stderr
    assert "says nothing of" not in result.stderr
    # The fixture model's own calibration can be set off.
    plain = ["--cfam", str(tiny_monitors["cfam"])]
    result = runner.invoke(app, ["analyze", drive, "--out", str(tmp_path / "c"), *plain])
    assert result.exit_code == 0, result.stderr
    assert "says nothing of" not in result.stderr
