"""The tool writes only where it may: it never deletes or overwrites a file it did not write."""

from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from anomon_forensics import folders
from anomon_forensics.cli import app
from anomon_forensics.errors import UsageError
from anomon_forensics.folders import (
    MANIFEST,
    STAGING_PREFIX,
    atomic_file,
    check_output_folder,
    owned_files,
    writing_folder,
)

runner = CliRunner()


def publish(out: Path, files: dict[str, str], kind: str = "report") -> None:
    with writing_folder(out, kind) as staging:
        for name, text in files.items():
            (staging / name).parent.mkdir(parents=True, exist_ok=True)
            (staging / name).write_text(text)


def test_a_rerun_replaces_only_the_files_the_tool_wrote(tmp_path: Path) -> None:
    out = tmp_path / "r"
    publish(out, {"summary.json": "1", "figures/a.png": "a", "figures/b.png": "b"})
    assert owned_files(out) == {MANIFEST, "summary.json", "figures/a.png", "figures/b.png"}
    (out / "notes.txt").write_text("mine")
    (out / "figures" / "sketch.png").write_text("mine too")
    publish(out, {"summary.json": "2", "figures/a.png": "A"})
    assert (out / "summary.json").read_text() == "2"
    assert (out / "figures" / "a.png").read_text() == "A"
    assert not (out / "figures" / "b.png").exists()
    assert (out / "notes.txt").read_text() == "mine"
    assert (out / "figures" / "sketch.png").read_text() == "mine too"
    assert owned_files(out) == {MANIFEST, "summary.json", "figures/a.png"}
    assert not list(out.glob(f"{STAGING_PREFIX}*"))


def test_a_folder_emptied_of_our_files_is_removed_but_not_a_users(tmp_path: Path) -> None:
    out = tmp_path / "r"
    publish(out, {"figures/a.png": "a", "other/b.png": "b"})
    (out / "other" / "keep.txt").write_text("mine")
    publish(out, {"summary.json": "1"})
    assert not (out / "figures").exists()
    assert (out / "other" / "keep.txt").read_text() == "mine"


def test_a_staged_name_on_a_users_file_is_refused_before_anything_moves(tmp_path: Path) -> None:
    out = tmp_path / "r"
    publish(out, {"summary.json": "1"})
    (out / "results.csv").write_text("the user's")
    with pytest.raises(UsageError, match="was not written by this tool"):
        publish(out, {"summary.json": "2", "results.csv": "ours"})
    assert (out / "summary.json").read_text() == "1"
    assert (out / "results.csv").read_text() == "the user's"
    assert owned_files(out) == {MANIFEST, "summary.json"}


def test_a_folder_the_tool_did_not_write_is_refused(tmp_path: Path) -> None:
    out = tmp_path / "theirs"
    out.mkdir()
    (out / "summary.json").write_text("looks like ours, is not")
    with pytest.raises(UsageError, match="did not write"):
        publish(out, {"summary.json": "ours"})
    assert (out / "summary.json").read_text() == "looks like ours, is not"
    (out / MANIFEST).write_text(json.dumps({"tool": "something else", "files": []}))
    with pytest.raises(UsageError, match="did not write"):
        check_output_folder(out)


def test_an_empty_folder_is_written_into(tmp_path: Path) -> None:
    out = tmp_path / "empty"
    out.mkdir()
    publish(out, {"summary.json": "1"})
    assert (out / "summary.json").read_text() == "1"


def test_an_output_holding_the_input_or_inside_it_is_refused(tmp_path: Path) -> None:
    log = tmp_path / "drive.mcap"
    log.write_bytes(b"x")
    with pytest.raises(UsageError, match="holds the input"):
        check_output_folder(tmp_path, [log])
    bag = tmp_path / "bag"
    bag.mkdir()
    with pytest.raises(UsageError, match="holds the input"):
        check_output_folder(bag / "report", [bag])


def test_symbolic_links_files_and_paths_under_a_file_are_refused(tmp_path: Path) -> None:
    real = tmp_path / "real"
    real.mkdir()
    (tmp_path / "link").symlink_to(real)
    with pytest.raises(UsageError, match="symbolic link"):
        check_output_folder(tmp_path / "link")
    (tmp_path / "file").write_text("x")
    with pytest.raises(UsageError, match="not a folder"):
        check_output_folder(tmp_path / "file")
    with pytest.raises(UsageError, match="is a file"):
        check_output_folder(tmp_path / "file" / "report")


def test_a_failed_write_leaves_no_folder_it_created(tmp_path: Path) -> None:
    out = tmp_path / "r"

    def half_written() -> None:
        with writing_folder(out, "report") as staging:
            (staging / "summary.json").write_text("half")
            raise RuntimeError("disk trouble")

    with pytest.raises(RuntimeError):
        half_written()
    assert not out.exists()


def test_a_killed_runs_staging_folder_is_cleaned_but_a_live_ones_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "r"
    publish(out, {"summary.json": "1"})
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    )
    pid = int(dead.stdout)
    for owner in (pid, os.getpid() + 0):
        staging = out / f"{STAGING_PREFIX}{owner}"
        staging.mkdir(exist_ok=True)
        (staging / MANIFEST).write_text(
            json.dumps({"tool": "anomon-forensics", "kind": "staging", "files": []})
        )
    lookalike = out / f"{STAGING_PREFIX}{pid + 1}x"
    lookalike.mkdir()
    check_output_folder(out)
    assert not (out / f"{STAGING_PREFIX}{pid}").exists()
    assert (out / f"{STAGING_PREFIX}{os.getpid()}").exists()
    assert lookalike.exists()


def test_a_run_killed_while_publishing_leaves_every_file_owned(tmp_path: Path) -> None:
    """The manifest is widened to the old and new files before the first one moves."""
    out = tmp_path / "r"
    publish(out, {"old.png": "o"})
    code = (
        "import os, sys\n"
        "from pathlib import Path\n"
        "from anomon_forensics import folders\n"
        "real = os.replace\n"
        "def die(src, dst):\n"
        "    real(src, dst)\n"
        "    if str(dst).endswith('a.png'):\n"
        "        os._exit(9)\n"
        "folders.os.replace = die\n"
        "with folders.writing_folder(Path(sys.argv[1]), 'report') as s:\n"
        "    (s / 'a.png').write_text('a')\n"
        "    (s / 'b.png').write_text('b')\n"
    )
    subprocess.run([sys.executable, "-c", code, str(out)], check=False)
    assert {"a.png", "b.png", "old.png"} <= owned_files(out)
    (out / "notes.txt").write_text("mine")
    publish(out, {"c.png": "c"})
    assert sorted(p.name for p in out.iterdir()) == sorted(["c.png", MANIFEST, "notes.txt"])


def analyze(tiny: dict[str, Path], logs: list[Path], out: Path) -> tuple[int, str]:
    result = runner.invoke(
        app,
        ["analyze", *map(str, logs), "--out", str(out), "--cfam", str(tiny["cfam"])],
    )
    return result.exit_code, result.stderr


def test_analyze_keeps_a_users_notes_and_refuses_a_folder_holding_the_log(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "report"
    code, stderr = analyze(tiny_monitors, [tiny_monitors["faulty"]], out)
    assert code == 0, stderr
    (out / "notes.txt").write_text("audit notes")
    code, stderr = analyze(tiny_monitors, [tiny_monitors["faulty"]], out)
    assert code == 0, stderr
    assert (out / "notes.txt").read_text() == "audit notes"
    log = out / "drive.mcap"
    shutil.copy(tiny_monitors["faulty"], log)
    before = log.read_bytes()
    code, stderr = analyze(tiny_monitors, [log], out)
    assert code == 2
    assert "holds the input" in stderr
    assert len(stderr.strip().splitlines()) == 1
    assert log.read_bytes() == before


def test_several_logs_never_overwrite_an_index_the_tool_did_not_write(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    site = tmp_path / "site"
    site.mkdir()
    (site / "index.html").write_text("<h1>our team's page</h1>")
    logs = [tiny_monitors["faulty"], tiny_monitors["nominal"]]
    code, stderr = analyze(tiny_monitors, logs, site)
    assert code == 2
    assert "did not write" in stderr
    assert (site / "index.html").read_text() == "<h1>our team's page</h1>"
    assert sorted(p.name for p in site.iterdir()) == ["index.html"]
    fleet = tmp_path / "fleet"
    code, stderr = analyze(tiny_monitors, logs, fleet)
    assert code == 0, stderr
    assert {"index.html", MANIFEST} <= {p.name for p in fleet.iterdir()}
    assert (fleet / logs[0].name / "summary.json").is_file()


def test_a_missing_second_log_fails_before_the_first_is_scored(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "r"
    code, stderr = analyze(tiny_monitors, [tiny_monitors["faulty"], tmp_path / "no.mcap"], out)
    assert code == 2
    assert "no such file" in stderr
    assert not out.exists()


def test_a_model_is_never_written_over_a_file_that_is_not_a_model(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    log = tmp_path / "drive.mcap"
    shutil.copy(tiny_monitors["nominal"], log)
    before = log.read_bytes()
    result = runner.invoke(
        app, ["calibrate", str(tiny_monitors["cfam"]), str(log), "--out", str(log)]
    )
    assert result.exit_code == 2
    assert "not a model file of this tool" in result.stderr
    assert log.read_bytes() == before


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_a_fifo_is_refused_at_once(tiny_monitors: dict[str, Path], tmp_path: Path) -> None:
    fifo = tmp_path / "drive.mcap"
    os.mkfifo(fifo)
    code, stderr = analyze(tiny_monitors, [fifo], tmp_path / "r")
    assert code == 2
    assert "not a regular file" in stderr


def _dead_pid() -> int:
    done = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        text=True,
        capture_output=True,
        check=True,
    )
    return int(done.stdout)


def test_a_killed_runs_partial_file_beside_a_target_is_removed(tmp_path: Path) -> None:
    target = tmp_path / "cfam.pt"
    dead = tmp_path / f".cfam.pt.partial-{_dead_pid()}"
    dead.write_text("half a model")
    live = tmp_path / f".cfam.pt.partial-{os.getppid()}"
    live.write_text("another run, still going")
    other = tmp_path / ".sfam.pt.partial-1x"
    other.write_text("not a partial of ours")
    with atomic_file(target) as tmp:
        tmp.write_text("model")
    assert target.read_text() == "model"
    assert not dead.exists()
    assert live.exists()
    assert other.exists()


def test_the_current_folder_can_be_the_output(
    tiny_monitors: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    here = tmp_path / "here"
    here.mkdir()
    monkeypatch.chdir(here)
    code, stderr = analyze(tiny_monitors, [tiny_monitors["faulty"]], Path("."))
    assert code == 0, stderr
    assert (here / "summary.json").is_file()
    assert (here / MANIFEST).is_file()


def test_a_full_disk_is_one_line_naming_the_path(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(src: object, dst: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device", str(dst))

    monkeypatch.setattr(folders.os, "replace", full)
    out = tmp_path / "r"
    with pytest.raises(UsageError, match="No space left on device") as caught:
        publish(out, {"summary.json": "1"})
    assert str(out) in str(caught.value)
