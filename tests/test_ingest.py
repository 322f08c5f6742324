from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import make_fixtures as fx
import numpy as np
import pytest

from anomon_forensics import DriveOptions, open_drive, open_log, scan_topics
from anomon_forensics.errors import (
    FieldPathError,
    LogOpenError,
    TopicSelectionError,
    UnknownTopicError,
)
from anomon_forensics.evaluation.labels import read_truth
from anomon_forensics.ingest import sniff_format
from anomon_forensics.ingest.decode import BLANK_GREY_STD, camera_grey, grey_detail, scene_detail
from anomon_forensics.scoring.images import image_detail
from anomon_forensics.simulate import SimConfig, simulate

DRIVE_FORMATS = ["mcap", "mcap-ros1", "ros1", "ros2", "ros2-mcap"]


def expected_steering(stamps: np.ndarray) -> np.ndarray:
    """Zero-order hold of the fixture's 50 Hz commands at the given frame stamps."""
    held = fx.T0 + ((stamps - fx.T0) // fx.STEERING_PERIOD) * fx.STEERING_PERIOD
    return np.array([fx.steering_at(int(t)) for t in held])


@pytest.mark.parametrize("fmt", DRIVE_FORMATS)
def test_every_format_round_trips_frames_and_commands(logs: dict[str, Path], fmt: str) -> None:
    with open_drive(logs[fmt]) as drive:
        plan = drive.plan
        assert plan.selection.camera_topic == "/camera/image/compressed"
        assert plan.selection.steering_field == "drive.steering_angle"
        assert len(plan) == 20
        stamps = fx.T0 + np.arange(20) * fx.CAMERA_PERIOD  # header stamps, not log times
        assert plan.stamp_ns.tolist() == stamps.tolist()
        assert plan.log_ns.tolist() == (stamps + 3_000_000).tolist()
        np.testing.assert_allclose(plan.steering, expected_steering(stamps), atol=1e-6)
        batches = list(drive.batches(size=(32, 24), batch_size=8))
    assert [b.images.shape for b in batches] == [(8, 24, 32, 3), (8, 24, 32, 3), (4, 24, 32, 3)]
    images = np.concatenate([b.images for b in batches])
    assert np.concatenate([b.index for b in batches]).tolist() == list(range(20))
    # left half red, right half blue, as written
    assert images[:, 12:, 4, 0].mean() > 180
    assert images[:, 12:, 4, 2].mean() < 70
    assert images[:, 12:, 28, 2].mean() > 180
    assert images[:, 12:, 28, 0].mean() < 70


def test_a_size_decoded_beside_another_is_that_size_decoded_alone(tmp_path: Path) -> None:
    """SFAM beside CFAM must see the pixels it was trained on alone: no blur from resizing
    CFAM's square decode (a 480x360 JPEG decodes at a reduced scale for each size)."""
    log = tmp_path / "drive.mcap"
    simulate(log, SimConfig(seconds=2, seed=5, width=480, height=360))
    with open_drive(log) as drive:
        together = list(drive.batches(size=(128, 128), batch_size=8, also=[(64, 48)]))
    with open_drive(log) as drive:
        alone_small = np.concatenate([b.images for b in drive.batches((64, 48), 8)])
        alone_large = np.concatenate([b.images for b in drive.batches((128, 128), 8)])
    assert alone_small.shape[1:] == (48, 64, 3)
    assert len(alone_small) > 10
    beside = np.concatenate([b.extra[(64, 48)] for b in together])
    np.testing.assert_array_equal(beside, alone_small)
    np.testing.assert_array_equal(np.concatenate([b.images for b in together]), alone_large)


def test_log_time_source_uses_the_recorders_clock(logs: dict[str, Path]) -> None:
    with open_drive(logs["mcap"], DriveOptions(time_source="log")) as drive:
        assert drive.plan.stamp_ns[0] == fx.T0 + 3_000_000


@pytest.mark.parametrize(
    "encoding", ["rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "bayer_rggb8"]
)
def test_raw_image_encodings_decode_to_rgb(logs: dict[str, Path], encoding: str) -> None:
    with open_drive(logs[f"raw-{encoding}"]) as drive:
        (batch,) = list(drive.batches(size=(fx.WIDTH, fx.HEIGHT), batch_size=8))
    want = fx.frame_image(0).astype(int)
    got = batch.images[0].astype(int)
    if encoding in ("mono8", "mono16"):
        gray = np.dot(want[..., :3], [0.299, 0.587, 0.114])
        np.testing.assert_allclose(got[..., 0], gray, atol=2)
    elif encoding.startswith("bayer"):
        inner = (slice(16, 40), slice(4, 28))  # away from edges, where demosaicing blurs
        assert np.abs(got[inner] - want[inner]).mean() < 12
    else:
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("name", ["json", "json-raw"])
def test_json_foxglove_images_decode(logs: dict[str, Path], name: str) -> None:
    with open_drive(logs[name]) as drive:
        assert drive.plan.selection.steering_field == "data"
        assert len(drive.plan) == 10
        (batch,) = list(drive.batches(size=(fx.WIDTH, fx.HEIGHT), batch_size=16))
    assert batch.images.shape == (10, fx.HEIGHT, fx.WIDTH, 3)
    assert np.abs(batch.images[3].astype(int) - fx.frame_image(3)).mean() < 6


def test_custom_type_decodes_from_the_embedded_schema(logs: dict[str, Path]) -> None:
    with open_drive(logs["udacity"]) as drive:
        assert drive.plan.selection.steering_type == "dbw_mkz_msgs/msg/SteeringReport"
        assert drive.plan.selection.steering_field == "steering_wheel_angle"
        assert np.isfinite(drive.plan.steering).all()


def test_reduced_jpeg_decoding_matches_full_decode_and_resize(tmp_path: Path) -> None:
    import cv2

    from anomon_forensics.ingest import ImageDecoder

    big = cv2.resize(fx.frame_image(5), (640, 480), interpolation=cv2.INTER_NEAREST)
    message = {"format": "jpeg", "data": fx.jpeg(big)}
    decoder = ImageDecoder((128, 128))
    first = decoder.decode(message, "sensor_msgs/msg/CompressedImage")  # full decode
    second = decoder.decode(message, "sensor_msgs/msg/CompressedImage")  # reduced decode
    assert first.shape == second.shape == (128, 128, 3)
    assert np.abs(first.astype(int) - second.astype(int)).mean() < 4


def test_format_comes_from_content_not_name(logs: dict[str, Path], tmp_path: Path) -> None:
    renamed = tmp_path / "actually_a_bag.mcap"
    shutil.copy(logs["ros1"], renamed)
    assert sniff_format(renamed) == "ros1"
    with open_drive(renamed) as drive:
        assert len(drive.plan) == 20


def test_sqlite_file_opens_its_bag_folder(logs: dict[str, Path]) -> None:
    (db3,) = logs["ros2"].glob("*.db3")
    with open_log(db3) as reader:
        assert reader.format_name == "ros2 bag"


def test_scan_counts_topics(logs: dict[str, Path]) -> None:
    with open_log(logs["mcap"]) as reader:
        stats = {s.topic: s for s in scan_topics(reader)}
    assert stats["/camera/image/compressed"].count == 20
    assert stats["/vehicle/cmd"].count == 50
    assert stats["/vehicle/cmd"].rate_hz == pytest.approx(50.0)
    assert stats["/camera/image/compressed"].role == "camera"


def test_truncated_mcap_is_read_up_to_the_damage(logs: dict[str, Path], tmp_path: Path) -> None:
    data = logs["chunked"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with open_log(cut) as reader:
        stats = scan_topics(reader)
        assert reader.warnings
        assert "reading stopped after" in reader.warnings[0]
    total = sum(s.count for s in stats)
    assert 0 < total < 140


def test_truncated_before_first_message_is_an_error(logs: dict[str, Path], tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(logs["mcap"].read_bytes()[:200])
    with (
        pytest.raises(LogOpenError, match="before its first complete message"),
        open_log(cut) as reader,
    ):
        scan_topics(reader)


@pytest.mark.parametrize(
    ("content", "problem"),
    [(b"", "file is empty"), (bytes(range(256)) * 8, "not an MCAP file")],
)
def test_bad_files_are_refused(tmp_path: Path, content: bytes, problem: str) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogOpenError, match=problem):
        open_log(path)


def test_folder_without_metadata_is_refused(tmp_path: Path) -> None:
    with pytest.raises(LogOpenError, match=r"no metadata\.yaml"):
        open_log(tmp_path)


def test_missing_path_is_refused(tmp_path: Path) -> None:
    with pytest.raises(LogOpenError, match="no such file"):
        open_log(tmp_path / "nope.mcap")


def test_unknown_field_path_names_the_type(logs: dict[str, Path]) -> None:
    with pytest.raises(FieldPathError, match=r"drive\.nope.*AckermannDriveStamped"):
        open_drive(logs["mcap"], DriveOptions(steering_field="drive.nope"))


def test_unknown_topic_lists_the_topics(logs: dict[str, Path]) -> None:
    with pytest.raises(UnknownTopicError, match="/vehicle/cmd"):
        open_drive(logs["mcap"], DriveOptions(camera_topic="/nope"))


def test_no_camera_topic(corpus: Path) -> None:
    with pytest.raises(TopicSelectionError, match="no camera topic"):
        open_drive(corpus / "ros1" / "example-lz4.bag")


def test_resampling_to_the_models_interval(logs: dict[str, Path]) -> None:
    with open_drive(logs["mcap"], frame_interval_ns=100_000_000) as drive:
        assert len(drive.plan) == 10
        assert drive.plan.quality.resampled_away == 10
        assert np.all(np.diff(drive.plan.stamp_ns) == 100_000_000)


def test_steering_next_is_the_command_at_the_next_frame(logs: dict[str, Path]) -> None:
    with open_drive(logs["mcap"]) as drive:
        plan = drive.plan
        np.testing.assert_array_equal(plan.steering_next[:-1], plan.steering[1:])
        assert np.isnan(plan.steering_next[-1])


@pytest.mark.parametrize("encoding", ["rgb16", "bgr16", "rgba16", "bgra16"])
@pytest.mark.parametrize("big_endian", [False, True])
def test_sixteen_bit_colour_keeps_its_colour(encoding: str, big_endian: bool) -> None:
    from anomon_forensics.ingest.decode import raw_to_rgb

    rgb = np.random.default_rng(1).integers(0, 256, (6, 5, 3), dtype=np.uint16)
    planes = {"rgb": rgb, "bgr": rgb[..., ::-1]}[encoding[:3]]
    if encoding.endswith("a16"):
        planes = np.concatenate([planes, np.full((6, 5, 1), 255, np.uint16)], axis=2)
    wide = (planes * 257).astype(">u2" if big_endian else "<u2")
    message = {
        "height": 6,
        "width": 5,
        "encoding": encoding,
        "is_bigendian": int(big_endian),
        "step": wide.strides[0],
        "data": np.ascontiguousarray(wide).tobytes(),
    }
    np.testing.assert_array_equal(raw_to_rgb(message), rgb.astype(np.uint8))


def test_detail_at_the_camera_size_keeps_the_noise_a_monitor_size_averages_away(
    tmp_path: Path,
) -> None:
    """The sensor channel's detail feature is measured on the frame at the camera's own size:
    heavy pixel noise raises it several times over, where a 64x48 decode of the same noisy
    640x480 frames is barely touched (``bench/noise_detail.py``)."""
    log = tmp_path / "noise.mcap"
    simulate(log, SimConfig(scenario="noise", seconds=14, seed=3, width=640, height=480))
    truth = read_truth(log)
    fault = truth["fault_intervals"][0]
    with open_drive(log) as drive:
        batches = list(drive.batches((64, 48), 32, detail=True))
        plain = list(drive.batches((64, 48), 32))
    stamps = np.concatenate([b.stamp_ns for b in batches])
    noisy = (stamps >= fault["start_ns"]) & (stamps <= fault["end_ns"])
    assert 5 < noisy.sum() < noisy.size - 5
    camera = np.concatenate([b.detail for b in batches])
    small = image_detail(np.concatenate([b.images for b in batches]))
    assert np.isfinite(camera).all()
    assert np.median(camera[noisy]) > 4 * camera[~noisy].max()
    assert np.median(small[noisy]) < 2 * small[~noisy].max()
    # Not asked for, the detail is not measured (no second decode).
    assert np.isnan(np.concatenate([b.detail for b in plain])).all()


def test_grey_detail_is_image_detail_of_a_grey_frame() -> None:
    rng = np.random.default_rng(4)
    grey = rng.integers(0, 256, (30, 41), dtype=np.uint8)
    rgb = np.repeat(grey[None, :, :, None], 3, axis=3)  # (1, 30, 41, 3)
    assert grey_detail(grey) == pytest.approx(float(image_detail(rgb)[0]), rel=1e-6)
    assert np.isnan(grey_detail(grey[:1]))


def test_a_blank_frame_has_no_scene_detail() -> None:
    rng = np.random.default_rng(5)
    black = rng.integers(0, 6, (48, 64), dtype=np.uint8)  # a dark sensor's noise
    white = np.full((48, 64), 255, dtype=np.uint8)
    scene = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    assert grey_detail(black) > 0.3
    assert scene_detail(black) == 0.0
    assert scene_detail(white) == 0.0
    assert scene_detail(scene) == grey_detail(scene)
    # Just over the blank spread, a frame is measured as any other.
    faint = (np.arange(48 * 64).reshape(48, 64) % 2 * 2 * (BLANK_GREY_STD + 0.1)).astype(np.uint8)
    assert scene_detail(faint) == grey_detail(faint) > 0
    assert np.isnan(scene_detail(black[:1]))


def test_a_blackout_drive_gives_no_detail_inside_the_fault_only(tmp_path: Path) -> None:
    log = tmp_path / "blackout.mcap"
    simulate(log, SimConfig(scenario="blackout", seconds=14, seed=3))
    fault = read_truth(log)["fault_intervals"][0]
    with open_drive(log) as drive:
        batches = list(drive.batches((64, 48), 32, detail=True))
    stamps = np.concatenate([b.stamp_ns for b in batches])
    detail = np.concatenate([b.detail for b in batches])
    inside = (stamps >= fault["start_ns"]) & (stamps <= fault["end_ns"])
    assert 5 < inside.sum() < inside.size - 5
    # A frame stamped at either edge may still show the scene.
    assert (detail[inside] == 0.0).mean() > 0.9
    assert (detail[~inside] > 1.0).all()


def test_camera_grey_keeps_every_second_pixel_of_a_wide_frame() -> None:
    rng = np.random.default_rng(5)
    rgb = rng.integers(0, 256, (20, 1400, 3), dtype=np.uint8)
    message = {
        "height": 20,
        "width": 1400,
        "encoding": "rgb8",
        "step": 1400 * 3,
        "is_bigendian": 0,
        "data": rgb.tobytes(),
    }
    grey = camera_grey(message, "sensor_msgs/Image")
    full = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    np.testing.assert_array_equal(grey, full[::2, ::2])
    narrow = {**message, "width": 640, "step": 640 * 3, "data": rgb[:, :640].tobytes()}
    assert camera_grey(narrow, "sensor_msgs/Image").shape == (20, 640)
