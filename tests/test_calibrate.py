from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import SMALL, WINDY, assert_nested_close
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.detection.calibrate import calibrate_monitor, grid_span, resolution_floor
from anomon_forensics.models.checkpoint import save_model
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.sfam import SfamTrainOptions, train_sfam

runner = CliRunner()


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A tiny SFAM trained at every second frame, two unseen nominal drives and a faulty one."""
    root = tmp_path_factory.mktemp("calibrate")
    train = root / "train.mcap"
    simulate(train, SimConfig(seconds=14, seed=61, **SMALL, **WINDY))
    options = SfamTrainOptions(preset="small", epochs=1, adversarial_epochs=0, stride=2, quiet=True)
    train_sfam([train], root / "sfam.pt", options)
    paths = {"root": root, "sfam": root / "sfam.pt"}
    for name, scenario, seed in (
        ("a", "nominal", 62),
        ("b", "nominal", 63),
        ("bad", "late-right", 64),
    ):
        paths[name] = root / f"{name}.mcap"
        simulate(
            paths[name],
            SimConfig(
                scenario=scenario, seconds=14 if scenario == "nominal" else 24, seed=seed, **SMALL
            ),
        )
    return paths


def sfam_deviation(
    setup: dict[str, Path], log: Path, model: Path, out: Path, *extra: str
) -> tuple[pd.DataFrame, dict]:  # type: ignore[type-arg]
    result = runner.invoke(
        app, ["analyze", str(log), "--out", str(out), "--sfam", str(model), *extra]
    )
    assert result.exit_code == 0, result.stderr
    return pd.read_csv(out / "frames.csv"), json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_calibrate_sets_the_threshold_on_the_drives_as_analyze_scores_them(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    before = setup["sfam"].read_bytes()
    out = tmp_path / "calibrated.pt"
    result = runner.invoke(
        app,
        [
            "calibrate",
            str(setup["sfam"]),
            str(setup["a"]),
            str(setup["b"]),
            "--out",
            str(out),
            "--false-alarms-per-hour",
            "4",
            "--window",
            "6",
        ],
    )
    assert result.exit_code == 0, result.stderr
    assert setup["sfam"].read_bytes() == before  # the trained model is left as it was
    record = torch.load(out, weights_only=True)
    # The same numbers as the analysis of each drive with that monitor alone.
    deviations = [
        sfam_deviation(setup, setup[name], setup["sfam"], tmp_path / name)[0][
            "sfam_deviation"
        ].to_numpy()
        for name in ("a", "b")
    ]
    arrays = [np.load(tmp_path / name / "curves.npz") for name in ("a", "b")]
    curves = [a["sfam_dssim"] for a in arrays]
    details = [a["sfam_detail"] for a in arrays]
    trained = torch.load(setup["sfam"], weights_only=True)
    floor, reach = resolution_floor(trained), grid_span(trained)
    interval = record["window"]["interval_ns"]
    expected = calibrate_monitor(
        deviations, curves, interval, 4.0, floor=floor, window=6, details=details, reach=reach
    )
    assert_nested_close(record["detection"], expected)
    kofn = expected["deviation"]["k-of-n"]["trigger"]
    assert record["threshold"] == pytest.approx(kofn["reference"])
    assert record["window"]["k"] == kofn["k"]
    assert record["window"]["n"] == 6
    # SFAM alone reads the 20 Hz logs at its own 10 Hz.
    assert interval == pytest.approx(100_000_000, rel=0.01)
    calibration = record["calibration"]
    assert [Path(log["path"]).name for log in calibration["logs"]] == ["a.mcap", "b.mcap"]
    assert all(len(log["sha256"]) == 64 for log in calibration["logs"])
    assert (
        calibration["previous"]["threshold"]
        == torch.load(setup["sfam"], weights_only=True)["threshold"]
    )
    assert calibration["minutes"] == pytest.approx(
        sum(np.isfinite(d).sum() for d in deviations) * interval / 6e10
    )
    assert f"wrote {out}: SFAM calibrated for 4 false alarm(s) per hour" in result.stdout
    estimate = expected["deviation"]["cusum"]["false_alarms"]
    assert f"expected false alarms per hour: {estimate['per_hour']:.2g}" in result.stdout
    # Under half a minute of driving cannot support 1 per hour of each channel: said plainly.
    assert "cannot support 1 false alarm(s) per hour" in result.stderr
    # analyze picks the new calibration up: CUSUM by default.
    cusum = expected["deviation"]["cusum"]["trigger"]
    frames, summary = sfam_deviation(setup, setup["a"], out, tmp_path / "again")
    assert summary["monitors"]["sfam"]["threshold"] == pytest.approx(cusum["reference"])
    assert summary["monitors"]["sfam"]["trigger"][0]["rule"] == "cusum"
    assert np.array_equal(
        frames["sfam_anomaly"].to_numpy(),
        (frames["sfam_deviation"].fillna(0) > cusum["reference"]).to_numpy(),
    )
    assert summary["false_alarms"]["expected_per_hour"] == pytest.approx(
        estimate["per_hour"] + expected["sensor"]["cusum"]["false_alarms"]["per_hour"]
    )
    assert "sensor" in summary["monitors"]
    assert {"sensor_score", "sensor_trigger", "sfam_trigger"} <= set(frames.columns)


def test_calibrate_refuses_faulty_drives_and_bad_options(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "calibrated.pt"
    cases = [
        ([str(setup["a"]), str(setup["bad"])], "lists faults; calibrate on nominal drives only"),
        (
            [str(setup["a"]), "--false-alarms-per-hour", "0"],
            "--false-alarms-per-hour must be positive",
        ),
        ([str(tmp_path / "missing.mcap")], "missing.mcap"),
    ]
    for extra, message in cases:
        result = runner.invoke(app, ["calibrate", str(setup["sfam"]), *extra, "--out", str(out)])
        assert result.exit_code == 2, result.output
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1, result.stderr
        assert message in lines[0]
        assert not out.exists()
    result = runner.invoke(app, ["calibrate", str(setup["a"]), str(setup["a"]), "--out", str(out)])
    assert result.exit_code == 2
    assert "a.mcap: not an anomon-forensics model file" in result.stderr


@pytest.mark.slow
def test_analyze_keeps_the_window_span_at_its_own_frame_rate(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    record = torch.load(setup["sfam"], weights_only=True)
    # A window of 6 of 10 frames calibrated 50 ms apart spans 0.5 s; SFAM alone reads these
    # logs at its own 100 ms, where the same span is 5 frames, 3 of them anomalous.
    window = {"k": 6, "n": 10, "interval_ns": record["frame_interval_ns"] // 2}
    # A model file from before the detection section: its k-of-n window is all it has.
    payload = {
        k: v for k, v in record.items() if k not in ("format", "version", "kind", "detection")
    }
    model = tmp_path / "sfam.pt"
    save_model(model, "sfam", {**payload, "window": window})
    _, summary = sfam_deviation(setup, setup["a"], model, tmp_path / "report")
    assert (
        summary["monitors"]["sfam"]["trigger"][0]["k"],
        summary["monitors"]["sfam"]["trigger"][0]["n"],
    ) == (3, 5)
    _, summary = sfam_deviation(setup, setup["a"], model, tmp_path / "forced", "--window", "4/7")
    assert (
        summary["monitors"]["sfam"]["trigger"][0]["k"],
        summary["monitors"]["sfam"]["trigger"][0]["n"],
    ) == (4, 7)
