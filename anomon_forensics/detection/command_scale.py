"""CFAM's deviation measured in the nominal commands' own quantiles.

``|recorded - best|`` in steering units weighs every unit alike, but the controller does not
use every unit alike: it spends most of its time near straight ahead and a small share in
sharp bends, which training shows the monitor rarely, so CFAM's minimum is least certain
there and its largest nominal deviations lie there (its false alarms on unseen nominal drives
of three of the simulated vehicles all came in the sharpest bends of those drives). A
controller fault is a wrong decision between driving on and turning: it moves the command
across the bulk of where nominal commands lie. Measured as the share of nominal commands
between the recorded command and the curve's minimum, a deviation in a sharp bend counts
little and one across straight-ahead driving counts much
(``python bench/calibration_replay.py --variant shared steering-units``).

The distribution is blurred by one step of the candidate grid either way before its quantiles
are taken: a curve's minimum is not resolved more finely than a step, and where most commands
sit within a step of each other (straight ahead) the unblurred quantiles would turn a
difference the curve cannot resolve into a large one.

SFAM's deviation stays in steering units: its faults (a bias, a stuck or slipping wheel) are
physical offsets of the wheel, as large in a bend as on a straight.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from .command_lead import CommandLead, fit_lead

FloatArray = npt.NDArray[np.float64]
#: The monitors whose deviation is calibrated on a command scale.
SCALED_MONITORS = ("cfam",)
#: Commands the distribution is summarised by before blurring (their quantiles).
SAMPLES = 1001


@dataclass(frozen=True)
class CommandScale:
    """The blurred nominal distribution of recorded commands: at each of the increasing
    ``knots (K,)`` (steering units), the share ``levels (K,)`` of nominal commands below it;
    ``lead``: how the curve's minimum meets the commands that follow (``command_lead.py``;
    None: the frame's own command only, as calibrated before it)."""

    knots: FloatArray
    levels: FloatArray
    lead: CommandLead | None = None

    def share_below(self, command: FloatArray) -> FloatArray:
        """``(F,)`` the share of nominal commands below each ``command (F,)`` (NaN stays NaN;
        0 and 1 past the ends)."""
        values = np.asarray(command, dtype=np.float64)
        out = np.interp(np.nan_to_num(values), self.knots, self.levels)
        return np.where(np.isfinite(values), out, np.nan)

    def deviation(self, recorded: FloatArray, best: FloatArray, interval_ns: int = 0) -> FloatArray:
        """``(F,)`` the share of nominal commands between ``recorded (F,)`` and the curve's
        minimum ``best (F,)``: 0 to 1 (NaN where either is). With a lead and the frames'
        interval, the smallest share between each minimum and the commands that follow it
        (``CommandLead.gaps``)."""
        recorded_share, best_share = self.share_below(recorded), self.share_below(best)
        if self.lead is None:
            return np.abs(recorded_share - best_share)
        values = np.asarray(recorded, dtype=np.float64)
        return self.lead.gaps(values, recorded_share, best_share, interval_ns)

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"knots": self.knots.tolist(), "levels": self.levels.tolist()}
        if self.lead is not None:
            out["lead"] = self.lead.as_dict()
        return out

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> CommandScale:
        lead = values.get("lead")
        return cls(
            np.asarray(values["knots"], dtype=np.float64),
            np.asarray(values["levels"], dtype=np.float64),
            None if lead is None else CommandLead.from_dict(lead),
        )


def fit_scale(commands: Sequence[FloatArray], step: float, interval_ns: int = 0) -> CommandScale:
    """The scale of nominal ``commands`` (one ``(F,)`` array per drive, NaN: no command),
    their distribution blurred by ``step`` either way (a box kernel: each command counts as
    spread evenly over ``command +- step``); with the frames' ``interval_ns``, the lead of
    ``command_lead.py`` fitted on them too (0: none)."""
    pooled = np.concatenate([np.asarray(c, dtype=np.float64) for c in commands])
    pooled = pooled[np.isfinite(pooled)]
    if pooled.size == 0:
        raise ValueError("no recorded command to fit a command scale on")
    width = max(float(step), 1e-12)
    samples = np.quantile(pooled, np.linspace(0.0, 1.0, SAMPLES))
    # The blurred distribution is linear between the ends of the samples' spreads: exact there.
    knots = np.unique(np.concatenate([samples - width, samples + width]))
    ramps = np.clip((knots[:, None] - samples[None, :] + width) / (2 * width), 0.0, 1.0)
    return CommandScale(knots, ramps.mean(axis=1), fit_lead(commands, interval_ns))


def cross_fitted_deviations(
    recorded: Sequence[FloatArray],
    best: Sequence[FloatArray],
    step: float,
    interval_ns: int = 0,
) -> list[FloatArray]:
    """Each drive's ``(F,)`` deviation on the scale fitted on the other drives (its own where
    there is one drive only): what an unseen drive's deviation is, for calibrating the alarm
    level (a drive's own sharpest bends widen the scale's tails for that drive). With the
    frames' ``interval_ns``, each scale has its lead (``fit_scale``)."""
    if len(recorded) < 2:
        scale = fit_scale(recorded, step, interval_ns)
        return [scale.deviation(r, b, interval_ns) for r, b in zip(recorded, best, strict=True)]
    out = []
    for i, (r, b) in enumerate(zip(recorded, best, strict=True)):
        scale = fit_scale([c for j, c in enumerate(recorded) if j != i], step, interval_ns)
        out.append(scale.deviation(r, b, interval_ns))
    return out
