"""Training CFAM on two CPU processes (torchrun, gloo) against one process on the same data."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

from anomon_forensics.monitors import load_monitor
from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam

#: How far the two-process run's first-epoch losses may lie from the one-process run's:
#: the ranks take batch-norm statistics over their half of each batch and draw their own
#: noise, so the two runs are the same training only up to those draws.
LOSS_TOLERANCE = 0.25
OPTIONS = ("--preset", "small", "--epochs", "1", "--batch-size", "32", "--seed", "0")


def test_two_gloo_processes_train_a_model_like_one_process(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    log = tiny_monitors["nominal"]
    single = tmp_path / "one.pt"
    train_cfam([log], single, CfamTrainOptions(preset="small", epochs=1, batch_size=32, quiet=True))
    double = tmp_path / "two.pt"
    command = [sys.executable, "-m", "torch.distributed.run", "--standalone"]
    command += ["--nproc-per-node", "2", "-m", "anomon_forensics", "train", "cfam", str(log)]
    command += ["--out", str(double), *OPTIONS]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.count(f"wrote {double}") == 1  # rank 0 alone reports and writes
    assert not list(tmp_path.glob("*.resume.pt"))
    monitor = load_monitor(double, "cfam")
    assert monitor.record["kind"] == "cfam"
    first = {
        p: torch.load(p, weights_only=True)["provenance"]["history"][0] for p in (single, double)
    }
    for loss in ("loss_d", "loss_g"):
        assert first[double][loss] == pytest.approx(first[single][loss], rel=LOSS_TOLERANCE)
