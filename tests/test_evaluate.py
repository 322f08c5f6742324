from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import SMALL, WINDY, assert_nested_close
from typer.testing import CliRunner

from anomon_forensics.baselines.motion import MotionMonitor, horizontal_shifts
from anomon_forensics.baselines.regressor import (
    SIZE,
    RegressorMonitor,
    RegressorOptions,
    SteeringRegressor,
    train_regressor,
)
from anomon_forensics.cli import app
from anomon_forensics.detection.calibrate import calibrate_monitor, stored_rule
from anomon_forensics.detection.triggers import TriggerRule
from anomon_forensics.evaluation.metrics import (
    alarm_onsets,
    event_outcome,
    hit_rate,
    roc_auc,
    roc_curve,
)
from anomon_forensics.evaluation.run import ChannelScores, EvaluationSet, ScoredDrive
from anomon_forensics.evaluation.table import FalseAlarmRow, false_alarm_rows
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam
from anomon_forensics.train.data import load_frames
from anomon_forensics.train.sfam import SfamTrainOptions, train_sfam

runner = CliRunner()


def test_auroc_is_the_share_of_positive_negative_pairs_ranked_right() -> None:
    rng = np.random.default_rng(0)
    positive = rng.integers(0, 8, 40).astype(float)  # many ties
    negative = rng.integers(0, 6, 55).astype(float)
    pairs = positive[:, None] - negative[None, :]
    naive = ((pairs > 0).sum() + 0.5 * (pairs == 0).sum()) / pairs.size
    assert roc_auc(positive, negative) == pytest.approx(naive, abs=1e-12)
    assert roc_auc(np.array([2.0, 3.0]), np.array([0.0, 1.0])) == 1.0
    assert roc_auc(np.ones(3), np.ones(4)) == 0.5
    assert np.isnan(roc_auc(np.zeros(0), np.ones(4)))
    negative = np.arange(100.0)  # the 99th percentile is 98.01
    assert hit_rate(np.array([50.0, 98.5, 99.0, 120.0]), negative, 0.01) == 0.75


def test_roc_curve_runs_corner_to_corner_and_its_area_is_the_auroc() -> None:
    rng = np.random.default_rng(1)
    positive, negative = rng.normal(1.0, 1.0, 300), rng.normal(0.0, 1.0, 400)
    fpr, tpr = roc_curve(positive, negative)
    assert (fpr[0], tpr[0], fpr[-1], tpr[-1]) == (0.0, 0.0, 1.0, 1.0)
    assert (np.diff(fpr) >= 0).all()
    assert (np.diff(tpr) >= 0).all()
    area = float(np.sum(np.diff(fpr) * (tpr[1:] + tpr[:-1]) / 2))
    assert area == pytest.approx(roc_auc(positive, negative), abs=1e-9)


def test_an_event_counts_only_for_an_alarm_raised_inside_it_or_just_after() -> None:
    stamps = np.arange(20, dtype=np.int64) * 100_000_000  # 10 Hz
    fired = np.zeros(20, dtype=bool)
    fired[7:10] = True
    outcome = event_outcome(fired, stamps, 500_000_000, 800_000_000, 500_000_000)
    assert outcome.detected
    assert outcome.latency_s == pytest.approx(0.2)
    late = event_outcome(fired, stamps, 100_000_000, 200_000_000, 500_000_000)
    assert late.detected
    assert late.latency_s == pytest.approx(0.6)
    assert not event_outcome(fired, stamps, 0, 100_000_000, 500_000_000).detected
    # An alarm already raised before the fault is not a detection of it.
    assert not event_outcome(fired, stamps, 800_000_000, 1_500_000_000, 500_000_000).detected
    assert alarm_onsets(fired) == 1
    fired[15] = True
    assert alarm_onsets(fired) == 2


def test_phase_correlation_measures_a_sideways_shift() -> None:
    rng = np.random.default_rng(2)
    scene = (rng.random((120, 200, 3)) * 255).astype(np.uint8)
    scene = np.asarray(
        [np.stack([np.convolve(row, np.ones(5) / 5, "same") for row in c.T]).T for c in scene]
    ).astype(np.uint8)
    frames = np.stack([scene[:, 20 - 3 * i : 180 - 3 * i] for i in range(3)])  # moves right
    shifts = horizontal_shifts(frames, stride=1)
    assert np.isnan(shifts[0])
    assert shifts[1:] == pytest.approx([3.0, 3.0], abs=0.3)
    assert horizontal_shifts(frames, stride=2)[2] == pytest.approx(6.0, abs=0.5)


@pytest.fixture(scope="module")
def setup(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Tiny monitors and baselines trained on one nominal drive, and drives with truth."""
    root = tmp_path_factory.mktemp("evaluate")
    train = root / "train.mcap"
    simulate(train, SimConfig(seconds=14, seed=51, **SMALL, **WINDY))
    train_cfam([train], root / "cfam.pt", CfamTrainOptions(preset="small", epochs=1, quiet=True))
    train_sfam(
        [train],
        root / "sfam.pt",
        SfamTrainOptions(preset="small", epochs=1, adversarial_epochs=0, quiet=True),
    )
    train_regressor([train], root / "regressor.pt", RegressorOptions(epochs=2, quiet=True))
    result = runner.invoke(app, ["train", "motion", str(train), "--out", str(root / "motion.pt")])
    assert result.exit_code == 0, result.output
    assert "image-motion baseline u =" in result.stdout
    drives = {"train": train}
    for name, scenario, seed in (
        ("nominal", "nominal", 52),
        ("late-right", "late-right", 53),
        ("bias", "actuator-bias", 54),
    ):
        drives[name] = root / f"{name}.mcap"
        simulate(drives[name], SimConfig(scenario=scenario, seconds=24, seed=seed, **SMALL))
    return {"root": root, **drives}


def evaluate(setup: dict[str, Path], out: Path, *drives: Path) -> tuple[int, str, str]:
    root = setup["root"]
    result = runner.invoke(
        app,
        [
            "evaluate",
            *map(str, drives),
            "--out",
            str(out),
            "--cfam",
            str(root / "cfam.pt"),
            "--sfam",
            str(root / "sfam.pt"),
            "--regressor",
            str(root / "regressor.pt"),
            "--motion",
            str(root / "motion.pt"),
        ],
    )
    return result.exit_code, result.stdout, result.stderr


def test_evaluate_writes_the_tables_and_prints_them(setup: dict[str, Path], tmp_path: Path) -> None:
    untruthful = tmp_path / "copy.mcap"
    untruthful.write_bytes(setup["nominal"].read_bytes())
    out = tmp_path / "evaluation"
    code, stdout, stderr = evaluate(
        setup, out, setup["nominal"], setup["late-right"], setup["bias"], untruthful
    )
    assert code == 0, stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "anomon-forensics.json",
        "detection.csv",
        "evaluation.json",
        "evaluation.md",
        "false_alarms.csv",
        "nominal.csv",
        "roc.png",
    ]
    assert f"warning: {untruthful}: no .truth.json or labels file beside it; skipped" in stderr
    with (out / "detection.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    monitors = [
        "cfam",
        "cfam (k-of-n)",
        "sfam",
        "sfam (k-of-n)",
        "sensor",
        "sensor (k-of-n)",
        "regressor",
        "motion",
    ]
    assert [(r["monitor"], r["scenario"]) for r in rows] == [
        (m, s) for m in monitors for s in ("late-right", "actuator-bias")
    ]
    for row in rows:
        assert row["windows"] == "1"
        assert 0.0 <= float(row["frame_auroc"]) <= 1.0
        assert 0.0 <= float(row["hit_rate_at_1pct_fpr"]) <= 1.0
        assert float(row["recall"]) == int(row["detected"])
        # What catching the fault costs: a rate for a channel with one rule, none for sensor.
        at_full_recall = float(row["false_alarms_per_hour_at_full_recall"])
        if row["monitor"].startswith("sensor"):
            assert np.isnan(at_full_recall)
        elif row["detected"] == "1":  # its own level catches it: so does the highest that does
            assert at_full_recall >= 0.0
    expected = {(r["monitor"], r["scenario"]) for r in rows if r["expected"] == "True"}
    assert expected == {
        ("cfam", "late-right"),
        ("cfam (k-of-n)", "late-right"),
        ("regressor", "late-right"),
        ("sfam", "actuator-bias"),
        ("sfam (k-of-n)", "actuator-bias"),
        ("motion", "actuator-bias"),
    }
    # The same numbers under either rule where only the trigger differs.
    by_key = {(r["monitor"], r["scenario"]): r for r in rows}
    assert (
        by_key[("cfam", "late-right")]["frame_auroc"]
        == by_key[("cfam (k-of-n)", "late-right")]["frame_auroc"]
    )
    # Strict JSON: an unknown figure is null, never NaN.
    record = json.loads((out / "evaluation.json").read_text(), parse_constant=pytest.fail)
    assert [n["monitor"] for n in record["nominal"]] == [*monitors, "incidents"]
    assert record["nominal"][0]["drives"] == 1
    assert record["nominal"][0]["hours"] == pytest.approx(24 / 3600, rel=0.01)
    # Every false alarm is listed where it happened, as many as the nominal table counts.
    with (out / "false_alarms.csv").open() as stream:
        listed = list(csv.DictReader(stream))
    assert len(listed) == len(record["false_alarms"])
    for n in record["nominal"][:-1]:
        mine = [r for r in listed if r["monitor"] == n["monitor"]]
        assert len(mine) == n["false_alarms"]
        assert all(r["drive"] == str(setup["nominal"]) for r in mine)
        assert all(
            0 <= float(r["start_s"]) <= float(r["fired_s"]) <= float(r["end_s"]) for r in mine
        )
        if n["monitor"] in ("cfam", "sfam"):  # the monitors know their training range
            assert all(0 <= float(r["beyond_training_range"]) <= 1 for r in mine)
    # The last row counts the report's incidents: what analyze shows for the same drive.
    result = runner.invoke(
        app,
        [
            "analyze",
            str(setup["nominal"]),
            "--out",
            str(tmp_path / "report"),
            *("--cfam", str(setup["root"] / "cfam.pt"), "--sfam", str(setup["root"] / "sfam.pt")),
        ],
    )
    assert result.exit_code == 0, result.stderr
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    incidents = record["nominal"][-1]
    assert incidents["false_alarms"] == len(summary["incidents"])
    by_monitor = {n["monitor"]: n["false_alarms"] for n in record["nominal"]}
    channels = [by_monitor[c] for c in ("cfam", "sfam", "sensor")]
    assert incidents["false_alarms"] <= sum(channels)
    assert "| CFAM | late-right | controller | yes |" in stdout
    assert "| all channels (incidents) | 1 |" in stdout
    assert stdout == (out / "evaluation.md").read_text().split("drives.\n\n", 1)[1]


def test_evaluate_needs_a_drive_with_truth_and_a_monitor(
    setup: dict[str, Path], tmp_path: Path
) -> None:
    lonely = tmp_path / "lonely.mcap"
    lonely.write_bytes(setup["nominal"].read_bytes())
    code, _, stderr = evaluate(setup, tmp_path / "out", lonely)
    assert code == 2
    assert stderr.strip().splitlines() == [
        "error: none of the drives has a .truth.json or .labels.csv/.labels.json beside it; "
        "nothing to evaluate"
    ]
    assert not (tmp_path / "out").exists()
    result = runner.invoke(app, ["evaluate", str(setup["nominal"]), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    assert "give at least one monitor" in result.stderr
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(setup["nominal"].read_bytes())
    bad.with_name(bad.name + ".truth.json").write_text("{not json")
    code, _, stderr = evaluate(setup, tmp_path / "out", bad)
    assert code == 2
    assert len(stderr.strip().splitlines()) == 1
    assert "not a readable simulator truth file" in stderr


def test_the_regressor_learns_the_command(setup: dict[str, Path]) -> None:
    monitor = RegressorMonitor.load(setup["root"] / "regressor.pt")
    frames = load_frames([setup["train"]], (SIZE, SIZE))
    torch.manual_seed(0)
    untrained = RegressorMonitor({**monitor.record, "state_dict": SteeringRegressor().state_dict()})
    trained_error = np.mean(monitor.score(frames.images, frames.steering) ** 2)
    untrained_error = np.mean(untrained.score(frames.images, frames.steering) ** 2)
    assert trained_error < 0.5 * untrained_error
    stamps, scores = monitor.score_drive(setup["train"])
    assert stamps.shape == scores.shape == (len(frames),)


def test_the_baselines_calibrate_like_the_monitors(setup: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "motion.pt"
    nominal = setup["nominal"]
    result = runner.invoke(
        app, ["calibrate", str(setup["root"] / "motion.pt"), str(nominal), "--out", str(out)]
    )
    assert result.exit_code == 0, result.stderr
    assert "MOTION calibrated for 1 false alarm(s) per hour" in result.stdout
    calibrated = MotionMonitor.load(out)
    before = MotionMonitor.load(setup["root"] / "motion.pt")
    _, residual = before.score_drive(nominal)
    expected = calibrate_monitor([residual], None, before.frame_interval_ns, 1.0)
    assert_nested_close(calibrated.record["detection"], expected)
    assert calibrated.rule == stored_rule({"detection": expected})


@pytest.mark.slow
def test_evaluate_reads_an_engineers_labels(setup: dict[str, Path], tmp_path: Path) -> None:
    """A real drive has no simulator truth: its fault, labelled by hand in seconds from the
    first frame, is scored exactly as the simulator's truth scores it."""
    truth = json.loads(setup["late-right"].with_name("late-right.mcap.truth.json").read_text())
    (fault,) = truth["fault_intervals"]
    first_ns = truth["frames"]["stamp_ns"][0]
    labelled = tmp_path / "drive.mcap"
    labelled.write_bytes(setup["late-right"].read_bytes())
    start, end = ((fault[k] - first_ns) / 1e9 for k in ("start_ns", "end_ns"))
    labelled.with_name("drive.mcap.labels.csv").write_text(
        f"start,end,fault_class,note\n{start},{end},controller,turned in late\n"
    )
    nominal = tmp_path / "quiet.mcap"
    nominal.write_bytes(setup["nominal"].read_bytes())
    nominal.with_name("quiet.mcap.labels.json").write_text("[]")
    code, _, stderr = evaluate(setup, tmp_path / "mine", labelled, nominal)
    assert code == 0, stderr
    code, _, stderr = evaluate(setup, tmp_path / "sim", setup["late-right"], setup["nominal"])
    assert code == 0, stderr
    mine = json.loads((tmp_path / "mine" / "evaluation.json").read_text())
    sim = json.loads((tmp_path / "sim" / "evaluation.json").read_text())
    assert [r["scenario"] for r in mine["detection"]] == ["controller"] * len(mine["detection"])
    for ours, theirs in zip(mine["detection"], sim["detection"], strict=True):
        assert ours["monitor"] == theirs["monitor"]
        assert ours["expected"] == theirs["expected"]
        for key in ("detected", "frame_auroc", "hit_rate_at_1pct_fpr"):
            assert ours[key] == pytest.approx(theirs[key], abs=0.02)
    assert mine["nominal"] == sim["nominal"]
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(setup["nominal"].read_bytes())
    bad.with_name("bad.mcap.labels.csv").write_text("start,end,fault_class\n1,2,gremlins\n")
    code, _, stderr = evaluate(setup, tmp_path / "bad", bad)
    assert code == 2
    assert "fault 1 has fault_class 'gremlins'" in stderr
    assert len(stderr.strip().splitlines()) == 1


def test_a_false_alarm_is_an_incident_not_a_rising_edge() -> None:
    rule = TriggerRule("cusum", 1.0, level=2.0)
    score = np.zeros(30)
    score[5:9] = 2.0  # the statistic climbs to 4 ...
    # ... falls under the level (3, 2, 1) and is over it again (2.5) before it ever rested
    score[12] = 2.5
    score[20] = 5.0  # a second alarm, after the statistic rested at 0
    scores = ChannelScores.of(score, rule)
    assert alarm_onsets(scores.trigger) == 3
    assert scores.alarms == 2


def test_false_alarms_are_listed_where_their_evidence_began_and_the_trigger_fired() -> None:
    rule = TriggerRule("cusum", 1.0, level=2.0)
    score = np.zeros(30)
    score[5:9] = 2.0  # evidence from frame 5; the statistic passes 2 at frame 6
    score[12] = 2.5  # over the level again before it rested: the same alarm, to frame 12
    score[20] = 5.0  # a second alarm at frame 20, over the level until 22 (4, 3, 2)
    stamp_ns = np.arange(30, dtype=np.int64) * 100_000_000 + 7 * 10**9  # 10 Hz
    beyond = np.zeros(30, dtype=bool)
    beyond[5:8] = True  # 3 of the first alarm's 8 frames steer beyond the training range
    scored = replace(ChannelScores.of(score, rule), beyond=beyond)
    nominal = ScoredDrive(Path("n.mcap"), "nominal", [], stamp_ns, {"cfam": scored})
    faulty = ScoredDrive(
        Path("f.mcap"), "late-right", [], stamp_ns, {"cfam": ChannelScores.of(score, rule)}
    )
    rows = false_alarm_rows(EvaluationSet([nominal, faulty], ["cfam"]))
    assert rows == [
        FalseAlarmRow("cfam", "n.mcap", 0.5, 0.6, 1.2, 2.5, 0.375),
        FalseAlarmRow("cfam", "n.mcap", 2.0, 2.0, 2.2, 5.0, 0.0),
    ]
    # Without the training range (the sensor channel, a baseline) the share is unknown.
    plain = ScoredDrive(
        Path("n.mcap"), "nominal", [], stamp_ns, {"cfam": ChannelScores.of(score, rule)}
    )
    unknown = false_alarm_rows(EvaluationSet([plain], ["cfam"]))
    assert all(np.isnan(r.beyond_training_range) for r in unknown)
