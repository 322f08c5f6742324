"""An honest verdict: a drive the monitors could not look at is never called a pass, and a
model or threshold that could never fire is refused."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
from conftest import assert_valid_summary
from make_fixtures import write_drive
from typer.testing import CliRunner

from anomon_forensics.cli import app

runner = CliRunner()


def analyze(
    tiny: dict[str, Path], log: Path, out: Path, *extra: str, cfam: Path | None = None
) -> tuple[int, str, str]:
    result = runner.invoke(
        app,
        ["analyze", str(log), "--out", str(out), "--cfam", str(cfam or tiny["cfam"]), *extra],
    )
    return result.exit_code, result.stdout, result.stderr


def summary_of(out: Path) -> dict[str, object]:
    data: dict[str, object] = json.loads((out / "summary.json").read_text())
    assert_valid_summary(data)
    return data


@pytest.fixture(scope="module")
def damaged(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("damaged")
    return {
        "no-images": write_drive(
            root / "no-images.mcap",
            "mcap",
            frames=60,
            steering_gain=0.3,
            image_data=lambda i, jpeg: b"not an image",
        ),
        "half-images": write_drive(
            root / "half-images.mcap",
            "mcap",
            frames=60,
            steering_gain=0.3,
            image_data=lambda i, jpeg: jpeg if i % 2 else jpeg[: len(jpeg) // 3],
        ),
        "zero-stamps": write_drive(
            root / "zero-stamps.mcap", "mcap", frames=200, zero_stamps=True, steering_gain=0.3
        ),
        "whole": write_drive(root / "whole.mcap", "mcap", frames=60, steering_gain=0.3),
    }


@pytest.mark.parametrize("name", ["no-images", "half-images", "zero-stamps"])
def test_a_drive_mostly_not_examined_is_inconclusive(
    tiny_monitors: dict[str, Path], damaged: dict[str, Path], tmp_path: Path, name: str
) -> None:
    out = tmp_path / "r"
    code, stdout, stderr = analyze(tiny_monitors, damaged[name], out)
    assert code == 0, stderr
    summary = summary_of(out)
    examined = summary["examined"]
    assert isinstance(examined, dict)
    if summary["incidents"]:  # an incident in what was seen is still reported as one
        assert summary["verdict"] == "incident"
    else:
        assert summary["verdict"] == "inconclusive"
        assert "INCONCLUSIVE" in stdout
    assert not examined["enough"]
    assert examined["share"] < 0.8
    assert "camera frames examined" in stderr
    assert "INCONCLUSIVE" in (out / "index.html").read_text() or summary["incidents"]


def test_every_frame_undecodable_scores_none_and_says_why(
    tiny_monitors: dict[str, Path], damaged: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "r"
    code, _, stderr = analyze(tiny_monitors, damaged["no-images"], out)
    assert code == 0, stderr
    examined = summary_of(out)["examined"]
    assert isinstance(examined, dict)
    assert examined["scored_frames"] == 0
    assert examined["camera_frames"] == 60
    assert "60 undecodable" in examined["text"]
    assert summary_of(out)["verdict"] == "inconclusive"


def test_a_whole_drive_is_examined(
    tiny_monitors: dict[str, Path], damaged: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "r"
    code, _, stderr = analyze(tiny_monitors, damaged["whole"], out)
    assert code in (0,), stderr
    examined = summary_of(out)["examined"]
    assert isinstance(examined, dict)
    assert examined["enough"]
    assert examined["scored_frames"] == examined["camera_frames"] == 60
    assert summary_of(out)["verdict"] in ("pass", "incident")


@pytest.mark.parametrize(
    ("fail_on", "code"),
    [
        ([], 0),
        (["--fail-on", "incident"], 0),
        (["--fail-on", "inconclusive"], 1),
        (["--fail-on", "incident,inconclusive"], 1),
        (["--fail-on", "incident", "--fail-on", "inconclusive"], 1),
    ],
)
def test_fail_on_takes_either_verdict_or_both(
    tiny_monitors: dict[str, Path],
    damaged: dict[str, Path],
    tmp_path: Path,
    fail_on: list[str],
    code: int,
) -> None:
    got, _, stderr = analyze(tiny_monitors, damaged["no-images"], tmp_path / "r", *fail_on)
    assert got == code, stderr


def test_an_unknown_fail_on_verdict_is_one_line(
    tiny_monitors: dict[str, Path], damaged: dict[str, Path], tmp_path: Path
) -> None:
    code, _, stderr = analyze(tiny_monitors, damaged["whole"], tmp_path / "r", "--fail-on", "pass")
    assert code == 2
    assert stderr.strip().splitlines() == [
        "error: --fail-on takes incident and/or inconclusive, not pass"
    ]
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_a_threshold_that_is_not_a_finite_number_is_refused(
    tiny_monitors: dict[str, Path], damaged: dict[str, Path], tmp_path: Path, value: str
) -> None:
    code, _, stderr = analyze(
        tiny_monitors, damaged["whole"], tmp_path / "r", "--cfam-threshold", value
    )
    assert code == 2
    assert "--cfam-threshold must be a finite number" in stderr
    assert len(stderr.strip().splitlines()) == 1


def _edited_model(source: Path, target: Path, edit: str) -> Path:
    record = torch.load(source, weights_only=True)
    if edit == "nan-threshold":
        record["threshold"] = float("nan")
    elif edit == "nan-trigger":
        record["detection"]["deviation"]["cusum"]["trigger"]["level"] = float("nan")
    elif edit == "bad-lead":
        record["detection"]["command_scale"]["lead"]["max_rate"] = -1.0
    elif edit == "missing-weights":
        state = record["state_dict"]
        del state[next(iter(state))]
    elif edit == "wrong-shape":
        state = record["state_dict"]
        key = next(k for k, v in state.items() if v.ndim >= 2)
        state[key] = torch.zeros(*(d + 1 for d in state[key].shape))
    elif edit == "no-config":
        del record["config"]
    torch.save(record, target)
    return target


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        ("nan-threshold", "not a finite number"),
        ("nan-trigger", "not finite"),
        ("bad-lead", "command lead"),
        ("missing-weights", "damaged or incomplete"),
        ("wrong-shape", "damaged or incomplete"),
        ("no-config", "damaged or incomplete"),
    ],
)
def test_a_damaged_model_of_the_right_kind_is_one_line(
    tiny_monitors: dict[str, Path],
    damaged: dict[str, Path],
    tmp_path: Path,
    edit: str,
    needle: str,
) -> None:
    model = _edited_model(tiny_monitors["cfam"], tmp_path / "cfam.pt", edit)
    code, _, stderr = analyze(tiny_monitors, damaged["whole"], tmp_path / "r", cfam=model)
    assert code == 2, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1
    assert needle in lines[0]
    assert str(model) in lines[0]
    assert not (tmp_path / "r").exists()
