"""CFAM's minimum met by the commands the controller gives over the next half second.

CFAM reads one frame and answers with the command that frame calls for; the controller turns
from what it saw a moment before and reaches that command a little later. Into and out of a
bend CFAM's minimum runs ahead of the recorded command by up to about half a second, and where
the command then crosses straight-ahead driving, the bulk of the nominal commands, the
deviation on the command scale is large for as long: the largest nominal CUSUM episodes on
the simulated vehicles, and so the alarm levels that made controller faults alarm a second or
more late (``python bench/cfam_seeds.py --variant shared no-lead``).

An analysis is offline, so the next half second of commands is known: a frame's deviation is
the smallest share of nominal commands between the curve's minimum and any command the
controller gives from this frame to :data:`LEAD_S` later. Only commands it reaches smoothly
count: no step on the way may change faster than :data:`RATE_MARGIN` times the fastest
(:data:`RATE_QUANTILE`) change of the nominal commands. A controller fault's command does not
move to meet the minimum: a stale command stays where it was while the road opens out, a
wrong one is held, and where either ends the command jumps back, faster than nominal driving
ever turns (on the simulated vehicles at least 8 times the nominal commands' 99.9th
percentile change), so no fault frame is forgiven by its own ending. What is forgiven is a
controller that reaches the right command smoothly within half a second.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
#: How far ahead the controller's commands meet CFAM's minimum (s).
LEAD_S = 0.5
#: The nominal change of command, per second, that a smooth step may exceed this many times.
RATE_MARGIN = 2.0
#: The fastest nominal change is taken at this quantile of the steps (robust to one glitch).
RATE_QUANTILE = 0.999


@dataclass(frozen=True)
class CommandLead:
    """``seconds`` ahead; ``max_rate``: the fastest smooth change of command (steering units
    per second)."""

    seconds: float
    max_rate: float

    def frames(self, interval_ns: int) -> int:
        """The lead in frames ``interval_ns`` apart (0: no frame interval)."""
        if interval_ns <= 0:
            return 0
        return max(0, round(self.seconds * 1e9 / interval_ns))

    def gaps(
        self,
        recorded: FloatArray,
        recorded_share: FloatArray,
        best_share: FloatArray,
        interval_ns: int,
    ) -> FloatArray:
        """``(F,)`` the smallest ``|recorded_share - best_share|`` of each frame's minimum
        against the commands of this frame and the next :meth:`frames` that the command
        ``recorded (F,)`` (steering units) reaches from this frame with no step faster than
        ``max_rate``. NaN where this frame's command or minimum is."""
        gaps = np.abs(recorded_share - best_share)
        ahead = min(self.frames(interval_ns), gaps.size - 1)
        if ahead <= 0:
            return gaps
        with np.errstate(invalid="ignore"):
            rate = np.abs(np.diff(recorded)) / (interval_ns / 1e9)  # (F-1,) frame t to t+1
        smooth = np.nan_to_num(rate, nan=np.inf) <= self.max_rate
        reached = np.ones(gaps.size - 1, dtype=bool)  # frame t reaches t + lag smoothly
        for lag in range(1, ahead + 1):
            reached = reached[: gaps.size - lag] & smooth[lag - 1 :]
            later = np.abs(recorded_share[lag:] - best_share[:-lag])
            head = gaps[:-lag]
            gaps[:-lag] = np.where(reached & (later < head), later, head)
        return gaps

    def as_dict(self) -> dict[str, Any]:
        return {"seconds": self.seconds, "max_rate": self.max_rate}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> CommandLead:
        seconds, rate = float(values["seconds"]), float(values["max_rate"])
        if not (np.isfinite(seconds) and seconds >= 0 and rate >= 0):
            raise ValueError(f"command lead {seconds} s at {rate} per second is not valid")
        return cls(seconds, rate)


def naive_gaps(
    lead: CommandLead,
    recorded: FloatArray,
    recorded_share: FloatArray,
    best_share: FloatArray,
    interval_ns: int,
) -> FloatArray:
    """Reference path of :meth:`CommandLead.gaps`: frame by frame, walking ahead until a step
    is too fast."""
    out = np.abs(recorded_share - best_share)
    dt = interval_ns / 1e9
    for t in range(out.size):
        if not np.isfinite(out[t]):
            continue
        for later in range(t + 1, min(out.size, t + lead.frames(interval_ns) + 1)):
            step = abs(recorded[later] - recorded[later - 1]) / dt
            if not step <= lead.max_rate:
                break
            gap = abs(recorded_share[later] - best_share[t])
            if np.isfinite(gap):
                out[t] = min(out[t], gap)
    return out


def fit_lead(commands: Sequence[FloatArray], interval_ns: int) -> CommandLead | None:
    """The lead for nominal ``commands`` (one ``(F,)`` array per drive, steering units, NaN:
    no command) recorded ``interval_ns`` apart; None where no two consecutive frames have a
    command (no rate to measure)."""
    if interval_ns <= 0:
        return None
    steps = [np.abs(np.diff(np.asarray(c, dtype=np.float64))) for c in commands]
    pooled = np.concatenate(steps) if steps else np.zeros(0)
    pooled = pooled[np.isfinite(pooled)]
    if pooled.size == 0:
        return None
    fastest = float(np.quantile(pooled, RATE_QUANTILE)) / (interval_ns / 1e9)
    return CommandLead(LEAD_S, RATE_MARGIN * fastest)
