"""Monitors shipped with the package for the demo, trained on simulated nominal drives by
``scripts/train_shipped_models.py`` (see its docstring for the exact recipe)."""

from pathlib import Path

FOLDER = Path(__file__).resolve().parent
CFAM = FOLDER / "cfam.pt"
SFAM = FOLDER / "sfam.pt"
