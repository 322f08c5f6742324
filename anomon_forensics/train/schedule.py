"""Learning-rate schedules: the rate of each optimiser step of a run."""

from __future__ import annotations

import math

import torch

SCHEDULES = ("constant", "cosine")


def scheduled_rate(schedule: str, base: float, step: int, total: int) -> float:
    """The rate of step ``step`` (from 0) of ``total``: ``constant`` keeps ``base``;
    ``cosine`` falls from ``base`` to 0 along half a cosine, so the last epochs settle
    instead of swinging about the optimum at the full rate."""
    if schedule == "constant":
        return base
    if schedule == "cosine":
        return base * 0.5 * (1.0 + math.cos(math.pi * min(step, total) / max(total, 1)))
    raise ValueError(f"unknown learning-rate schedule {schedule!r}; choose {', '.join(SCHEDULES)}")


def set_rate(optimiser: torch.optim.Optimizer, rate: float) -> None:
    for group in optimiser.param_groups:
        group["lr"] = rate
