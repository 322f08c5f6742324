"""Train the monitors shipped in anomon_forensics/shipped/ (used by ``anomon-forensics demo``).

    .venv/bin/python scripts/train_shipped_models.py [--data bench/_data/shipped] [--only cfam|sfam]

Recipe (deterministic for a given machine and torch build):
- four nominal 120 s road drives from the simulator, seeds 100-103 (``SimConfig`` defaults,
  320x240 JPEG at 20 Hz, steering at 50 Hz, but gusts of 4.5 m/s instead of 2.5);
- CFAM: the paper preset, 5 epochs, batch 64, Adam 1e-3, seed 0 (``CfamTrainOptions``);
- SFAM: the fast preset (48x64), 8 stage-1 epochs of 3,000 random sequences each, no
  adversarial epoch, batch 16, seed 0, every 4th frame (5 Hz), a copy penalty of 0.1
  instead of the paper's 0.5 (at 0.5 the predictions came out washed out and worse than
  copying the last frame), the ranking hinge of ``SfamTrainOptions`` and random past
  commands in every training sequence (``history_noise=1.0``: with the recorded past commands
  the ranking was won by agreeing with them, and the monitor then agreed with a faulty
  actuator's commands too); the epoch with the best held-back median deviation is kept.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from anomon_forensics.shipped import (
    CFAM,
    SFAM,
    TRAINING_GUST_M_S,
    TRAINING_SECONDS,
    TRAINING_SEEDS,
)
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam
from anomon_forensics.train.sfam import SfamTrainOptions, train_sfam

CFAM_OPTIONS = CfamTrainOptions(epochs=5)
SFAM_OPTIONS = SfamTrainOptions(
    preset="fast",
    epochs=8,
    adversarial_epochs=0,
    stride=4,
    copy_penalty=0.1,
    sequences_per_epoch=3000,
    history_noise=1.0,
)


def drives(folder: Path) -> list[Path]:
    """The training drives (simulated once into ``folder``)."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in TRAINING_SEEDS:
        path = folder / f"train{seed}_gust{TRAINING_GUST_M_S:g}.mcap"
        if not path.exists():
            config = SimConfig(seed=seed, seconds=TRAINING_SECONDS, gust=TRAINING_GUST_M_S)
            simulate(path, config)
        paths.append(path)
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("bench/_data/shipped"))
    parser.add_argument("--only", choices=("cfam", "sfam"))
    args = parser.parse_args()
    if args.only in (None, "cfam"):
        train_cfam(drives(args.data), args.data / "cfam.pt", CFAM_OPTIONS)
        shutil.copy(args.data / "cfam.pt", CFAM)
        print(f"wrote {CFAM}")
    if args.only in (None, "sfam"):
        train_sfam(drives(args.data), args.data / "sfam.pt", SFAM_OPTIONS)
        shutil.copy(args.data / "sfam.pt", SFAM)
        print(f"wrote {SFAM}")


if __name__ == "__main__":
    main()
