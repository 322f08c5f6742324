"""Sensor health from the monitors' own curves (beyond the paper).

Both monitors judge where a curve's minimum lies. How the curve looks says whether the camera
still shows a scene the monitor knows: how well the best candidate fits (CFAM's lowest energy,
SFAM's best DSSIM: noise and black frames fit badly), how far the curve rises above it (a
flat curve: the image no longer says anything about the command) and how much it changed
since the last frame (a frozen camera repeats one curve exactly). Each feature is taken as a
logarithm and compared with nominal driving by a robust z-score, on the side a failing camera
moves it to; a frame's sensor score is the largest of them, calibrated and triggered like a
deviation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
FEATURES = ("fit", "spread", "change")
#: Which way each feature leaves nominal driving when the camera fails: +1 only upwards (a
#: worse best fit), -1 only downwards (a flatter curve), 0 both (a frozen curve changes less,
#: a noisy one more). A better fit or a steeper curve than usual is no sensor fault.
SIDES = np.array([1.0, -1.0, 0.0])
#: Added before the logarithm, relative to the feature's nominal median: an exact zero (a
#: repeated curve) stays finite, and differences far under the curve's scale count as zero.
RELATIVE_FLOOR = 1e-6
#: The smallest scale of a log-feature: changes under 1 % are never a fault by themselves.
MIN_SCALE = np.full(3, 0.01)


def curve_features(curves: npt.NDArray[np.floating], lag: int = 1) -> FloatArray:
    """``curves: (F, N)`` -> ``(F, 3)``: per frame the curve's minimum, its range and the
    mean absolute change from the curve ``lag`` frames before (NaN for the first frames and
    where a curve is missing)."""
    values = np.asarray(curves, dtype=np.float64)
    low = np.where(np.isfinite(values).all(axis=1), values.min(axis=1), np.nan)
    spread = values.max(axis=1) - low
    change = np.full(values.shape[0], np.nan)
    if values.shape[0] > lag:
        change[lag:] = np.abs(values[lag:] - values[:-lag]).mean(axis=1)
    return np.stack([low, spread, change], axis=1)


@dataclass(frozen=True)
class SensorNorm:
    """Nominal centre and robust scale of each log-feature: ``(3,)`` each, and the floor
    added before taking the logarithm."""

    floor: FloatArray
    centre: FloatArray
    scale: FloatArray

    def score(self, curves: npt.NDArray[np.floating], lag: int = 1) -> FloatArray:
        """``curves: (F, N)`` -> ``(F,)`` the largest robust z-score of the frame's features
        (NaN where none is defined); ``lag``: see :func:`curve_features`."""
        logged = np.log(curve_features(curves, lag) + self.floor)  # (F, 3)
        signed = (logged - self.centre) / self.scale
        z = np.where(SIDES == 0, np.abs(signed), np.maximum(SIDES * signed, 0.0))
        finite = np.isfinite(z)
        best = np.where(finite, z, -np.inf).max(axis=1)
        return np.where(finite.any(axis=1), best, np.nan)

    def as_dict(self) -> dict[str, Any]:
        return {
            "features": list(FEATURES),
            "floor": self.floor.tolist(),
            "centre": self.centre.tolist(),
            "scale": self.scale.tolist(),
        }

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SensorNorm:
        return cls(
            np.asarray(values["floor"], dtype=np.float64),
            np.asarray(values["centre"], dtype=np.float64),
            np.asarray(values["scale"], dtype=np.float64),
        )


def fit_norm(curves: list[npt.NDArray[np.floating]]) -> SensorNorm:
    """The nominal statistics of the features of ``curves`` (one ``(F, N)`` array per drive,
    consecutive curves one monitor step apart).

    The scale has two parts: how much a feature varies within a drive, and how much its
    typical value moves from one drive to the next (lighting, road, camera): an unseen drive
    is scored against drives other than itself."""
    features = [curve_features(c) for c in curves]
    median = np.nanmedian(np.concatenate(features), axis=0)
    floor = np.maximum(np.abs(median) * RELATIVE_FLOOR, 1e-12)
    per_drive = [np.log(f + floor) for f in features if np.isfinite(f).any()]
    centre = np.nanmedian(np.concatenate(per_drive), axis=0)
    centres = np.array([np.nanmedian(d, axis=0) for d in per_drive])  # (D, 3)
    # Within drives, about each drive's own centre, a robust scale: the MAD, or where most
    # frames share one value, the central 90 %'s width (both are the standard deviation of a
    # normal distribution).
    residual = np.concatenate([d - c for d, c in zip(per_drive, centres, strict=True)])
    mad = np.nanmedian(np.abs(residual), axis=0) * 1.4826
    low, high = np.nanquantile(residual, [0.05, 0.95], axis=0)
    within = np.maximum(mad, (high - low) / 3.29)
    between = np.nanstd(centres, axis=0, ddof=1) if len(centres) > 1 else np.zeros(3)
    scale = np.sqrt(within**2 + np.nan_to_num(between) ** 2)
    return SensorNorm(floor, centre, np.maximum(scale, MIN_SCALE))


def cross_fitted_scores(curves: list[npt.NDArray[np.floating]]) -> list[FloatArray]:
    """Each drive's ``(F,)`` sensor scores under the norm fitted on the other drives (its own
    where there is one drive only): the scores an unseen drive gets, for calibrating the
    alarm level; a norm fitted on a drive scores that drive better than any other."""
    if len(curves) < 2:
        return [fit_norm(list(curves)).score(c) for c in curves]
    return [
        fit_norm([c for j, c in enumerate(curves) if j != i]).score(curve)
        for i, curve in enumerate(curves)
    ]
