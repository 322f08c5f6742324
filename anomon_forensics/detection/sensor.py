"""Sensor health from the monitors' own curves (beyond the paper).

Both monitors judge where a curve's minimum lies. How the curve looks says whether the camera
still shows a scene the monitor knows: how well the best candidate fits (CFAM's lowest energy,
SFAM's best DSSIM: noise and black frames fit badly), how far the curve rises above it (a flat
curve: the image no longer says anything about the command) and how much it changed over the
last :data:`CHANGE_SPAN_S` (a frozen camera repeats one curve exactly). The curves alone do
not tell heavy pixel noise from a hard scene on every vehicle, so a fourth feature is taken
from the frame itself: its fine detail at the camera's own size
(``ingest.decode.scene_detail``), which noise raises far above any nominal frame. (Measured on
a monitor's shrunken input image, as model files calibrated before ``detail_at`` do, most of
the noise is averaged away: ``bench/noise_detail.py``.) Only a rise counts: detail also falls
with dusk, fog or a low-contrast road. The exception is a blank frame (black, white or a
covered lens, to which ``scene_detail`` gives no detail at all), whose fall counts too: the
curves do not always tell it (CFAM's on a near-black frame look nominal), and no light makes a
working camera's frame blank. Each feature is taken as a logarithm and compared with nominal
driving by a robust z-score, on the side a failing camera moves it to; a frame's sensor score
is the largest of them, calibrated and triggered like a deviation. Model files calibrated
before the detail feature have three features and are scored on those.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
FEATURES = ("fit", "spread", "change", "detail")
DETAIL = FEATURES.index("detail")
#: Which way each feature leaves nominal driving when the camera fails: +1 only upwards (a
#: worse best fit), -1 only downwards (a flatter curve), 0 both (a frozen curve changes less,
#: a noisy one more), +1 for the image detail (noise adds it; less of it is often the light).
#: A better fit or a steeper curve than usual is no sensor fault.
SIDES = np.array([1.0, -1.0, 0.0, 1.0])
#: Added before the logarithm, relative to the feature's nominal median: an exact zero (a
#: repeated curve) stays finite, and differences far under the curve's scale count as zero.
RELATIVE_FLOOR = 1e-6
#: The smallest scale of a log-feature: changes under 1 % are never a fault by themselves.
MIN_SCALE = np.full(len(FEATURES), 0.01)
#: The curve's change is measured over this much time, not one frame: on a 30 Hz camera two
#: consecutive curves differ by little more than the network's own jitter, and a one-frame
#: change dips far under its median on nominal driving (the van's sensor part raised 21 false
#: alarms in 4.8 hours of folds that way). Over a fixed span the feature means the same on
#: every camera rate; a frozen camera shows it once frozen for that long.
CHANGE_SPAN_S = 0.2
#: The chi-square distribution's 10 % quantile for 1-10 degrees of freedom: a few drives'
#: spread understates how far the next drive may lie, so its 90 % upper bound is used.
CHI2_10 = (0.01579, 0.2107, 0.5844, 1.0636, 1.6103, 2.2041, 2.8331, 3.4895, 4.1682, 4.8652)


def between_drive_spread(centres: FloatArray) -> FloatArray:
    """``centres: (D, K)`` each drive's typical feature values -> ``(K,)`` the 90 % upper
    confidence bound of their standard deviation (zero for one drive)."""
    drives = int(np.isfinite(centres).all(axis=1).sum())
    if drives < 2:
        return np.zeros(centres.shape[1])
    dof = drives - 1
    if dof <= len(CHI2_10):
        quantile = CHI2_10[dof - 1]
    else:  # Wilson and Hilferty's approximation, close for more degrees of freedom
        quantile = dof * (1 - 2 / (9 * dof) - 1.2816 * np.sqrt(2 / (9 * dof))) ** 3
    spread = np.nanstd(centres, axis=0, ddof=1)
    return np.nan_to_num(spread) * np.sqrt(dof / quantile)


def change_lag(span_s: float | None, step_ns: int) -> int:
    """The monitor steps, ``step_ns`` apart, that make up ``span_s`` (at least one; one where
    the span is None, as in files calibrated before it, or the drive has no frame interval)."""
    if not span_s or step_ns <= 0:
        return 1
    return max(1, round(span_s * 1e9 / step_ns))


def curve_features(
    curves: npt.NDArray[np.floating], lag: int = 1, detail: FloatArray | None = None
) -> FloatArray:
    """``curves: (F, N)`` and ``detail: (F,)`` -> ``(F, 4)``: per frame the curve's minimum,
    its range, the mean absolute change from the curve ``lag`` frames before (NaN for the
    first frames and where a curve is missing) and the image detail (NaN when not given)."""
    values = np.asarray(curves, dtype=np.float64)
    low = np.where(np.isfinite(values).all(axis=1), values.min(axis=1), np.nan)
    spread = values.max(axis=1) - low
    change = np.full(values.shape[0], np.nan)
    if values.shape[0] > lag:
        change[lag:] = np.abs(values[lag:] - values[:-lag]).mean(axis=1)
    if detail is None:
        detail = np.full(values.shape[0], np.nan)
    return np.stack([low, spread, change, np.asarray(detail, dtype=np.float64)], axis=1)


#: Where the detail feature is measured: on the camera's frame, or (files calibrated before
#: the camera's) on the monitor's input image.
DetailAt = Literal["camera", "input"]


@dataclass(frozen=True)
class SensorNorm:
    """Nominal centre and robust scale of each log-feature: ``(K,)`` each (K = 4, or 3 in
    files from before the detail feature), the floor added before the logarithm, where the
    detail the norm was fitted on is measured, and the span the curve's change is taken over
    (None: one monitor step, in files from before it)."""

    floor: FloatArray
    centre: FloatArray
    scale: FloatArray
    detail_at: DetailAt = "camera"
    change_span_s: float | None = None

    def lag(self, frame_ns: int, stride: int = 1) -> int:
        """Frames, ``frame_ns`` apart, between the curves whose change is taken, for a
        monitor that steps every ``stride`` frames (a whole number of its steps)."""
        return stride * change_lag(self.change_span_s, stride * frame_ns)

    def score(
        self, curves: npt.NDArray[np.floating], lag: int = 1, detail: FloatArray | None = None
    ) -> FloatArray:
        """``curves: (F, N)``, ``detail: (F,)`` -> ``(F,)`` the largest robust z-score of the
        frame's features (NaN where none is defined); see :func:`curve_features`."""
        used = self.centre.size
        features = curve_features(curves, lag, detail)[:, :used]
        logged = np.log(features + self.floor)  # (F, K)
        signed = (logged - self.centre) / self.scale
        sides = SIDES[:used]
        z = np.where(sides == 0, np.abs(signed), np.maximum(sides * signed, 0.0))
        if used > DETAIL:
            blank = features[:, DETAIL] == 0.0
            z[blank, DETAIL] = np.abs(signed[blank, DETAIL])
        finite = np.isfinite(z)
        best = np.where(finite, z, -np.inf).max(axis=1)
        return np.where(finite.any(axis=1), best, np.nan)

    def as_dict(self) -> dict[str, Any]:
        values: dict[str, Any] = {
            "features": list(FEATURES),
            "floor": self.floor.tolist(),
            "centre": self.centre.tolist(),
            "scale": self.scale.tolist(),
            "detail_at": self.detail_at,
        }
        if self.change_span_s is not None:
            values["change_span_s"] = self.change_span_s
        return values

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SensorNorm:
        return cls(
            np.asarray(values["floor"], dtype=np.float64),
            np.asarray(values["centre"], dtype=np.float64),
            np.asarray(values["scale"], dtype=np.float64),
            "camera" if values.get("detail_at") == "camera" else "input",
            None if values.get("change_span_s") is None else float(values["change_span_s"]),
        )


Details = list[FloatArray] | None


def _features(
    curves: list[npt.NDArray[np.floating]], details: Details, lag: int
) -> list[FloatArray]:
    """Each drive's ``(F, K)`` features: all four with ``details``, the curves' three without."""
    if details is None:
        return [curve_features(c, lag)[:, :3] for c in curves]
    # A blank frame's detail is no nominal frame's: it does not move the norm.
    kept = [np.where(np.asarray(d) == 0.0, np.nan, d) for d in details]
    return [curve_features(c, lag, d) for c, d in zip(curves, kept, strict=True)]


def fit_norm(
    curves: list[npt.NDArray[np.floating]], details: Details = None, step_ns: int | None = None
) -> SensorNorm:
    """The nominal statistics of the features of ``curves`` (one ``(F, N)`` array per drive,
    consecutive curves one monitor step, ``step_ns``, apart) and of ``details`` (one ``(F,)``
    detail at the camera's size per drive; None: the curves' features only). The change is
    taken over :data:`CHANGE_SPAN_S`; with no ``step_ns``, over one step.

    The scale has two parts: how much a feature varies within a drive, and how much its
    typical value may move from one drive to the next (lighting, road, camera), as bounded by
    :func:`between_drive_spread`: an unseen drive is scored against drives other than
    itself."""
    span = None if step_ns is None else CHANGE_SPAN_S
    features = _features(curves, details, change_lag(span, step_ns or 1))
    used = features[0].shape[1]
    median = np.nanmedian(np.concatenate(features), axis=0)
    floor = np.maximum(np.abs(median) * RELATIVE_FLOOR, 1e-12)
    per_drive = [np.log(f + floor) for f in features if np.isfinite(f).any()]
    centre = np.nanmedian(np.concatenate(per_drive), axis=0)
    centres = np.array([np.nanmedian(d, axis=0) for d in per_drive])  # (D, K)
    # Within drives, about each drive's own centre, a robust scale: the MAD, or where most
    # frames share one value, the central 90 %'s width (both are the standard deviation of a
    # normal distribution).
    residual = np.concatenate([d - c for d, c in zip(per_drive, centres, strict=True)])
    mad = np.nanmedian(np.abs(residual), axis=0) * 1.4826
    low, high = np.nanquantile(residual, [0.05, 0.95], axis=0)
    within = np.maximum(mad, (high - low) / 3.29)
    scale = np.sqrt(within**2 + between_drive_spread(centres) ** 2)
    return SensorNorm(floor, centre, np.maximum(scale, MIN_SCALE[:used]), change_span_s=span)


def cross_fitted_scores(
    curves: list[npt.NDArray[np.floating]], details: Details = None, step_ns: int | None = None
) -> list[FloatArray]:
    """Each drive's ``(F,)`` sensor scores about the centre fitted on the other drives (its
    own where there is one drive only), at the scale of the norm of all of them: the scores
    an unseen drive gets from that norm, for calibrating the alarm level (a centre fitted on
    a drive suits that drive better than any other). ``step_ns``: as for :func:`fit_norm`."""
    per_drive = list(details) if details is not None else [None] * len(curves)
    norm = fit_norm(list(curves), details, step_ns)
    lag = norm.lag(step_ns or 1)
    if len(curves) < 2:
        return [norm.score(c, lag, d) for c, d in zip(curves, per_drive, strict=True)]

    def others(i: int) -> SensorNorm:
        rest = None if details is None else [d for j, d in enumerate(details) if j != i]
        centre = fit_norm([c for j, c in enumerate(curves) if j != i], rest, step_ns).centre
        return replace(norm, centre=centre)

    return [
        others(i).score(curve, lag, detail)
        for i, (curve, detail) in enumerate(zip(curves, per_drive, strict=True))
    ]
