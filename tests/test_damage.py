"""Damaged logs: every failure is one line and exit 2, or a warning and a result; what the
container lets us validate is validated; the input is never changed."""

from __future__ import annotations

import hashlib
import json
import random
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from make_fixtures import write_drive
from mcap.reader import make_reader
from mcap.writer import Writer
from typer.testing import CliRunner

from anomon_forensics.cli import app
from anomon_forensics.ingest.decode import ImageDecoder, ImageError

runner = CliRunner()
CAMERA = "/camera/image/compressed"
STEERING = "/vehicle/cmd"


@pytest.fixture(scope="module")
def drives(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("drives")
    return {
        fmt: write_drive(root / f"d.{ext}", fmt, frames=40, steering_gain=0.3, chunk_size=4096)
        for fmt, ext in (("mcap", "mcap"), ("ros1", "bag"))
    }


def rewrite(src: Path, dst: Path, edit: Callable[[str, int, bytes], bytes]) -> Path:
    """``src`` copied message by message, ``edit(topic, index, data)`` changing payloads."""
    with src.open("rb") as stream, dst.open("wb") as out:
        reader = make_reader(stream)
        header = reader.get_header()
        writer = Writer(out, chunk_size=4096)
        writer.start(profile=header.profile, library=header.library)
        summary = reader.get_summary()
        assert summary is not None
        schema_ids = {
            sid: writer.register_schema(s.name, s.encoding, s.data)
            for sid, s in summary.schemas.items()
        }
        channel_ids = {
            cid: writer.register_channel(c.topic, c.message_encoding, schema_ids[c.schema_id])
            for cid, c in summary.channels.items()
        }
        counts: Counter[str] = Counter()
        for _, channel, message in reader.iter_messages():
            data = edit(channel.topic, counts[channel.topic], message.data)
            counts[channel.topic] += 1
            writer.add_message(
                channel_ids[channel.id], message.log_time, data, message.publish_time
            )
        writer.finish()
    return dst


def run(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        f"traceback on {args}: {result.exception!r}"
    )
    return result.exit_code, result.stdout, result.stderr


def analyze(log: Path, out: Path, cfam: Path) -> tuple[int, str, str]:
    return run("analyze", str(log), "--out", str(out), "--cfam", str(cfam))


def chunk_offsets(path: Path) -> list[int]:
    with path.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    return sorted(c.chunk_start_offset for c in summary.chunk_indexes)


def test_a_damaged_chunk_costs_only_its_own_messages(
    drives: dict[str, Path], tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    data = bytearray(drives["mcap"].read_bytes())
    offsets = chunk_offsets(drives["mcap"])
    data[offsets[len(offsets) // 2] + 200] ^= 0x04  # one bit inside one chunk's data
    damaged = tmp_path / "flipped.mcap"
    damaged.write_bytes(bytes(data))
    code, stdout, stderr = run("inspect", str(damaged), "--json", "--scan")
    assert code == 0
    assert f"chunk at byte {offsets[len(offsets) // 2]}" in stderr
    assert "its messages were skipped" in stderr
    whole = json.loads(run("inspect", str(drives["mcap"]), "--json")[1])["messages"]
    read = json.loads(stdout)["messages"]
    assert 0.7 * whole < read < whole  # the rest is read
    code, _, stderr = analyze(damaged, tmp_path / "r", tiny_monitors["cfam"])
    assert code == 0, stderr
    assert "its messages were skipped" in stderr


def test_check_finds_what_a_plain_read_would_miss_and_exits_1(
    drives: dict[str, Path], tmp_path: Path
) -> None:
    code, _, stderr = run("inspect", str(drives["mcap"]), "--check")
    assert code == 0
    assert "no damage found" in stderr
    data = bytearray(drives["mcap"].read_bytes())
    data[chunk_offsets(drives["mcap"])[1] + 120] ^= 0x01
    flipped = tmp_path / "one-bit.mcap"
    flipped.write_bytes(bytes(data))
    code, _, stderr = run("inspect", str(flipped), "--check")
    assert code == 1
    assert "crc validation failed" in stderr
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(drives["mcap"].read_bytes()[:-1])
    code, _, stderr = run("inspect", str(cut), "--check")
    assert code == 1
    assert "damaged:" in stderr


@pytest.mark.parametrize("topic", [STEERING, CAMERA])
def test_one_cut_message_is_skipped_and_counted(
    drives: dict[str, Path], tiny_monitors: dict[str, Path], tmp_path: Path, topic: str
) -> None:
    def cut_tenth(name: str, index: int, data: bytes) -> bytes:
        return data[: len(data) // 2] if name == topic and index == 9 else data

    log = rewrite(drives["mcap"], tmp_path / "cut.mcap", cut_tenth)
    out = tmp_path / "r"
    code, _, stderr = analyze(log, out, tiny_monitors["cfam"])
    assert code == 0, stderr
    what = "steering messages" if topic == STEERING else "camera frames"
    assert f"1 {what} could not be decoded" in stderr
    quality = (out / "summary.json").read_text()
    key = "undecodable_commands" if topic == STEERING else "undecodable_frames"
    assert f'"{key}": 1' in quality


def test_a_raw_image_that_cannot_be_converted_is_an_image_error() -> None:
    odd = {"height": 4, "width": 5, "encoding": "yuv422", "step": 10, "data": bytes(40)}
    with pytest.raises(ImageError, match="even width"):
        ImageDecoder((4, 4)).decode(odd, "sensor_msgs/msg/Image")


def test_control_characters_in_names_are_printed_escaped(tmp_path: Path) -> None:
    log = write_drive(tmp_path / "esc.mcap", "mcap", frames=5, camera_topic="/cam\x1b[2J\x07")
    code, stdout, _ = run("inspect", str(log))
    assert code == 0
    assert "\x1b" not in stdout
    assert "\x07" not in stdout
    assert "/cam\\x1b[2J\\x07" in stdout


def test_sigterm_cleans_up_like_ctrl_c(tmp_path: Path) -> None:
    """SIGTERM while a report is being staged: exit 130, no staging folder left behind."""
    script = (
        "import os, signal, sys\n"
        "from pathlib import Path\n"
        "from anomon_forensics import cli, folders\n"
        "cli.stop_cleanly_on_sigterm()\n"
        "try:\n"
        "    with folders.writing_folder(Path(sys.argv[1]), 'report') as staging:\n"
        "        (staging / 'summary.json').write_text('half')\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "except KeyboardInterrupt:\n"
        "    sys.exit(130)\n"
    )
    out = tmp_path / "r"
    done = subprocess.run([sys.executable, "-c", script, str(out)], check=False)
    assert done.returncode == 130
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


def _mutations(data: bytes, seed: int) -> list[bytes]:
    rng = random.Random(seed)
    cut = data[: rng.randrange(1, len(data))]
    flipped = bytearray(data)
    for _ in range(rng.choice((1, 8, 64))):
        flipped[rng.randrange(len(flipped))] ^= 1 << rng.randrange(8)
    zeroed = bytearray(data)
    start = rng.randrange(len(zeroed))
    zeroed[start : start + 64] = bytes(len(zeroed[start : start + 64]))
    return [cut, bytes(flipped), bytes(zeroed)]


# A handful of mutated logs in the suite; bench/fuzz.py runs 300 (by default).
@settings(max_examples=3, deadline=None, suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 2**32 - 1), fmt=st.sampled_from(["mcap", "ros1"]))
def test_fuzzed_logs_give_a_result_or_one_line_never_a_traceback(
    drives: dict[str, Path],
    tiny_monitors: dict[str, Path],
    tmp_path_factory: pytest.TempPathFactory,
    seed: int,
    fmt: str,
) -> None:
    folder = tmp_path_factory.mktemp("fuzz")
    for number, data in enumerate(_mutations(drives[fmt].read_bytes(), seed)):
        log = folder / f"m{number}{drives[fmt].suffix}"
        log.write_bytes(data)
        digest = hashlib.sha256(data).hexdigest()
        for args in (
            ("inspect", str(log)),
            (
                "analyze",
                str(log),
                "--out",
                str(folder / f"r{number}"),
                "--cfam",
                str(tiny_monitors["cfam"]),
            ),
        ):
            code, _, stderr = run(*args)
            assert code in (0, 2), stderr
            lines = stderr.strip().splitlines()
            assert all(line.startswith(("warning: ", "error: ")) for line in lines), stderr
            assert sum(line.startswith("error: ") for line in lines) == (code == 2), stderr
        assert hashlib.sha256(log.read_bytes()).hexdigest() == digest


def _bag_with_header_field_zeroed(bag: bytes, field: bytes, width: int) -> bytes:
    at = bag.index(field + b"=") + len(field) + 1
    return bag[:at] + bytes(width) + bag[at + width :]


@pytest.mark.parametrize("damage", ["never closed", "cut short", "no chunks in header"])
def test_a_bag_without_a_usable_index_is_recovered_in_memory(
    drives: dict[str, Path], tiny_monitors: dict[str, Path], tmp_path: Path, damage: str
) -> None:
    bag = drives["ros1"].read_bytes()
    if damage == "never closed":
        data = _bag_with_header_field_zeroed(bag, b"index_pos", 8)
    elif damage == "no chunks in header":
        data = _bag_with_header_field_zeroed(bag, b"chunk_count", 4)
    else:
        data = bag[: int(len(bag) * 0.7)]
    log = tmp_path / "damaged.bag"
    log.write_bytes(data)
    whole = json.loads(run("inspect", str(drives["ros1"]), "--json")[1])["messages"]
    code, stdout, stderr = run("inspect", str(log), "--json")
    assert code == 0, stderr
    assert "recovered in memory" in stderr
    read = json.loads(stdout)["messages"]
    assert read == whole if damage != "cut short" else 0.5 * whole < read < whole
    code, _, stderr = run("inspect", str(log), "--check")
    assert code == 1
    code, _, stderr = analyze(log, tmp_path / "r", tiny_monitors["cfam"])
    assert code == 0, stderr
    assert log.read_bytes() == data


def test_a_summary_that_fails_its_crc_is_not_trusted(
    drives: dict[str, Path], tmp_path: Path
) -> None:
    data = bytearray(drives["mcap"].read_bytes())
    footer = data[-8 - 29 : -8]
    summary_start = int.from_bytes(footer[9:17], "little")
    for at in range(summary_start + 40, len(data) - 8 - 29, 97):  # spoil the schemas' copies
        data[at] ^= 0x20
    log = tmp_path / "summary.mcap"
    log.write_bytes(bytes(data))
    whole = json.loads(run("inspect", str(drives["mcap"]), "--json")[1])["messages"]
    code, stdout, stderr = run("inspect", str(log), "--json")
    assert code == 0, stderr
    assert "summary section fails its CRC" in stderr
    assert json.loads(stdout)["messages"] == whole
