"""Procedurally generated roads: smooth random curvature with straights and left/right bends."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

#: Spacing of the sampled centreline, metres.
STEP_M = 0.25


@dataclass(frozen=True)
class RoadConfig:
    lane_width_m: float = 3.5
    lanes: int = 2
    straight_m: tuple[float, float] = (40.0, 110.0)
    bend_m: tuple[float, float] = (45.0, 100.0)
    radius_m: tuple[float, float] = (28.0, 70.0)
    transition_m: float = 15.0

    @property
    def width_m(self) -> float:
        return self.lane_width_m * self.lanes


@dataclass(frozen=True)
class Segment:
    """A stretch of road: ``kind`` is ``straight``, ``left`` or ``right``."""

    kind: str
    start_m: float
    end_m: float


@dataclass
class Road:
    """A centreline sampled every :data:`STEP_M` metres of arc length.

    ``s, x, y, heading, curvature`` are ``(P,)``; curvature is positive for left bends.
    ``objects`` is ``(K, 4)``: arc length, lateral offset (left positive), height, width.
    """

    config: RoadConfig
    s: FloatArray
    x: FloatArray
    y: FloatArray
    heading: FloatArray
    curvature: FloatArray
    segments: list[Segment]
    objects: FloatArray

    def at(self, s: float | FloatArray) -> tuple[Any, Any, Any]:
        """Centreline ``(x, y, heading)`` at arc length ``s``."""
        return (
            np.interp(s, self.s, self.x),
            np.interp(s, self.s, self.y),
            np.interp(s, self.s, self.heading),
        )

    def curvature_at(self, s: float | FloatArray) -> Any:
        return np.interp(s, self.s, self.curvature)

    def project(
        self, x: float, y: float, s_hint: float, window_m: float = 30.0
    ) -> tuple[float, float]:
        """Arc length and signed lateral offset (left positive) of a point near ``s_hint``."""
        lo = np.searchsorted(self.s, s_hint - window_m)
        hi = np.searchsorted(self.s, s_hint + window_m)
        dx = self.x[lo:hi] - x
        dy = self.y[lo:hi] - y
        i = lo + int(np.argmin(dx * dx + dy * dy))
        h = self.heading[i]
        ex, ey = x - self.x[i], y - self.y[i]
        along = ex * np.cos(h) + ey * np.sin(h)
        lateral = -ex * np.sin(h) + ey * np.cos(h)
        return float(self.s[i] + along), float(lateral)


def generate_road(length_m: float, seed: int, config: RoadConfig | None = None) -> Road:
    """A reproducible road at least ``length_m`` long that starts straight and has both bends."""
    config = config or RoadConfig()
    rng = np.random.default_rng(seed)
    segments: list[Segment] = []
    kinds: list[str] = []
    position = 0.0
    first = float(rng.uniform(*config.straight_m))
    segments.append(Segment("straight", 0.0, first))
    position = first
    turn = "left" if rng.random() < 0.5 else "right"
    while position < length_m + 200.0:
        bend = float(rng.uniform(*config.bend_m))
        segments.append(Segment(turn, position, position + bend))
        kinds.append(turn)
        position += bend
        straight = float(rng.uniform(*config.straight_m))
        segments.append(Segment("straight", position, position + straight))
        position += straight
        # Mostly alternate, sometimes repeat, so both bend directions always appear.
        if rng.random() < 0.75 or len(set(kinds)) < 2:
            turn = "right" if turn == "left" else "left"
    s = np.arange(0.0, position, STEP_M)
    target = np.zeros_like(s)
    for segment in segments:
        if segment.kind == "straight":
            continue
        radius = float(rng.uniform(*config.radius_m))
        sign = 1.0 if segment.kind == "left" else -1.0
        inside = (s >= segment.start_m) & (s < segment.end_m)
        target[inside] = sign / radius
    # Smooth the curvature steps into ramps (clothoid-like transitions).
    window = max(1, int(config.transition_m / STEP_M))
    kernel = np.ones(window) / window
    curvature = np.convolve(target, kernel, mode="same")
    heading = np.concatenate([[0.0], np.cumsum(curvature[:-1] * STEP_M)])
    x = np.concatenate([[0.0], np.cumsum(np.cos(heading[:-1]) * STEP_M)])
    y = np.concatenate([[0.0], np.cumsum(np.sin(heading[:-1]) * STEP_M)])
    objects = _roadside_objects(rng, position, config)
    return Road(config, s, x, y, heading, curvature, segments, objects)


def _roadside_objects(rng: np.random.Generator, length_m: float, config: RoadConfig) -> FloatArray:
    """Poles, signs and boxes beside the road, every 15-45 m on a random side."""
    rows = []
    position = float(rng.uniform(10, 30))
    while position < length_m:
        side = 1.0 if rng.random() < 0.5 else -1.0
        lateral = side * (config.width_m / 2 + float(rng.uniform(1.5, 6.0)))
        height = float(rng.uniform(0.8, 3.5))
        width = float(rng.uniform(0.2, 1.5))
        rows.append((position, lateral, height, width))
        position += float(rng.uniform(15, 45))
    return np.asarray(rows, dtype=np.float64).reshape(-1, 4)
