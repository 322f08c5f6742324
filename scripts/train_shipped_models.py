"""Train the monitors shipped in anomon_forensics/shipped/ (used by ``anomon-forensics demo``).

    .venv/bin/python scripts/train_shipped_models.py [--data bench/_data/shipped] [--only cfam|sfam]

Recipe (deterministic for a given machine and torch build):
- four nominal 120 s road drives from the simulator, seeds 100-103 (``SimConfig`` defaults,
  320x240 JPEG at 20 Hz, steering at 50 Hz, but gusts of 4.5 m/s instead of 2.5);
- CFAM: the paper preset, 5 epochs, batch 64, Adam 1e-3 at a constant rate, seed 0
  (``CfamTrainOptions``; the command line's default rate now falls along a cosine, which
  the shipped CFAM predates);
- SFAM: those four and four more (seeds 110-113, default weather) whose commands are
  dithered (``SimConfig.dither=0.15``): on the controller's own drives the road's bends
  foretell the steering, and the predictor learned to follow the bend rather than the
  command, so it could not see a wheel stuck straight at a bend's entry;
  the fast preset (48x64), 9 stage-1 epochs of 3,000 random sequences each (15 minutes), no
  adversarial epoch, batch 16, seed 0, every 4th frame (5 Hz), a copy penalty of 0.1
  instead of the paper's 0.5 (at 0.5 the predictions came out washed out and worse than
  copying the last frame), the ranking hinge of ``SfamTrainOptions`` and random past
  commands in every training sequence (``history_noise=1.0``: with the recorded past commands
  the ranking was won by agreeing with them, and the monitor then agreed with a faulty
  actuator's commands too); the epoch with the best held-back median deviation is kept
  (a 12-epoch run kept its 9th, which is this recipe's last: the same weights);
- then both monitors' triggers (deviation and sensor channels, CUSUM and k-of-n) are
  calibrated again for 1 false alarm per hour on eight other nominal 120 s drives, seeds
  200-207 with the simulator's default weather (``anomon-forensics calibrate``): the
  held-back end of the training drives is friendlier than unseen drives.
These are also the command line's defaults, but for CFAM's learning-rate schedule:
``train cfam --lr-schedule constant`` and ``train sfam`` with no options train this recipe.
  ``--calibrate-only`` redoes just this step on the shipped files, after giving both files
the speeds their training drives went at where they predate ``train`` keeping them.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from anomon_forensics.allocator import keep_freed_memory
from anomon_forensics.calibration import describe, recalibrate
from anomon_forensics.drive import open_drive
from anomon_forensics.models.checkpoint import load_model, model_payload, save_model
from anomon_forensics.shipped import (
    CFAM,
    SFAM,
    calibration_drives,
    sfam_training_drives,
    training_drives,
)
from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam
from anomon_forensics.train.common import speed_span
from anomon_forensics.train.sfam import SfamTrainOptions, train_sfam

CFAM_OPTIONS = CfamTrainOptions(epochs=5, lr_schedule="constant")
# The shipped SFAM predates ``train sfam``'s command gain of 10 (and its 5 epochs): it trained
# from PyTorch's start for up to 9 epochs, not stopping before the 5th.
SFAM_OPTIONS = SfamTrainOptions(
    preset="fast",
    epochs=9,
    min_epochs=5,
    command_gain=1.0,
    adversarial_epochs=0,
    stride=4,
    copy_penalty=0.1,
    sequences_per_epoch=3000,
    history_noise=1.0,
)


def with_speeds(model: Path, kind: str, logs: list[Path]) -> None:
    """Give the model file ``model`` the speeds its training ``logs`` went at (``speed``, as
    ``train`` stores them) where it has none; its weights and calibration untouched."""
    record = load_model(model, kind)
    if "speed" in record:
        return
    speeds = []
    for log in logs:
        with open_drive(log) as drive:
            plan = drive.plan
            if plan.speed is not None:
                speeds.append(plan.speed[np.isfinite(plan.steering) & ~plan.standing])
    span = speed_span(np.concatenate(speeds) if speeds else None)
    if span:
        save_model(model, kind, {**model_payload(record), **span})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("bench/_data/shipped"))
    parser.add_argument("--only", choices=("cfam", "sfam"))
    parser.add_argument("--calibrate-only", action="store_true")
    args = parser.parse_args()
    keep_freed_memory()  # as the command line does
    for name, shipped in (("cfam", CFAM), ("sfam", SFAM)):
        if args.only not in (None, name):
            continue
        if not args.calibrate_only:
            trained = args.data / f"{name}.pt"
            if name == "cfam":
                train_cfam(training_drives(args.data), trained, CFAM_OPTIONS)
            else:
                train_sfam(sfam_training_drives(args.data), trained, SFAM_OPTIONS)
            shutil.copy(trained, shipped)
        logs = training_drives(args.data)
        with_speeds(shipped, name, logs if name == "cfam" else sfam_training_drives(args.data))
        record = recalibrate(shipped, calibration_drives(args.data), shipped)
        print(f"wrote {shipped}:")
        for line in describe(record):
            print(f"  {line}")


if __name__ == "__main__":
    main()
