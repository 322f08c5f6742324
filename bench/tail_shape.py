"""Which tail shape predicts nominal evidence on driving the fit never saw.

    python bench/tail_shape.py [--folds compact shuttle] [--unseen sedan van truck]
                               [--monitors cfam sfam] [--multiples 1 2 4]

``calibrate`` sets each CUSUM level by extrapolating a generalized Pareto tail fitted to the
peaks of the nominal evidence's episodes (``detection/tail.py``, ``alarm_rate.py``). Its shape
decides how far above the highest peak seen the level goes: a few minutes of driving give
shape estimates anywhere from 0 to the cap of 1 for the same score. This bench checks each
way of choosing the shape against nominal driving the fit never saw, for every CUSUM
reference calibration tries, on each monitor's deviation (CFAM's on its command scale, as
``calibrate`` has it) and sensor channel:

- ``--folds`` vehicles: their 32 calibration minutes cut into four 8-minute folds; each fold
  fits, and the other 24 minutes are counted (the vehicle's unseen drives are not read);
- ``--unseen`` vehicles: fitted on the 8 calibration minutes of ``bench/generalisation.py``,
  counted on the vehicle's unseen nominal drives (32 minutes on the sedan, 16 on the van and
  the truck).

For each fit, reference and level at ``--multiples`` of the fit's highest peak, it sums the
episodes over the level the tail predicts for the held-out hours and those seen there, and
the Poisson log-likelihood of the counts seen (higher is better). The shapes: ``own, up to
1`` (each candidate its fitted shape, kept under 1 as before ``tail.SHAPE_RANGE`` was capped),
``shared, up to 1`` (the fitted candidate with the most episodes lends its shape to the others:
``calibrate``'s before the cap), ``shared, up to 0.5`` (``calibrate``'s now), and shapes fixed
at 0 (exponential), 0.25, 0.5 and 0.75, the scale fitted to the same exceedances. Scores come from
``bench/calibration_replay.py``'s cache (scored there when missing).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import calibration_replay as replay  # noqa: E402

from anomon_forensics.detection import alarm_rate, tail  # noqa: E402
from anomon_forensics.detection.calibrate import (  # noqa: E402
    SCALED_FLOOR,
    command_scaled,
    resolution_floor,
)
from anomon_forensics.detection.command_scale import SCALED_MONITORS, fit_scale  # noqa: E402
from anomon_forensics.detection.sensor import cross_fitted_scores, fit_norm  # noqa: E402
from anomon_forensics.detection.tail import TailFit, fit_tail  # noqa: E402
from anomon_forensics.detection.triggers import cusum  # noqa: E402
from anomon_forensics.scoring.energy import curve_minimum  # noqa: E402

FloatArray = npt.NDArray[np.float64]
FIXED = (0.0, 0.25, 0.5, 0.75)
#: The widest shapes fitted before ``tail.SHAPE_RANGE`` was capped at 0.5.
WIDE_RANGE = (-0.5, 1.0)
POLICIES = (
    "own, up to 1",
    "shared, up to 1",
    "shared, up to 0.5",
    *(f"fixed {s:g}" for s in FIXED),
)


@dataclass
class Tally:
    """Predicted and seen episodes over each multiple's levels, and the log-likelihood."""

    predicted: dict[float, float] = field(default_factory=dict)
    seen: dict[float, int] = field(default_factory=dict)
    log_likelihood: float = 0.0

    def add(self, multiple: float, predicted: float, seen: int) -> None:
        self.predicted[multiple] = self.predicted.get(multiple, 0.0) + predicted
        self.seen[multiple] = self.seen.get(multiple, 0) + seen
        mu = max(predicted, 1e-12)
        self.log_likelihood += seen * math.log(mu) - mu - math.lgamma(seen + 1)


Drives = list[replay.Drive]
#: One monitor's part of a set: its name, model record, fit drives and held-out drives.
Part = tuple[str, dict[str, Any], Drives, Drives]


def channel_scores(
    name: str, record: dict[str, Any], fit: Drives, held: Drives
) -> dict[str, tuple[list[FloatArray], list[FloatArray], int, float]]:
    """Per channel of monitor ``name``: the fit drives' scores as ``calibrate`` makes them,
    the held-out drives' scores by the same calibration, the frame interval and the floor."""
    interval = int(np.median([d.interval_ns for d in fit]))
    floor = resolution_floor(record)
    deviation_fit = [d.deviation for d in fit]
    deviation_held = [d.deviation for d in held]
    if name in SCALED_MONITORS:
        commands = [(d.recorded, curve_minimum(d.curves, d.grid)) for d in fit]
        deviation_fit = command_scaled(deviation_fit, commands, floor, interval)
        scale = fit_scale([c[0] for c in commands], floor, interval)
        detection = {"command_scale": scale.as_dict()}
        deviation_held = [replay.scored_deviation(d, detection) for d in held]
        floor = SCALED_FLOOR
    curves, details = [d.curves for d in fit], [d.detail for d in fit]
    norm = fit_norm(curves, details)
    return {
        name: (deviation_fit, deviation_held, interval, floor),
        f"{name}-sensor": (
            cross_fitted_scores(curves, details),
            [norm.score(d.curves, d.lag, d.detail) for d in held],
            interval,
            0.0,
        ),
    }


def candidates_within(
    scores: list[FloatArray], interval: int, floor: float, shapes: tuple[float, float]
) -> list[Any]:
    """``calibrate``'s CUSUM candidates of ``scores`` (one per reference, the shared shape
    lent), their tails fitted with shapes kept within ``shapes``."""
    kept = tail.SHAPE_RANGE
    tail.SHAPE_RANGE = shapes
    try:
        return alarm_rate._fit(scores, "cusum", 0.25, floor, interval, 10)
    finally:
        tail.SHAPE_RANGE = kept


def shaped(wide: Any, capped: Any, hours: float, policy: str) -> TailFit:
    """One reference's tail with its shape chosen by ``policy``, from its candidate fitted
    up to a shape of 1 (``wide``) and as ``calibrate`` fits it now (``capped``)."""
    if policy == "own, up to 1":
        kept = tail.SHAPE_RANGE
        tail.SHAPE_RANGE = WIDE_RANGE
        try:
            return fit_tail(wide.tail.peaks, hours)
        finally:
            tail.SHAPE_RANGE = kept
    if policy == "shared, up to 1":
        return wide.tail
    if policy == "shared, up to 0.5":
        return capped.tail
    return wide.tail.with_shape(float(policy.split()[1]))


def tally(
    fit_scores: list[FloatArray],
    held_scores: list[FloatArray],
    interval: int,
    floor: float,
    multiples: list[float],
    tallies: dict[str, Tally],
) -> None:
    fit_hours = sum(alarm_rate._hours(s, interval) for s in fit_scores)
    held_hours = sum(alarm_rate._hours(s, interval) for s in held_scores)
    wide = candidates_within(fit_scores, interval, floor, WIDE_RANGE)
    capped = candidates_within(fit_scores, interval, floor, tail.SHAPE_RANGE)
    held_peaks = [  # the references are the same quantiles whatever the shape
        alarm_rate.episode_peaks([cusum(s, c.rule.reference) for s in held_scores], 0.0)
        for c in wide
    ]
    for policy in POLICIES:
        for w, c, peaks in zip(wide, capped, held_peaks, strict=True):
            fit = shaped(w, c, fit_hours, policy)
            if not fit.fitted:
                continue
            top = float(fit.peaks.max())
            for m in multiples:
                level = top * m
                tallies[policy].add(m, fit.rate(level) * held_hours, int((peaks > level).sum()))


def run(
    sets: list[tuple[str, Callable[[], list[Part]]]],
    multiples: list[float],
) -> None:
    for label, make in sets:
        kinds: dict[str, dict[str, Tally]] = {}
        for name, record, fit, held in make():
            for channel, (fs, hs, interval, floor) in channel_scores(
                name, record, fit, held
            ).items():
                for kind in (channel, "all"):
                    tallies = kinds.setdefault(kind, {p: Tally() for p in POLICIES})
                    tally(fs, hs, interval, floor, multiples, tallies)
        print(f"## {label}", flush=True)
        for kind, tallies in kinds.items():
            for policy, t in tallies.items():
                counts = ", ".join(
                    f">{m:g}x: {t.predicted[m]:.1f} predicted, {t.seen[m]} seen"
                    for m in multiples
                    if m in t.predicted
                )
                print(
                    f"  {kind:12} {policy:11} {counts}; log-likelihood {t.log_likelihood:.1f}",
                    flush=True,
                )


def fold_sets(vehicle: str, monitors: tuple[str, ...]) -> list[Part]:
    found = replay.scored(vehicle, 32.0, monitors, 32.0, with_unseen=False)
    if found is None:
        return []
    out = []
    for name, part in found[0].items():
        drives = part["calibration"]
        for fold in range(len(drives) // 4):
            inside = set(range(fold * 4, fold * 4 + 4))
            fit = [d for i, d in enumerate(drives) if i in inside]
            held = [d for i, d in enumerate(drives) if i not in inside]
            out.append((name, part["record"], fit, held))
    return out


def unseen_sets(vehicle: str, monitors: tuple[str, ...]) -> list[Part]:
    minutes = 32.0 if vehicle in ("sedan", "compact", "shuttle") else 16.0
    # SFAM's held-out scores are its own, scored alone at its interval as calibrate scores.
    out = []
    for name in monitors:
        found = replay.scored(vehicle, minutes, (name,), 8.0)
        if found is None:
            continue
        part = found[0][name]
        held = [d for d in found[1][name] if not d.faults]
        out.append((name, part["record"], part["calibration"], held))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folds", nargs="*", default=["compact", "shuttle"])
    parser.add_argument("--unseen", nargs="*", default=["sedan", "van", "truck"])
    parser.add_argument("--monitors", nargs="+", default=["cfam"], choices=("cfam", "sfam"))
    parser.add_argument("--multiples", nargs="+", type=float, default=[1.0, 2.0, 4.0])
    args = parser.parse_args()
    monitors = tuple(args.monitors)
    sets: list[tuple[str, Callable[[], list[Part]]]] = []
    for v in args.folds:
        sets.append(
            (
                f"{v}, four 8-minute folds, each met by the other 24 minutes",
                partial(fold_sets, v, monitors),
            )
        )
    for v in args.unseen:
        sets.append(
            (
                f"{v}, 8 calibration minutes met by its unseen nominal drives",
                partial(unseen_sets, v, monitors),
            )
        )
    run(sets, args.multiples)


if __name__ == "__main__":
    main()
