"""Monitors shipped with the package for the demo, trained on simulated nominal drives by
``scripts/train_shipped_models.py`` (see its docstring for the exact recipe)."""

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
CFAM = FOLDER / "cfam.pt"
SFAM = FOLDER / "sfam.pt"

#: The simulated nominal drives both shipped monitors were trained on: seeds, length (s),
#: and gusts stronger than the simulator's default (2.5 m/s), so that nominal driving shows
#: recoveries from up to ~2.3 m off the lane centre (CFAM must judge a vehicle off its lane).
TRAINING_SEEDS = (100, 101, 102, 103)
TRAINING_SECONDS = 120.0
TRAINING_GUST_M_S = 4.5
