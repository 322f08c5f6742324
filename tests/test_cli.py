from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.shipped import CFAM as SHIPPED_CFAM

FIXTURES = Path(__file__).resolve().parent / "fixtures"
runner = CliRunner()


def run(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_inspect_example_matches_golden_json() -> None:
    code, out, err = run("inspect", str(FIXTURES / "example.mcap"), "--json")
    assert code == 0, err
    got = json.loads(out)
    want = json.loads((FIXTURES / "example.inspect.json").read_text())
    got.pop("path")
    want.pop("path")
    assert got == want


def test_inspect_table_names_topics_and_picks(logs: dict[str, Path]) -> None:
    code, out, _ = run("inspect", str(logs["ros1"]))
    assert code == 0
    assert "/camera/image/compressed  sensor_msgs/msg/CompressedImage" in out
    assert "50.00" in out  # the steering rate
    assert "camera: /camera/image/compressed" in out
    assert "steering: /vehicle/cmd field drive.steering_angle" in out


def test_inspect_align_reports_data_quality(logs: dict[str, Path]) -> None:
    code, out, _ = run("inspect", str(logs["ros2"]), "--align", "--json")
    assert code == 0
    aligned = json.loads(out)["alignment"]
    assert aligned["frames"] == 20
    assert aligned["frames_with_command"] == 20
    assert aligned["data_quality"]["gaps"] == []


def one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0]


def test_train_sfam_refuses_a_wrong_init_before_reading_the_logs(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "sfam.pt"
    cfam = str(SHIPPED_CFAM)
    code, _, err = run("train", "sfam", str(logs["mcap"]), "--out", str(out), "--init", cfam)
    one_line_error(code, err, "cfam.pt", "a cfam model, not a sfam model")
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(b"not a log")
    code, _, err = run("train", "sfam", str(damaged), "--out", str(out), "--init", cfam)
    one_line_error(code, err, "a cfam model, not a sfam model")  # the log is not read yet
    code, _, err = run(
        "train",
        "sfam",
        str(logs["mcap"]),
        "--out",
        str(out),
        "--init",
        "shipped",
        "--preset",
        "small",
    )
    one_line_error(code, err, "--init", "choose the same --preset")
    assert not out.exists()


@pytest.mark.parametrize("gain", ["0", "-1"])
def test_train_sfam_refuses_a_command_gain_that_is_not_positive(gain: str, tmp_path: Path) -> None:
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(b"not a log")
    out = tmp_path / "sfam.pt"
    code, _, err = run("train", "sfam", str(damaged), "--out", str(out), "--command-gain", gain)
    one_line_error(code, err, "--command-gain must be more than 0")  # before the log is read
    assert not out.exists()


@pytest.mark.parametrize("step", ["0", "-0.2", "3"])
def test_train_sfam_refuses_a_step_out_of_range(step: str, tmp_path: Path) -> None:
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(b"not a log")
    out = tmp_path / "sfam.pt"
    code, _, err = run("train", "sfam", str(damaged), "--out", str(out), "--step-s", step)
    one_line_error(code, err, "--step-s must be more than 0 and at most 2 seconds")
    assert not out.exists()


def test_missing_path(tmp_path: Path) -> None:
    code, _, err = run("inspect", str(tmp_path / "nope.mcap"))
    one_line_error(code, err, "nope.mcap", "no such file")


def test_empty_file(tmp_path: Path) -> None:
    (tmp_path / "empty.mcap").write_bytes(b"")
    code, _, err = run("inspect", str(tmp_path / "empty.mcap"))
    one_line_error(code, err, "empty.mcap", "empty")


def test_random_bytes(tmp_path: Path) -> None:
    import random

    (tmp_path / "noise.bag").write_bytes(random.Random(0).randbytes(5000))
    code, _, err = run("inspect", str(tmp_path / "noise.bag"))
    one_line_error(code, err, "noise.bag", "not an MCAP file")


def test_truncated_before_first_message(logs: dict[str, Path], tmp_path: Path) -> None:
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(logs["mcap"].read_bytes()[:300])
    code, _, err = run("inspect", str(cut))
    one_line_error(code, err, "cut.mcap", "first complete message")


def test_truncated_ros1_bag(logs: dict[str, Path], tmp_path: Path) -> None:
    cut = tmp_path / "cut.bag"
    cut.write_bytes(logs["ros1"].read_bytes()[:3000])
    code, _, err = run("inspect", str(cut))
    one_line_error(code, err, "cut.bag")


def test_partly_damaged_log_warns_where_reading_stopped(
    logs: dict[str, Path], tmp_path: Path
) -> None:
    data = logs["chunked"].read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    code, out, err = run("inspect", str(cut))
    assert code == 0
    assert err.startswith("warning: ")
    assert "reading stopped after" in err
    assert "/camera/image/compressed" in out


def test_folder_without_metadata(tmp_path: Path) -> None:
    code, _, err = run("inspect", str(tmp_path))
    one_line_error(code, err, "metadata.yaml")


def test_no_camera_topic(corpus: Path) -> None:
    code, _, err = run("inspect", str(corpus / "ros1" / "example-bz2.bag"), "--align")
    one_line_error(code, err, "no camera topic")


def test_steering_field_that_does_not_exist(logs: dict[str, Path]) -> None:
    code, _, err = run("inspect", str(logs["mcap"]), "--align", "--steering-field", "drive.x")
    one_line_error(code, err, "drive.x", "AckermannDriveStamped")


def test_ambiguous_camera_lists_candidates(tmp_path: Path) -> None:
    from anomon_forensics.writers import LogWriter

    path = tmp_path / "two_cams.mcap"
    with LogWriter(path, "mcap") as writer:
        for topic in ("/front", "/rear"):
            writer.add_topic(topic, "sensor_msgs/msg/CompressedImage")
            writer.write(topic, 1, {"format": "jpeg", "data": b"\xff\xd8"})
        writer.add_topic("/steer", "std_msgs/msg/Float64")
        writer.write("/steer", 1, {"data": 0.0})
    code, _, err = run("inspect", str(path), "--align")
    one_line_error(code, err, "/front, /rear", "--camera-topic")
    code, out, _ = run("inspect", str(path), "--align", "--camera-topic", "/rear")
    assert code == 0
    assert "from /rear" in out


def test_usage_error_is_one_line_through_the_console_script(tmp_path: Path) -> None:
    result = subprocess.run(
        [sys.executable, "-m", "anomon_forensics", "inspect", "--bogus", "x"],
        capture_output=True,
        text=True,
        check=False,
    )
    one_line_error(result.returncode, result.stderr, "--bogus")


def test_root_cli_script_runs_from_a_checkout() -> None:
    root = Path(__file__).resolve().parents[1]
    result = subprocess.run(
        [sys.executable, str(root / "cli.py"), "--version"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert result.stdout.startswith("anomon-forensics ")


def test_help_does_not_import_heavy_modules() -> None:
    code = (
        "import sys\n"
        "from anomon_forensics.cli import app\n"
        "from typer.testing import CliRunner\n"
        "CliRunner().invoke(app, ['--help'])\n"
        "print(sorted(m for m in ('torch', 'matplotlib', 'cv2', 'mcap') if m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize(
    "name",
    [
        "ros1/example-bz2.bag",
        "ros1/example-lz4.bag",
        "ros1/example-unsorted-chunks.bag",
        "ros1/no-messages.bag",
        "ros2/talker_mcap",
        "ros2/talker_sqlite3",
    ],
)
def test_every_corpus_log_inspects(corpus: Path, name: str) -> None:
    code, out, err = run("inspect", str(corpus / name), "--json")
    assert code == 0, err
    info = json.loads(out)
    counts = {t["topic"]: t["count"] for t in info["topics"]}
    expected = {
        "ros1/example-bz2.bag": {"/turtle1/cmd_vel": 357, "/turtle2/cmd_vel": 208},
        "ros1/example-lz4.bag": {"/turtle1/cmd_vel": 357, "/turtle2/cmd_vel": 208},
        "ros1/example-unsorted-chunks.bag": {"foo": 3},
        "ros1/no-messages.bag": {},
        "ros2/talker_mcap": {"/topic": 10, "/rosout": 10},
        "ros2/talker_sqlite3": {"/topic": 10, "/rosout": 10},
    }[name]
    for topic, count in expected.items():
        assert counts[topic] == count
    assert info["camera"]["picked"] is None


def test_inspect_from_the_index_equals_a_full_scan(logs: dict[str, Path]) -> None:
    for name, path in sorted(logs.items()):
        code, indexed, err = run("inspect", str(path), "--json")
        assert code == 0, err
        code, scanned, err = run("inspect", str(path), "--json", "--scan")
        assert code == 0, err
        fast, slow = json.loads(indexed), json.loads(scanned)
        assert slow["counted_from"] == "scan"
        if name.startswith(("mcap", "ros1")) or path.suffix in (".mcap", ".bag"):
            assert fast["counted_from"] == "index", name
        assert fast["topics"] == slow["topics"], name
        assert fast["messages"] == slow["messages"], name


@pytest.mark.parametrize("monitor", ["cfam", "sfam"])
def test_train_mirror_reaches_the_model_file(
    tiny_monitors: dict[str, Path], tmp_path: Path, monitor: str
) -> None:
    """``--mirror`` trains over both signs of every command, and says so in the model file."""
    import torch

    out = tmp_path / f"{monitor}.pt"
    args = ["train", monitor, str(tiny_monitors["nominal"]), "--out", str(out), "--mirror"]
    args += ["--preset", "small", "--epochs", "1", "--min-epochs", "1"]
    code, _, err = run(*args, *(["--sequences-per-epoch", "64"] if monitor == "sfam" else []))
    assert code == 0, err
    record = torch.load(out, weights_only=True)
    assert record["provenance"]["options"]["mirror"] is True
    assert record["steering"]["low"] == -record["steering"]["high"]
    plain = torch.load(tiny_monitors[monitor], weights_only=True)
    assert plain["provenance"]["options"]["mirror"] is False
    assert plain["steering"]["low"] != -plain["steering"]["high"]
