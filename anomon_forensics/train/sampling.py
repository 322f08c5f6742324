"""The order training frames are drawn in: rare steering commands drawn more often.

Most driving is near straight ahead, so a monitor trained on frames as they come sees a sharp
bend's command a few dozen times per epoch and learns it worst. Its curve's minimum then lags
the recorded command through every long bend, and those seconds are what a calibrated
threshold meets first on unseen drives. Drawing frames with a weight that falls with how
common their command is evens this out without inventing data. It is off by default: on
unseen drives it did not lower false alarms but raised them (``bench/steering_balance.py``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def steering_weights(
    steering: npt.NDArray[np.float64], bins: int = 15, power: float = 0.5, cap: float = 10.0
) -> npt.NDArray[np.float64]:
    """Per frame ``(F,)``: a draw weight ``count(bin)^-power`` over ``bins`` equal bins of the
    command's range, at most ``cap`` times the commonest bin's, normalised to sum to 1.

    ``power`` 0 draws every frame alike; 1 draws every bin alike. The square root keeps a
    bend's few frames from being drawn so often that the monitor learns them by heart."""
    values = np.asarray(steering, dtype=np.float64)
    if values.size == 0:
        return values.copy()
    low, high = float(values.min()), float(values.max())
    if high - low < 1e-12 or power == 0:
        return np.full(values.size, 1.0 / values.size)
    which = np.minimum(((values - low) / (high - low) * bins).astype(np.int64), bins - 1)
    counts = np.bincount(which, minlength=bins).astype(np.float64)
    per_bin = np.minimum((counts.max() / np.maximum(counts, 1.0)) ** power, cap)
    weights = per_bin[which]
    return weights / weights.sum()


def balanced_order(
    index: npt.NDArray[np.int64],
    steering: npt.NDArray[np.float64],
    rng: np.random.Generator,
    power: float = 0.5,
) -> npt.NDArray[np.int64]:
    """One epoch's frames ``(len(index),)``: ``index`` drawn with replacement by
    :func:`steering_weights` of their ``steering (len(index),)``; with ``power`` 0, a plain
    permutation of ``index`` (each frame once)."""
    if power == 0:
        return rng.permutation(index)
    weights = steering_weights(steering, power=power)
    return rng.choice(index, size=index.size, replace=True, p=weights)
