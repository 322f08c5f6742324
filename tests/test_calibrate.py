from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from conftest import WINDY
from typer.testing import CliRunner

from anomon_forensics.calibration import held_out_alarm_rate
from anomon_forensics.cli import app
from anomon_forensics.detect import calibrate, resolution_floor
from anomon_forensics.models.checkpoint import save_model
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.sfam import SfamTrainOptions, train_sfam

runner = CliRunner()
SMALL = {"width": 64, "height": 48}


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
            "--false-alarm-rate",
            "0.05",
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
    floor = resolution_floor(torch.load(setup["sfam"], weights_only=True))
    expected = calibrate(deviations, false_alarm_rate=0.05, n=6, floor=floor)
    assert record["threshold"] == pytest.approx(expected.threshold)
    assert record["window"]["k"] == expected.k
    assert record["window"]["n"] == 6
    # SFAM alone reads the 20 Hz logs at its own 10 Hz.
    assert record["window"]["interval_ns"] == pytest.approx(100_000_000, rel=0.01)
    calibration = record["calibration"]
    assert [Path(log["path"]).name for log in calibration["logs"]] == ["a.mcap", "b.mcap"]
    assert all(len(log["sha256"]) == 64 for log in calibration["logs"])
    assert (
        calibration["previous"]["threshold"]
        == torch.load(setup["sfam"], weights_only=True)["threshold"]
    )
    assert f"wrote {out}: SFAM threshold {expected.threshold:.4f}" in result.stdout
    assert "false alarms per hour on the drive left out" in result.stdout
    assert calibration["held_out_false_alarms_per_hour"] >= 0
    # analyze picks the new calibration up.
    frames, summary = sfam_deviation(setup, setup["a"], out, tmp_path / "again")
    assert summary["monitors"]["sfam"]["threshold"] == pytest.approx(expected.threshold)
    assert np.array_equal(
        frames["sfam_anomaly"].to_numpy(),
        (frames["sfam_deviation"].fillna(0) > expected.threshold).to_numpy(),
    )


def test_calibrate_refuses_faulty_drives_and_bad_options(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "calibrated.pt"
    cases = [
        ([str(setup["a"]), str(setup["bad"])], "lists faults; calibrate on nominal drives only"),
        (
            [str(setup["a"]), "--false-alarm-rate", "1.5"],
            "--false-alarm-rate must lie between 0 and 1",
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


def test_held_out_alarms_count_what_the_other_drives_did_not_foresee() -> None:
    rng = np.random.default_rng(0)
    quiet = rng.uniform(0.0, 0.1, 1000)
    burst = rng.uniform(0.0, 0.1, 1000)
    burst[500:520] = 1.0  # an excursion the quiet drive's calibration knows nothing of
    # Left out, the burst drive fires once against the quiet drive's calibration; the quiet
    # drive stays quiet against the burst drive's (its threshold rose over the burst).
    hours = 2000 * 50_000_000 / 3.6e12
    rate = held_out_alarm_rate([quiet, burst], 50_000_000, 0.01, 10, 0.0)
    assert rate == pytest.approx(1 / hours)
    assert held_out_alarm_rate([quiet], 50_000_000, 0.01, 10, 0.0) is None


def test_analyze_keeps_the_window_span_at_its_own_frame_rate(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    record = torch.load(setup["sfam"], weights_only=True)
    # A window of 6 of 10 frames calibrated 50 ms apart spans 0.5 s; SFAM alone reads these
    # logs at its own 100 ms, where the same span is 5 frames, 3 of them anomalous.
    window = {"k": 6, "n": 10, "interval_ns": record["frame_interval_ns"] // 2}
    payload = {k: v for k, v in record.items() if k not in ("format", "version", "kind")}
    model = tmp_path / "sfam.pt"
    save_model(model, "sfam", {**payload, "window": window})
    _, summary = sfam_deviation(setup, setup["a"], model, tmp_path / "report")
    assert (summary["monitors"]["sfam"]["k"], summary["monitors"]["sfam"]["n"]) == (3, 5)
    _, summary = sfam_deviation(setup, setup["a"], model, tmp_path / "forced", "--window", "4/7")
    assert (summary["monitors"]["sfam"]["k"], summary["monitors"]["sfam"]["n"]) == (4, 7)
