"""Train the monitors shipped in anomon_forensics/shipped/ (used by ``anomon-forensics demo``).

    .venv/bin/python scripts/train_shipped_models.py [--data bench/_data/shipped] [--only cfam|sfam]

Recipe (deterministic for a given machine and torch build):
- four nominal 120 s road drives from the simulator, seeds 100-103 (``SimConfig`` defaults,
  320x240 JPEG at 20 Hz, steering at 50 Hz, but gusts of strength 1.0);
- CFAM: the paper preset, 5 epochs, batch 64, Adam 1e-3, seed 0 (``CfamTrainOptions``);
  SFAM trains on the same seeds with the default gusts (0.6);
- SFAM: the fast preset (48x64), 5 stage-1 epochs of 3,000 random sequences each, no
  adversarial epoch, batch 16, seed 0, every 4th frame (5 Hz), and a copy penalty of 0.1
  instead of the paper's 0.5 (at 0.5 the predictions came out washed out and worse than
  copying the last frame), ``SfamTrainOptions``.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from anomon_forensics.shipped import CFAM, SFAM
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam
from anomon_forensics.train.sfam import SfamTrainOptions, train_sfam

SEEDS = (100, 101, 102, 103)
#: Stronger gusts than the simulator's default (0.6): nominal driving with recoveries from up
#: to ~2.4 m off the lane centre, which CFAM needs to judge a vehicle that has left its lane.
TRAIN_GUST = 1.0
CFAM_OPTIONS = CfamTrainOptions(epochs=5)
SFAM_OPTIONS = SfamTrainOptions(
    preset="fast",
    epochs=5,
    adversarial_epochs=0,
    stride=4,
    copy_penalty=0.1,
    sequences_per_epoch=3000,
)


def drives(folder: Path, gust: float) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for seed in SEEDS:
        path = folder / f"train{seed}_gust{gust:g}.mcap"
        if not path.exists():
            simulate(path, SimConfig(seed=seed, seconds=120, gust=gust))
        paths.append(path)
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path("bench/_data/shipped"))
    parser.add_argument("--only", choices=("cfam", "sfam"))
    args = parser.parse_args()
    if args.only in (None, "cfam"):
        train_cfam(drives(args.data, TRAIN_GUST), args.data / "cfam.pt", CFAM_OPTIONS)
        shutil.copy(args.data / "cfam.pt", CFAM)
        print(f"wrote {CFAM}")
    if args.only in (None, "sfam"):
        train_sfam(drives(args.data, SimConfig.gust), args.data / "sfam.pt", SFAM_OPTIONS)
        shutil.copy(args.data / "sfam.pt", SFAM)
        print(f"wrote {SFAM}")


if __name__ == "__main__":
    main()
