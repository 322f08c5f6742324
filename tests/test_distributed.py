"""Training CFAM and SFAM on two CPU processes (torchrun, gloo) against one process on the
same data."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from anomon_forensics.errors import UsageError
from anomon_forensics.monitors import load_monitor
from anomon_forensics.train import sfam
from anomon_forensics.train.distributed import Ranks
from anomon_forensics.train.sfam import SfamTrainOptions

#: How far the two-process run's first-epoch losses may lie from the one-process run's:
#: the ranks take batch-norm statistics over their half of each batch and draw their own
#: noise, so the two runs are the same training only up to those draws.
LOSS_TOLERANCE = 0.25
#: The options of the session's tiny monitors (``conftest.tiny_monitors``), the one-process runs.
CFAM_OPTIONS = ("--preset", "small", "--epochs", "1", "--batch-size", "32", "--seed", "0")
SFAM_OPTIONS = ("--preset", "small", "--epochs", "1", "--adversarial-epochs", "0")
SFAM_OPTIONS += ("--batch-size", "16", "--stride", "1", "--copy-penalty", "0.5")
SFAM_OPTIONS += ("--sequences-per-epoch", "0")


def torchrun(*args: str) -> subprocess.CompletedProcess[str]:
    """``anomon-forensics ARGS`` in two processes under torchrun."""
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    command += ["--nproc-per-node", "2", "-m", "anomon_forensics", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=600)


def first_epoch(path: Path) -> dict[str, float]:
    history: list[dict[str, float]] = torch.load(path, weights_only=True)["provenance"]["history"]
    return history[0]


@pytest.mark.parametrize("kind", ["cfam", "sfam"])
def test_two_gloo_processes_train_a_model_like_one_process(
    kind: str, tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    single = tiny_monitors[kind]
    double = tmp_path / "two.pt"
    options = CFAM_OPTIONS if kind == "cfam" else SFAM_OPTIONS
    done = torchrun("train", kind, str(tiny_monitors["nominal"]), "--out", str(double), *options)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count(f"wrote {double}") == 1  # rank 0 alone reports and writes
    assert not list(tmp_path.glob("*.resume.pt"))
    assert load_monitor(double, kind).record["kind"] == kind
    one, two = first_epoch(single), first_epoch(double)
    for loss in ("loss_d", "loss_g") if kind == "cfam" else ("loss",):
        assert two[loss] == pytest.approx(one[loss], rel=LOSS_TOLERANCE)
    if kind == "sfam":  # both ranks scored the same held-back sequences
        assert two["val_copy_last_dssim"] == pytest.approx(one["val_copy_last_dssim"], rel=1e-6)


def test_the_adversarial_stage_is_refused_under_torchrun(
    tiny_monitors: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(sfam, "join_process_group", lambda device: Ranks(rank=0, world=2))
    out = tmp_path / "two.pt"
    options = SfamTrainOptions(preset="small", epochs=1, adversarial_epochs=1, quiet=True)
    with pytest.raises(UsageError, match="the adversarial stage runs in one process"):
        sfam.train_sfam([tiny_monitors["nominal"]], out, options)
    assert not out.exists()
