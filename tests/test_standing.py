"""A vehicle standing still: its camera repeats its scene as a frozen camera does, and its
commands move nothing, so no monitor judges those frames (``align.standing_mask``)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import SMALL
from typer.testing import CliRunner

from anomon_forensics import align
from anomon_forensics.cli import app
from anomon_forensics.detection import coverage
from anomon_forensics.drive import DriveOptions, open_drive
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.data import load_frames

STOP_S = 4.0


@pytest.fixture(scope="module")
def stop_drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("stop") / "stop.mcap"
    simulate(path, SimConfig(seconds=14, seed=44, stop_s=STOP_S, **SMALL))
    return path


def test_the_simulated_vehicle_brakes_stands_and_drives_on(stop_drive: Path) -> None:
    truth = json.loads(stop_drive.with_name(stop_drive.name + ".truth.json").read_text())
    speed = np.asarray(truth["frames"]["speed_m_s"])
    offset = np.asarray(truth["frames"]["lateral_offset_m"])
    hz = 20.0
    standing = speed == 0.0
    assert standing.sum() / hz == pytest.approx(STOP_S, abs=0.25)
    first, last = np.flatnonzero(standing)[[0, -1]]
    assert (first + last) / 2 / hz == pytest.approx(14 / 2, abs=0.5)  # around the middle
    assert speed[0] == pytest.approx(8.0)
    assert speed[-1] > 4.0  # it drives on after
    # Standing, the crosswind does not push it along: it stays where it stopped.
    assert np.ptp(offset[first : last + 1]) < 1e-9


def test_the_plan_reads_the_speed_from_the_steering_message(stop_drive: Path) -> None:
    with open_drive(stop_drive) as drive:
        plan = drive.plan
    truth = json.loads(stop_drive.with_name(stop_drive.name + ".truth.json").read_text())
    assert plan.speed is not None
    standing_truth = np.asarray(truth["frames"]["speed_m_s"]) < align.STANDING_M_S
    # The command in force at a frame is at most one command period old.
    assert abs(int(plan.standing.sum()) - int(standing_truth.sum())) <= 1
    assert plan.quality.standing_frames == int(plan.standing.sum())


def test_a_speed_field_that_never_moves_is_no_speed() -> None:
    assert not align.is_speed(np.zeros(50))
    assert not align.is_speed(np.full(50, np.nan))
    assert not align.is_speed(None)
    assert align.is_speed(np.r_[np.zeros(10), 1.5])
    assert align.is_speed(np.r_[-2.0, np.zeros(10)])  # reversing is moving
    np.testing.assert_array_equal(
        align.standing_mask(np.array([0.0, 0.05, -0.05, 0.2, np.nan])),
        [True, True, True, False, False],
    )


def test_training_leaves_the_stand_out_and_starts_again_after_it(stop_drive: Path) -> None:
    frames = load_frames([stop_drive], (32, 32))
    with open_drive(stop_drive) as drive:
        plan = drive.plan
    assert len(frames.steering) == len(plan) - int(plan.standing.sum())
    resumed = np.flatnonzero(np.diff(plan.standing.astype(int)) == -1)[0] + 1
    kept = np.flatnonzero(~plan.standing)
    assert frames.after_gap[np.searchsorted(kept, resumed)]


@pytest.fixture(scope="module")
def stop_report(
    tiny_monitors: dict[str, Path], stop_drive: Path, tmp_path_factory: pytest.TempPathFactory
) -> tuple[Path, str]:
    """The stop drive analysed with the tiny monitors: the report folder and stderr."""
    out = tmp_path_factory.mktemp("stop_report") / "report"
    models = ["--cfam", str(tiny_monitors["cfam"]), "--sfam", str(tiny_monitors["sfam"])]
    result = CliRunner().invoke(app, ["analyze", str(stop_drive), "--out", str(out), *models])
    assert result.exit_code in (0, 1), result.output
    return out, result.stderr


def test_analyze_judges_no_frame_of_the_stand_and_says_so(
    stop_report: tuple[Path, str], stop_drive: Path
) -> None:
    out = stop_report[0]
    with open_drive(stop_drive) as drive:
        standing = drive.plan.standing
    rows = list(csv.DictReader((out / "frames.csv").open()))
    assert len(rows) == standing.size
    for row, still in zip(rows, standing, strict=True):
        if still:
            assert row["cfam_deviation"] == row["sfam_deviation"] == row["sensor_score"] == ""
            assert row["trigger"] in ("0", "False", "false")
    summary = json.loads((out / "summary.json").read_text())
    examined = summary["examined"]
    assert examined["standing_frames"] == int(standing.sum()) > 0
    assert summary["data_quality"]["standing_frames"] == int(standing.sum())
    assert examined["camera_frames"] == standing.size - int(standing.sum())
    assert "standing still, not judged" in examined["text"]
    for incident in summary["incidents"]:
        stand_s = np.flatnonzero(standing)[[0, -1]] / 20.0
        assert incident["end_s"] < stand_s[0] or incident["start_s"] > stand_s[1]


def test_inspect_counts_the_stand(stop_drive: Path) -> None:
    result = CliRunner().invoke(app, ["inspect", str(stop_drive), "--align"])
    assert result.exit_code == 0, result.output
    with open_drive(stop_drive) as drive:
        standing = int(drive.plan.standing.sum())
    assert f"standing still (not judged): {standing} frames" in result.output


def test_a_model_knows_the_speeds_it_was_trained_at(tiny_monitors: dict[str, Path]) -> None:
    import torch

    for kind in ("cfam", "sfam"):
        record = torch.load(tiny_monitors[kind], weights_only=True)
        # The simulator's vehicle cruises at a constant 8 m/s.
        assert record["speed"] == {"low": pytest.approx(8.0), "high": pytest.approx(8.0)}


def test_driving_slower_or_faster_than_trained_is_beyond_the_range() -> None:
    record = {
        "steering": {"low": -1.0, "high": 1.0, "grid_size": 21},
        "speed": {"low": 8.0, "high": 8.0},
    }
    speed = np.array([8.0, 7.5, 7.0, 9.0, -9.0, 0.0, np.nan])
    np.testing.assert_array_equal(
        coverage.beyond_speed(speed, record), [False, False, True, True, True, False, False]
    )
    steering = np.zeros(speed.size)
    np.testing.assert_array_equal(
        coverage.beyond_range(steering, record, speed), coverage.beyond_speed(speed, record)
    )
    # A model file that does not know its speeds marks none.
    del record["speed"]
    assert not coverage.beyond_range(steering, record, speed).any()


def test_analyze_marks_the_braking_as_slower_than_trained(
    stop_report: tuple[Path, str], stop_drive: Path
) -> None:
    out, stderr = stop_report
    assert "go slower or faster than the CFAM model was trained at (7.2 .. 8.8 m/s)" in stderr
    with open_drive(stop_drive) as drive:
        plan = drive.plan
    assert plan.speed is not None
    rows = list(csv.DictReader((out / "frames.csv").open()))
    flagged = np.array([row["cfam_beyond_range"] == "1" for row in rows])
    slow = (np.abs(plan.speed) < 7.2) & ~plan.standing
    np.testing.assert_array_equal(flagged, slow)
    assert slow.sum() > 20  # braking from 8 m/s at 2.5 m/s^2 and starting again take seconds


def test_evaluate_counts_only_the_driving_as_nominal_hours(
    tiny_monitors: dict[str, Path], stop_drive: Path, tmp_path: Path
) -> None:
    out = tmp_path / "evaluation"
    result = CliRunner().invoke(
        app, ["evaluate", str(stop_drive), "--out", str(out), "--cfam", str(tiny_monitors["cfam"])]
    )
    assert result.exit_code == 0, result.output
    evaluation = json.loads((out / "evaluation.json").read_text())
    with open_drive(stop_drive) as drive:
        plan = drive.plan
    span_s = (plan.stamp_ns[-1] - plan.stamp_ns[0]) / 1e9
    stand_s = plan.standing.sum() * plan.quality.median_frame_interval_ns / 1e9
    row = next(r for r in evaluation["nominal"] if r["monitor"] == "cfam")
    assert row["hours"] == pytest.approx((span_s - stand_s) / 3600, abs=1e-4)
    assert stand_s > 3.5


def test_speed_field_none_judges_every_frame_and_a_missing_one_is_refused(
    tiny_monitors: dict[str, Path], stop_drive: Path, tmp_path: Path
) -> None:
    models = ["--cfam", str(tiny_monitors["cfam"])]
    out = tmp_path / "all"
    args = ["analyze", str(stop_drive), "--out", str(out), *models, "--speed-field", "none"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code in (0, 1), result.output
    examined = json.loads((out / "summary.json").read_text())["examined"]
    assert examined["standing_frames"] == 0
    assert examined["scored_frames"] == examined["camera_frames"] > 0
    missing = tmp_path / "missing"
    args = ["analyze", str(stop_drive), "--out", str(missing), *models]
    result = CliRunner().invoke(app, [*args, "--speed-field", "drive.velocity"])
    assert result.exit_code == 2
    assert "drive.velocity" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not missing.exists()


def test_a_few_frames_braking_do_not_widen_the_trained_speeds() -> None:
    from anomon_forensics.train.common import speed_range
    from anomon_forensics.train.data import FrameSet

    speed = np.r_[np.full(96, 8.0), np.linspace(6.0, 0.5, 4)]  # 4 % of them braking
    frames = FrameSet(*(np.zeros(speed.size) for _ in range(8)), 50_000_000, [], speed=speed)
    assert speed_range(frames) == {"speed": {"low": pytest.approx(8.0), "high": 8.0}}
    assert speed_range(FrameSet(*(np.zeros(3) for _ in range(8)), 50_000_000, [])) == {}


def stop_drive_with_speed_topic(folder: Path, topic: str, msgtype: str) -> Path:
    """The stop drive again, its speed on ``topic`` of ``msgtype`` and 0 in the steering
    message."""
    path = folder / "stop.mcap"
    config = SimConfig(
        seconds=14, seed=44, stop_s=STOP_S, speed_topic=topic, speed_type=msgtype, **SMALL
    )
    simulate(path, config)
    return path


@pytest.fixture(scope="module")
def speed_topic_drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("speed_topic")
    return stop_drive_with_speed_topic(folder, "/vehicle/speed", "std_msgs/msg/Float64")


def test_a_speed_topic_of_its_own_marks_the_same_stand(
    stop_drive: Path, speed_topic_drive: Path
) -> None:
    with open_drive(stop_drive) as drive:
        expected = drive.plan.standing
    with open_drive(speed_topic_drive, DriveOptions(speed_topic="/vehicle/speed")) as drive:
        plan = drive.plan
    # The speed topic is not taken for a second steering topic.
    assert plan.selection.steering_topic == "/vehicle/cmd"
    np.testing.assert_array_equal(plan.standing, expected)
    # The steering message's speed is 0 throughout here: no speed, no stand.
    steering_only = DriveOptions(steering_topic="/vehicle/cmd")
    with open_drive(speed_topic_drive, steering_only) as drive:
        assert drive.plan.speed is None
        assert not drive.plan.standing.any()


@pytest.mark.parametrize(
    ("options", "needle"),
    [
        (["--speed-topic", "/vehicle/odometry"], "/vehicle/odometry"),
        (["--speed-topic", "/vehicle/speed", "--speed-field", "velocity"], "velocity"),
    ],
)
def test_a_speed_topic_that_is_not_there_is_refused(
    tiny_monitors: dict[str, Path],
    speed_topic_drive: Path,
    tmp_path: Path,
    options: list[str],
    needle: str,
) -> None:
    out = tmp_path / "r"
    args = ["analyze", str(speed_topic_drive), "--out", str(out), "--cfam"]
    result = CliRunner().invoke(app, [*args, str(tiny_monitors["cfam"]), *options])
    assert result.exit_code == 2
    assert needle in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not out.exists()


@pytest.fixture(scope="module")
def odometry_drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("odometry")
    return stop_drive_with_speed_topic(folder, "/localization/odometry", "nav_msgs/msg/Odometry")


def test_a_lone_odometry_topic_gives_the_speed_unnamed(
    stop_drive: Path, odometry_drive: Path
) -> None:
    with open_drive(stop_drive) as drive:
        expected = drive.plan.standing
        own = drive.plan.selection
    assert (own.speed_topic, own.speed_field) == ("/vehicle/cmd", "drive.speed")
    with open_drive(odometry_drive) as drive:
        plan = drive.plan
    assert (plan.selection.speed_topic, plan.selection.speed_field) == (
        "/localization/odometry",
        "twist.twist.linear",
    )
    np.testing.assert_array_equal(plan.standing, expected)
    assert plan.warnings == []
    # Named away, it is not read: the steering message's speed of 0 is no speed.
    with open_drive(odometry_drive, DriveOptions(speed_field="none")) as drive:
        assert drive.plan.speed is None
        assert drive.plan.selection.speed_topic is None
    result = CliRunner().invoke(app, ["inspect", str(odometry_drive), "--align"])
    assert result.exit_code == 0, result.output
    assert "speed: from /localization/odometry (twist.twist.linear)" in result.output
    assert f"standing still (not judged): {int(expected.sum())} frames" in result.output


def test_the_topics_role_names_odometry_as_speed(odometry_drive: Path) -> None:
    result = CliRunner().invoke(app, ["inspect", str(odometry_drive), "--json"])
    assert result.exit_code == 0, result.output
    roles = {t["topic"]: t["role"] for t in json.loads(result.stdout)["topics"]}
    assert roles["/localization/odometry"] == "speed"
    assert roles["/vehicle/cmd"] == "steering"


def test_two_odometry_topics_are_for_the_user_to_choose(tmp_path: Path) -> None:
    from anomon_forensics.writers import LogWriter, stamp

    path = tmp_path / "two_odometry.mcap"
    image = cv2.imencode(".jpg", np.full((48, 64, 3), 128, np.uint8))[1].tobytes()
    with LogWriter(path, "mcap") as writer:
        writer.add_topic("/camera", "sensor_msgs/msg/CompressedImage")
        writer.add_topic("/steer", "std_msgs/msg/Float64")
        for topic in ("/odom", "/gnss/odom"):
            writer.add_topic(topic, "nav_msgs/msg/Odometry")
        for i in range(40):
            t = 1_000_000_000 + i * 50_000_000
            header = {"stamp": stamp(t), "frame_id": "x"}
            writer.write("/camera", t, {"header": header, "format": "jpeg", "data": image})
            writer.write("/steer", t, {"data": 0.0})
            speed = 0.0 if 10 <= i < 30 else 5.0
            # The second gives its velocity in the world's frame, heading north.
            for topic, linear in (("/odom", (speed, 0.0)), ("/gnss/odom", (0.0, speed))):
                twist = {"twist": {"linear": {"x": linear[0], "y": linear[1], "z": 0.0}}}
                writer.write(topic, t, {"header": header, "twist": twist})
    with open_drive(path) as drive:
        assert drive.plan.speed is None
        assert any("/gnss/odom, /odom" in w and "--speed-topic" in w for w in drive.plan.warnings)
    result = CliRunner().invoke(app, ["inspect", str(path), "--align"])
    assert result.exit_code == 0, result.output
    assert "--speed-topic" in result.stderr
    assert "speed: none read" in result.stdout
    for topic in ("/odom", "/gnss/odom"):
        with open_drive(path, DriveOptions(speed_topic=topic)) as drive:
            assert drive.plan.selection.speed_topic == topic
            assert int(drive.plan.standing.sum()) == 20
            assert drive.plan.warnings == []
    # One component named: the world-frame north velocity's x never moves, so no speed.
    named = DriveOptions(speed_topic="/gnss/odom", speed_field="twist.twist.linear.x")
    with open_drive(path, named) as drive:
        assert drive.plan.speed is None


def test_a_velocity_vector_gives_its_planar_length() -> None:
    from anomon_forensics.ingest.decode import speed_value

    message = {"twist": {"twist": {"linear": {"x": 3.0, "y": -4.0, "z": 9.0}}}}
    assert speed_value(message, "twist.twist.linear") == pytest.approx(5.0)
    assert speed_value(message, "twist.twist.linear.y") == -4.0
    assert np.isnan(speed_value(message, "twist.twist"))  # a message, not a number
    assert np.isnan(speed_value(message, "twist.angular"))
    assert np.isnan(speed_value({"v": {"x": "fast", "y": 0.0}}, "v"))  # not numbers
    with pytest.raises(KeyError):
        speed_value(message, "twist.angular", strict=True)
