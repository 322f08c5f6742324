from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from typer.testing import CliRunner

from anomon_forensics import open_drive
from anomon_forensics.cli import app
from anomon_forensics.simulate import SCENARIOS, SimConfig, simulate
from anomon_forensics.simulate.variants import VARIANTS

SMALL = {"seconds": 24.0, "width": 80, "height": 60}


def frames_of(truth: dict[str, Any]) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in truth["frames"].items()}


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, dict[str, Any]]]:
    out = tmp_path_factory.mktemp("sim")
    made = {}
    for scenario in SCENARIOS:
        path = out / f"{scenario}.mcap"
        made[scenario] = (path, simulate(path, SimConfig(scenario=scenario, seed=4, **SMALL)))
    return made


def decoded(path: Path) -> tuple[np.ndarray, np.ndarray]:
    with open_drive(path) as drive:
        images = np.concatenate([b.images for b in drive.batches(size=(80, 60))])
        return images, drive.plan.steering


def test_same_seed_same_content(tmp_path: Path) -> None:
    config = SimConfig(scenario="actuator-bias", seed=11, **SMALL)
    first = simulate(tmp_path / "a.mcap", config)
    second = simulate(tmp_path / "b.mcap", config)
    assert first["frames"] == second["frames"]
    assert first["fault_intervals"] == second["fault_intervals"]
    images_a, steering_a = decoded(tmp_path / "a.mcap")
    images_b, steering_b = decoded(tmp_path / "b.mcap")
    np.testing.assert_array_equal(images_a, images_b)
    np.testing.assert_array_equal(steering_a, steering_b)
    other, _ = decoded(simulate_path(tmp_path / "c.mcap", SimConfig(seed=12, **SMALL)))
    assert not np.array_equal(other, images_a)


def simulate_path(path: Path, config: SimConfig) -> Path:
    simulate(path, config)
    return path


def window_of(truth: dict[str, Any]) -> np.ndarray:
    return frames_of(truth)["in_fault"].astype(bool)


def test_nominal_stays_in_lane_with_no_fault(drives: dict[str, Any]) -> None:
    _, truth = drives["nominal"]
    f = frames_of(truth)
    assert truth["fault_intervals"] == []
    assert truth["monitors"] == []
    assert np.abs(f["lateral_offset_m"]).max() < 0.5
    np.testing.assert_array_equal(f["recorded"], f["executed"])
    np.testing.assert_array_equal(f["recorded"], f["intended"])  # no controller fault
    assert (f["curvature"] > 0.005).any() or (f["curvature"] < -0.005).any()


def test_late_right_holds_straight_into_a_right_bend_and_leaves_the_lane(
    drives: dict[str, Any],
) -> None:
    _, truth = drives["late-right"]
    f, inside = frames_of(truth), window_of(truth)
    assert 38 <= inside.sum() <= 42  # 2 s at 20 Hz
    assert np.all(f["recorded"][inside] == 0.0)
    assert np.mean(f["curvature"][inside] < -0.005) > 0.8  # the road bends right
    before = np.arange(inside.size) < np.argmax(inside)
    assert np.abs(f["lateral_offset_m"][before]).max() < 0.85
    assert f["lateral_offset_m"][inside].max() > 1.0  # drifted left, out of its lane
    np.testing.assert_array_equal(f["recorded"], f["executed"])  # a controller fault
    # the nominal controller would have turned right, ever harder as the car drifted
    np.testing.assert_array_equal(f["recorded"][before], f["intended"][before])
    assert np.all(f["intended"][inside][5:] < -0.05)
    assert f["intended"][inside][-1] < f["intended"][inside][5]
    assert truth["monitors"] == ["cfam"]


def test_early_left_turns_left_on_a_straight(drives: dict[str, Any]) -> None:
    _, truth = drives["early-left"]
    f, inside = frames_of(truth), window_of(truth)
    assert np.all(f["recorded"][inside] == pytest.approx(0.3))
    assert np.abs(f["curvature"][inside]).max() < 0.01
    assert f["lateral_offset_m"][inside].max() > 1.0
    np.testing.assert_array_equal(f["recorded"], f["executed"])


def test_stale_command_keeps_a_bends_command_onto_the_straight(drives: dict[str, Any]) -> None:
    _, truth = drives["stale-command"]
    f, inside = frames_of(truth), window_of(truth)
    onset = int(np.argmax(inside))
    held = np.unique(f["recorded"][inside])
    assert held.size == 1  # one command
    assert abs(held[0]) > 0.05  # still turning
    assert abs(held[0] - f["recorded"][onset - 1]) < 0.01  # the last one before the fault
    assert abs(f["curvature"][onset]) > 0.005  # it starts in the bend
    assert np.abs(f["curvature"][inside][-3:]).max() < 1e-3  # and ends on the straight
    assert np.abs(f["lateral_offset_m"][:onset]).max() < 0.5
    assert np.abs(f["lateral_offset_m"][onset : onset + 60]).max() > 0.9  # turned off the lane
    np.testing.assert_array_equal(f["recorded"], f["executed"])  # a controller fault
    assert truth["monitors"] == ["cfam"]
    assert truth["fault_intervals"][0]["fault_class"] == "controller"


@pytest.mark.parametrize("scenario", ["actuator-stuck", "actuator-bias", "low-friction"])
def test_system_faults_differ_from_the_record_only_inside_the_window(
    drives: dict[str, Any], scenario: str
) -> None:
    _, truth = drives[scenario]
    f, inside = frames_of(truth), window_of(truth)
    differs = np.abs(f["recorded"] - f["executed"]) > 1e-9
    assert inside.sum() >= 38
    assert not differs[~inside].any()
    assert differs[inside].mean() > 0.8
    assert truth["monitors"] == ["sfam"]


def test_sensor_faults_alter_only_the_images_inside_the_window(drives: dict[str, Any]) -> None:
    for scenario in ("frozen-camera", "blackout", "noise"):
        path, truth = drives[scenario]
        f, inside = frames_of(truth), window_of(truth)
        np.testing.assert_array_equal(f["recorded"], f["executed"])
        images, _ = decoded(path)
        faulty, clean = images[inside].astype(float), images[~inside].astype(float)
        if scenario == "frozen-camera":
            assert np.abs(np.diff(faulty, axis=0)).max() < 3  # the same frame, again
        elif scenario == "blackout":
            assert faulty.mean() < 10
            assert clean.mean() > 60
        else:
            roughness = lambda x: np.abs(np.diff(x, axis=2)).mean()  # noqa: E731
            assert roughness(faulty) > 3 * roughness(clean)


@pytest.mark.parametrize("fmt", ["mcap", "ros1", "ros2"])
def test_every_format_reads_back_with_the_truths_frames_and_commands(
    tmp_path: Path, fmt: str
) -> None:
    truth = simulate(tmp_path / "drive", SimConfig(scenario="late-right", seed=2, **SMALL), fmt)
    log = tmp_path / truth["log"]
    assert (tmp_path / f"{truth['log']}.truth.json").is_file()
    with open_drive(log) as drive:
        plan = drive.plan
        f = frames_of(truth)
        assert plan.stamp_ns.tolist() == f["stamp_ns"].tolist()
        np.testing.assert_allclose(plan.steering, f["recorded"], atol=1e-6)
        assert sum(b.images.shape[0] for b in drive.batches(size=(80, 60))) == len(plan)


def test_raw_images_round_trip(tmp_path: Path) -> None:
    config = SimConfig(seconds=4.0, width=64, height=48, raw=True, seed=1)
    truth = simulate(tmp_path / "raw.mcap", config)
    assert truth["camera_topic"] == "/camera/image_raw"
    with open_drive(tmp_path / "raw.mcap") as drive:
        assert drive.plan.selection.camera_type.endswith("sensor_msgs/Image")
        assert len(drive.plan) == 80


def test_corridor_environment(tmp_path: Path) -> None:
    truth = simulate(
        tmp_path / "c.mcap",
        SimConfig(environment="corridor", scenario="late-right", seed=5, **SMALL),
    )
    f, inside = frames_of(truth), window_of(truth)
    assert inside.sum() >= 38
    assert np.mean(f["curvature"][inside] < -0.02) > 0.5


runner = CliRunner()


def test_simulate_command_writes_log_and_truth(tmp_path: Path) -> None:
    out = tmp_path / "drive.mcap"
    args = ["simulate", str(out), "--scenario", "late-right", "--seconds", "24", "--size", "80x60"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.stderr
    assert "late-right fault" in result.stdout
    assert "cfam" in result.stdout
    truth = json.loads((tmp_path / "drive.mcap.truth.json").read_text())
    assert truth["scenario"] == "late-right"
    assert len(truth["fault_intervals"]) == 1
    again = runner.invoke(app, args)
    assert again.exit_code == 2
    assert "already exists" in again.stderr
    inspected = runner.invoke(app, ["inspect", str(out), "--json"])
    assert json.loads(inspected.stdout)["camera"]["picked"] == "/camera/image/compressed"


@pytest.mark.parametrize(
    ("option", "value", "needle"),
    [
        ("--scenario", "sideways", "unknown scenario"),
        ("--format", "zip", "--format"),
        ("--size", "big", "--size"),
        ("--environment", "moon", "--environment"),
        ("--dither", "2", "--dither"),
        ("--stop-s", "40", "--stop-s must be between 0 and half of --seconds"),
        ("--vehicle", "bus", "--vehicle must be one of sedan, van, compact, shuttle"),
    ],
)
def test_simulate_bad_options(tmp_path: Path, option: str, value: str, needle: str) -> None:
    result = runner.invoke(app, ["simulate", str(tmp_path / "x.mcap"), option, value])
    assert result.exit_code == 2
    assert needle in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_two_faults_in_one_drive(tmp_path: Path) -> None:
    truth = simulate(
        tmp_path / "both.mcap",
        SimConfig(scenario="late-right+actuator-stuck", seconds=50, seed=5, width=64, height=48),
    )
    kinds = [f["kind"] for f in truth["fault_intervals"]]
    assert kinds == ["late-right", "actuator-stuck"]
    first, second = truth["fault_intervals"]
    assert first["end_s"] < second["start_s"]
    assert truth["monitors"] == ["cfam", "sfam"]
    f = frames_of(truth)
    assert set(f["fault_kind"].tolist()) == {"", "late-right", "actuator-stuck"}
    stuck = f["fault_kind"] == "actuator-stuck"
    differs = np.abs(f["recorded"] - f["executed"]) > 1e-9
    assert not differs[~stuck].any()
    assert differs[stuck].mean() > 0.8


def test_crosswind_moves_the_vehicle_sideways_without_turning_it() -> None:
    from anomon_forensics.simulate.vehicle import VehicleConfig, VehicleState, step

    config = VehicleConfig()
    pushed = VehicleState(x=0.0, y=0.0, yaw=0.0, speed=8.0)
    calm = VehicleState(x=0.0, y=0.0, yaw=0.0, speed=8.0)
    for _ in range(100):  # 0.5 s, wheels straight
        step(pushed, 0.0, 0.005, config, push_m_s=2.0)
        step(calm, 0.0, 0.005, config)
    assert pushed.yaw == calm.yaw == 0.0  # the wheels, and so the heading, do what was commanded
    assert pushed.y == pytest.approx(1.0)  # 2 m/s to the left for 0.5 s
    assert pushed.x == pytest.approx(calm.x)


def test_dither_decouples_steering_from_the_road_and_is_still_executed(
    drives: dict[str, Any], tmp_path: Path
) -> None:
    from anomon_forensics.simulate.dither import LIMIT

    _, plain = drives["nominal"]
    dithered = simulate(tmp_path / "d.mcap", SimConfig(seed=4, dither=0.15, **SMALL))
    f, g = frames_of(plain), frames_of(dithered)
    assert dithered["fault_intervals"] == []
    np.testing.assert_array_equal(g["recorded"], g["executed"])  # the vehicle does as told
    assert np.abs(g["recorded"]).max() <= LIMIT
    np.testing.assert_array_equal(f["curvature"][:5], g["curvature"][:5])  # the same road
    # The controller's commands follow the road's curvature; dithered ones much less.
    follows = np.corrcoef(f["recorded"], f["curvature"])[0, 1]
    assert follows > 0.8
    assert np.corrcoef(g["recorded"], g["curvature"])[0, 1] < follows - 0.15
    # Some stretches hold one constant command (a "set" segment), whatever the road does.
    steady = np.abs(np.diff(g["recorded"])) < 1e-12
    assert steady.mean() > 0.1


def test_no_dither_is_the_controller_itself() -> None:
    from anomon_forensics.simulate.dither import Dither

    none = Dither(0.0, 60.0, seed=3)
    assert [none.command(t, c) for t, c in [(0.0, 0.7), (1.0, -0.2)]] == [0.7, -0.2]
    some = Dither(0.2, 60.0, seed=3)
    commands = [some.command(t / 10, 0.05) for t in range(600)]
    assert {s.mode for s in some.segments} == {"free", "offset", "set"}
    assert max(abs(c) for c in commands) <= 0.25  # 0.05 offset by at most 0.2, or set to 0.2
    assert 0.2 < np.mean([c == 0.05 for c in commands]) < 0.8  # left alone some of the time


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_vehicle_variants_record_their_camera_rate_and_steering_units(
    tmp_path: Path, name: str
) -> None:
    chosen = VARIANTS[name]
    path = tmp_path / f"{name}.mcap"
    truth = simulate(path, SimConfig(seconds=6, seed=21, vehicle=name))
    with open_drive(path) as drive:
        plan = drive.plan
        (batch,) = list(drive.batches(size=(64, 48), batch_size=500, only=[0]))
    assert truth["vehicle_variant"] == chosen.as_dict()
    assert len(plan) == int(6 * chosen.camera_hz)
    assert plan.quality.median_frame_interval_ns == pytest.approx(1e9 / chosen.camera_hz, rel=0.02)
    recorded = np.asarray(truth["frames"]["recorded"])
    # The log holds the normalised command in the variant's units.
    steering = plan.steering[np.isfinite(plan.steering)]
    assert np.abs(steering).max() == pytest.approx(
        np.abs(recorded).max() * chosen.steering_scale, rel=0.2
    )
    assert batch.images.shape == (1, 48, 64, 3)
    assert truth["config"]["width"] == chosen.width
    assert truth["config"]["height"] == chosen.height


def test_a_variant_drives_another_vehicle_on_the_same_road(tmp_path: Path) -> None:
    sedan = simulate(tmp_path / "b.mcap", SimConfig(seed=5, seconds=4))
    van = simulate(tmp_path / "c.mcap", SimConfig(seed=5, seconds=4, vehicle="van"))
    images_sedan, _ = decoded(tmp_path / "b.mcap")
    images_van, _ = decoded(tmp_path / "c.mcap")
    assert images_van.shape[0] > images_sedan.shape[0]  # 30 Hz against 20 Hz
    assert van["vehicle"]["wheelbase_m"] == VARIANTS["van"].vehicle["wheelbase_m"]
    assert sedan["vehicle"]["wheelbase_m"] != van["vehicle"]["wheelbase_m"]
