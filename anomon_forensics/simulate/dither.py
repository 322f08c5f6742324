"""Exploration in the controller's commands, for training drives of the system monitor.

A deterministic controller's command is a function of what the camera sees, so a predictor
trained on its drives can foresee the vehicle's motion from the road alone and ignore the
command; SFAM must not learn that, or it cannot tell a stuck wheel from a good one. Dither
breaks the link: every 0.6-2 s the controller's command is left alone, offset by a random
amount, or replaced by a random constant (a straight wheel on a bend, a turn on a straight),
and kept within ``LIMIT``. The vehicle still does exactly what the log records, so a
dithered drive is nominal for SFAM; it is not for CFAM, whose nominal is the controller's own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Share of the segments that leave the command alone, offset it, and replace it.
MODES = {"free": 0.4, "offset": 0.3, "set": 0.3}
SEGMENT_S = (0.6, 2.0)
#: Dithered commands stay within this (a little more than the sharpest bend of either
#: environment needs), so that dither does not widen the range the monitor is trained on.
LIMIT = 0.35


@dataclass
class Segment:
    start_s: float
    mode: str
    #: The offset ("offset") or the command ("set").
    value: float


class Dither:
    """Commands with exploration of size ``size`` (0: the controller's own commands)."""

    def __init__(self, size: float, seconds: float, seed: int) -> None:
        # Its own generator, so that a drive without dither is the same as before it existed.
        rng = np.random.default_rng([seed, 0xD1])
        self.segments: list[Segment] = []
        at = 0.0
        names, weights = list(MODES), np.array(list(MODES.values()))
        while size > 0 and at < seconds:
            mode = str(rng.choice(names, p=weights / weights.sum()))
            self.segments.append(Segment(at, mode, float(rng.uniform(-size, size))))
            at += float(rng.uniform(*SEGMENT_S))
        self._index = 0

    def command(self, t: float, command: float) -> float:
        """The command published at ``t`` (seconds, non-decreasing between calls)."""
        if not self.segments:
            return command
        while self._index + 1 < len(self.segments) and self.segments[self._index + 1].start_s <= t:
            self._index += 1
        segment = self.segments[self._index]
        if segment.mode == "offset":
            command = command + segment.value
        elif segment.mode == "set":
            command = segment.value
        return max(-LIMIT, min(LIMIT, command))
