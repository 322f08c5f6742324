"""Training CFAM and SFAM on two CPU processes (torchrun, gloo) against one process on the
same data."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from anomon_forensics.monitors import load_monitor
from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam
from anomon_forensics.train.sfam import SfamTrainOptions, train_sfam

#: How far the two-process run's first-epoch losses may lie from the one-process run's:
#: the ranks take batch-norm statistics over their half of each batch and draw their own
#: noise, so the two runs are the same training only up to those draws.
LOSS_TOLERANCE = 0.25
OPTIONS = ("--preset", "small", "--epochs", "1", "--batch-size", "32", "--seed", "0")
SFAM_OPTIONS = ("--preset", "small", "--epochs", "1", "--batch-size", "8", "--stride", "2")


def torchrun(*args: str) -> subprocess.CompletedProcess[str]:
    """``anomon-forensics ARGS`` in two processes under torchrun."""
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    command += ["--nproc-per-node", "2", "-m", "anomon_forensics", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


def first_epoch(path: Path) -> dict[str, float]:
    history: list[dict[str, float]] = torch.load(path, weights_only=True)["provenance"]["history"]
    return history[0]


def test_two_gloo_processes_train_a_model_like_one_process(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    log = tiny_monitors["nominal"]
    single = tmp_path / "one.pt"
    train_cfam([log], single, CfamTrainOptions(preset="small", epochs=1, batch_size=32, quiet=True))
    double = tmp_path / "two.pt"
    done = torchrun("train", "cfam", str(log), "--out", str(double), *OPTIONS)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count(f"wrote {double}") == 1  # rank 0 alone reports and writes
    assert not list(tmp_path.glob("*.resume.pt"))
    monitor = load_monitor(double, "cfam")
    assert monitor.record["kind"] == "cfam"
    first = {p: first_epoch(p) for p in (single, double)}
    for loss in ("loss_d", "loss_g"):
        assert first[double][loss] == pytest.approx(first[single][loss], rel=LOSS_TOLERANCE)


def test_two_gloo_processes_train_sfam_like_one_process(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    log = tiny_monitors["nominal"]
    single = tmp_path / "one.pt"
    options = SfamTrainOptions(
        preset="small",
        epochs=1,
        adversarial_epochs=0,
        batch_size=8,
        stride=2,
        copy_penalty=0.1,  # the command line's defaults
        sequences_per_epoch=3000,
        quiet=True,
    )
    train_sfam([log], single, options)
    double = tmp_path / "two.pt"
    done = torchrun("train", "sfam", str(log), "--out", str(double), *SFAM_OPTIONS)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count(f"wrote {double}") == 1
    assert not list(tmp_path.glob("*.resume.pt"))
    assert load_monitor(double, "sfam").record["kind"] == "sfam"
    first = {p: first_epoch(p) for p in (single, double)}
    assert first[double]["loss"] == pytest.approx(first[single]["loss"], rel=LOSS_TOLERANCE)
    # Both processes saw the same held-back frames through the same averaged weights.
    assert first[double]["val_copy_last_dssim"] == pytest.approx(
        first[single]["val_copy_last_dssim"], rel=1e-6
    )


def test_the_adversarial_stage_is_refused_under_torchrun(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    out = tmp_path / "two.pt"
    args = ("train", "sfam", str(tiny_monitors["nominal"]), "--out", str(out), *SFAM_OPTIONS)
    done = torchrun(*args, "--adversarial-epochs", "1")
    assert done.returncode != 0
    assert "the adversarial stage runs in one process" in done.stderr
    assert not out.exists()
