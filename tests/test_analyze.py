from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import assert_valid_summary
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.train.cfam import CfamTrainOptions

#: The tiny test CFAM's grid: ``train cfam``'s default.
CFAM_GRID = CfamTrainOptions().grid_size

runner = CliRunner()


@pytest.fixture
def setup(tiny_monitors: dict[str, Path]) -> dict[str, Path]:
    return tiny_monitors


def analyze(setup: dict[str, Path], log: Path, out: Path, *extra: str) -> tuple[int, str, str]:
    result = runner.invoke(
        app,
        [
            "analyze",
            str(log),
            "--out",
            str(out),
            "--cfam",
            str(setup["cfam"]),
            "--sfam",
            str(setup["sfam"]),
            *extra,
        ],
    )
    return result.exit_code, result.stdout, result.stderr


def test_report_folder_follows_the_contract(setup: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "report"
    code, stdout, stderr = analyze(setup, setup["faulty"], out)
    assert code == 0, stderr
    assert "report in" in stdout
    assert {p.name for p in out.iterdir()} == {
        "summary.json",
        "anomon-forensics.json",
        "frames.csv",
        "curves.npz",
        "figures",
        "index.html",
        "results.mcap",
    }
    summary = json.loads((out / "summary.json").read_text())
    assert_valid_summary(summary)
    for key in (
        "schema_version",
        "tool_version",
        "input",
        "models",
        "monitors",
        "incidents",
        "data_quality",
        "verdict",
    ):
        assert key in summary
    assert summary["input"]["sha256"]
    assert summary["input"]["topics"]["camera"]
    assert set(summary["models"]) == {"cfam", "sfam"}
    assert summary["models"]["cfam"]["steering"]["grid_size"] == CFAM_GRID
    assert summary["verdict"] in ("pass", "incident")
    assert summary["verdict"] == ("incident" if summary["incidents"] else "pass")
    frames = pd.read_csv(out / "frames.csv")
    assert list(frames.columns) == [
        "frame",
        "stamp_ns",
        "t_s",
        "steering",
        "cfam_best",
        "cfam_deviation",
        "cfam_anomaly",
        "sfam_best",
        "sfam_deviation",
        "sfam_anomaly",
        "trigger",
        "sensor_score",
        "sensor_anomaly",
        "cfam_trigger",
        "sfam_trigger",
        "sensor_trigger",
        "log_time_ns",
        "cfam_beyond_range",
        "sfam_beyond_range",
        "cfam_score",
        "sfam_score",
    ]
    # The trigger is every channel's, together.
    channels = frames[["cfam_trigger", "sfam_trigger", "sensor_trigger"]].max(axis=1)
    assert (frames["trigger"] == channels).all()
    assert summary["false_alarms"]["expected_per_hour"] >= 0
    assert summary["false_alarms"]["supported"] is False  # seconds of held-back driving
    assert "expected false alarms per hour" in summary["false_alarms"]["text"]
    assert (
        "All channels together: expected false alarms per hour" in (out / "index.html").read_text()
    )
    assert len(frames) == summary["input"]["frames"] == 280
    assert frames["t_s"].iloc[0] == 0
    assert frames["sfam_deviation"].iloc[:4].isna().all()  # no 4-frame history yet
    assert frames["sfam_deviation"].iloc[4:].notna().all()
    curves = np.load(out / "curves.npz")
    assert curves["cfam_energy"].shape == (280, CFAM_GRID)
    assert curves["cfam_grid"].shape == (CFAM_GRID,)
    assert curves["sfam_dssim"].shape == (280, 15)
    # The sensor channel's image detail: on every CFAM frame, on SFAM's scored frames only.
    assert np.isfinite(curves["cfam_detail"]).all()
    assert curves["cfam_detail"].min() > 0
    np.testing.assert_array_equal(
        np.isfinite(curves["sfam_detail"]), frames["sfam_deviation"].notna().to_numpy()
    )
    assert summary["monitors"]["cfam"]["frames_scored"] == 280
    assert (out / "figures" / "timeline.png").stat().st_size > 10_000
    html = (out / "index.html").read_text()
    assert "figures/timeline.png" in html
    # Monitors this small flag the faulty drive (end-to-end detection with real monitors is
    # test_end_to_end.py's): every incident gets its figures.
    assert summary["incidents"]
    for incident in summary["incidents"]:
        assert f"figures/incident_{incident['id']}_frames.png" in html
        assert (out / "figures" / f"incident_{incident['id']}_cfam.png").is_file()


def test_summary_is_identical_across_runs(setup: dict[str, Path], tmp_path: Path) -> None:
    analyze(setup, setup["faulty"], tmp_path / "a")
    analyze(setup, setup["faulty"], tmp_path / "b")
    a = json.loads((tmp_path / "a" / "summary.json").read_text())
    b = json.loads((tmp_path / "b" / "summary.json").read_text())
    a.pop("command"), b.pop("command")
    assert a == b
    assert (tmp_path / "a" / "frames.csv").read_text() == (
        tmp_path / "b" / "frames.csv"
    ).read_text()


def test_fail_on_incident_and_json(setup: dict[str, Path], tmp_path: Path) -> None:
    # A threshold of 0 makes every scored frame anomalous, so an incident is certain.
    code, stdout, _ = analyze(
        setup,
        setup["nominal"],
        tmp_path / "r",
        "--fail-on",
        "incident",
        "--cfam-threshold",
        "0",
        "--json",
    )
    assert code == 1
    printed = json.loads(stdout)
    assert isinstance(printed, list)  # one shape for one log or many
    (summary,) = printed
    assert_valid_summary(summary)
    assert summary["verdict"] == "incident"
    assert summary["incidents"]
    assert summary["monitors"]["cfam"]["threshold"] == 0
    # A huge threshold and window: no incident, exit 0 even with --fail-on.
    code, stdout, _ = analyze(
        setup,
        setup["nominal"],
        tmp_path / "r",
        "--fail-on",
        "incident",
        "--cfam-threshold",
        "99",
        "--sfam-threshold",
        "99",
        "--sensor-threshold",
        "99",
        "--json",
    )
    assert code == 0
    assert json.loads(stdout)[0]["verdict"] == "pass"


def test_one_monitor_is_enough_and_none_is_refused(setup: dict[str, Path], tmp_path: Path) -> None:
    result = runner.invoke(
        app,
        [
            "analyze",
            str(setup["nominal"]),
            "--out",
            str(tmp_path / "r"),
            "--cfam",
            str(setup["cfam"]),
        ],
    )
    assert result.exit_code == 0, result.stderr
    curves = np.load(tmp_path / "r" / "curves.npz")
    assert curves["sfam_dssim"].shape == (280, 0)
    result = runner.invoke(app, ["analyze", str(setup["nominal"]), "--out", str(tmp_path / "s")])
    assert result.exit_code == 2
    assert "at least one monitor" in result.stderr
    assert not (tmp_path / "s").exists()


def test_several_logs_write_one_report_each_and_an_index(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "many"
    result = runner.invoke(
        app,
        [
            "analyze",
            str(setup["nominal"]),
            str(setup["faulty"]),
            "--out",
            str(out),
            "--cfam",
            str(setup["cfam"]),
        ],
    )
    assert result.exit_code == 0, result.stderr
    assert (out / "nominal.mcap" / "summary.json").is_file()
    assert (out / "late-right.mcap" / "summary.json").is_file()
    index = (out / "index.html").read_text()
    assert 'href="nominal.mcap/index.html"' in index


def test_log_strings_are_escaped(setup: dict[str, Path], tmp_path: Path) -> None:
    code, _, stderr = analyze(setup, setup["weird"], tmp_path / "r", "--cfam-threshold", "0")
    assert code == 0, stderr
    html = (tmp_path / "r" / "index.html").read_text()
    assert "<script>alert(1)</script>" not in html
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert html.count("<script") == 1  # the page's own image check, nothing from the log


def test_an_interrupted_analysis_leaves_no_report(
    setup: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from anomon_forensics.report import render

    def boom(*args: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(render, "write_curves", boom)
    code, _, stderr = analyze(setup, setup["faulty"], tmp_path / "r")
    assert code == 130
    assert "interrupted" in stderr
    assert list(tmp_path.iterdir()) == []


def test_an_earlier_report_is_replaced_whole(setup: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "r"
    analyze(setup, setup["faulty"], out, "--cfam-threshold", "0")
    assert any((out / "figures").glob("incident_*"))
    analyze(
        setup,
        setup["faulty"],
        out,
        "--cfam-threshold",
        "99",
        "--sfam-threshold",
        "99",
        "--sensor-threshold",
        "99",
    )
    assert not any((out / "figures").glob("incident_*"))
    assert [p.name for p in tmp_path.iterdir()] == ["r"]


def test_a_folder_that_is_not_a_report_is_not_overwritten(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "precious"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    code, _, stderr = analyze(setup, setup["faulty"], out)
    assert code == 2
    assert "did not write" in stderr
    assert (out / "notes.txt").read_text() == "keep me"


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--fail-on", "warning"], "--fail-on"),
        (["--window", "3"], "--window"),
        (["--device", "tpu"], "--device"),
        (["--steering-field", "drive.nope"], "drive.nope"),
        (["--camera-topic", "/nope"], "/nope"),
    ],
)
def test_bad_options_are_one_line_errors(
    setup: dict[str, Path], tmp_path: Path, args: list[str], needle: str
) -> None:
    code, _, stderr = analyze(setup, setup["faulty"], tmp_path / "r", *args)
    assert code == 2
    assert len(stderr.strip().splitlines()) == 1
    assert needle in stderr
    assert not (tmp_path / "r").exists()


def test_bad_inputs_through_analyze(setup: dict[str, Path], tmp_path: Path) -> None:
    (tmp_path / "empty.mcap").write_bytes(b"")
    for log, needle in (
        (tmp_path / "missing.mcap", "no such file"),
        (tmp_path / "empty.mcap", "empty"),
        (tmp_path, "metadata.yaml"),
    ):
        code, _, stderr = analyze(setup, log, tmp_path / "r")
        assert code == 2
        assert needle in stderr
        assert "Traceback" not in stderr


def test_no_camera_topic_through_analyze(
    setup: dict[str, Path], corpus: Path, tmp_path: Path
) -> None:
    code, _, stderr = analyze(setup, corpus / "ros1" / "example-lz4.bag", tmp_path / "r")
    assert code == 2
    assert "no camera topic" in stderr


def test_a_model_of_other_units_is_refused(setup: dict[str, Path], tmp_path: Path) -> None:
    # Recorded speed instead of steering: values far outside the model's steering range.
    code, _, stderr = analyze(
        setup, setup["faulty"], tmp_path / "r", "--steering-field", "drive.speed"
    )
    assert code == 2
    assert "training range" in stderr


def test_a_bad_model_file_is_refused(setup: dict[str, Path], tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.pt"
    bogus.write_bytes(b"not a model")
    result = runner.invoke(
        app, ["analyze", str(setup["faulty"]), "--out", str(tmp_path / "r"), "--cfam", str(bogus)]
    )
    assert result.exit_code == 2
    assert "bogus.pt" in result.stderr
    result = runner.invoke(
        app,
        [
            "analyze",
            str(setup["faulty"]),
            "--out",
            str(tmp_path / "r"),
            "--cfam",
            str(setup["sfam"]),
        ],
    )
    assert result.exit_code == 2
    assert "not a cfam model" in result.stderr


def test_train_commands_refuse_bad_input(tmp_path: Path, corpus: Path) -> None:
    for kind in ("cfam", "sfam"):
        result = runner.invoke(
            app, ["train", kind, str(tmp_path / "none.mcap"), "--out", str(tmp_path / "m.pt")]
        )
        assert result.exit_code == 2
        assert "no such file" in result.stderr
        result = runner.invoke(
            app,
            [
                "train",
                kind,
                str(corpus / "ros1" / "example-lz4.bag"),
                "--out",
                str(tmp_path / "m.pt"),
            ],
        )
        assert result.exit_code == 2
        assert "no camera topic" in result.stderr
        assert not (tmp_path / "m.pt").exists()


def test_train_cfam_refuses_a_negative_steering_balance(tmp_path: Path) -> None:
    log = tmp_path / "drive.mcap"
    log.write_bytes(b"")  # refused before any log is read
    out = tmp_path / "m.pt"
    result = runner.invoke(
        app, ["train", "cfam", str(log), "--out", str(out), "--steering-balance", "-1"]
    )
    assert result.exit_code == 2
    assert result.stderr.strip() == "error: --steering-balance must be 0 or more"
    assert not out.exists()
