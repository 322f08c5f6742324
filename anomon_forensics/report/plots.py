"""Figures in the paper's style. Functions return matplotlib figures and write nothing."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")

import numpy as np
import numpy.typing as npt
from matplotlib.figure import Figure


def curve_strip(
    images: Sequence[npt.NDArray[np.uint8]],
    curves: npt.NDArray[np.floating],
    grid: npt.NDArray[np.float64],
    recorded: Sequence[float],
    titles: Sequence[str],
    ylabel: str = "energy",
) -> Figure:
    """Frames on top, each frame's curve below it with the recorded command as a red dot.

    Paper Figs. 5-6 (CFAM energy) and 8-9 (SFAM DSSIM). ``curves: (K, N)`` over ``grid: (N,)``.
    """
    count = len(images)
    figure = Figure(figsize=(2.3 * count, 4.2), layout="constrained")
    axes = figure.subplots(2, count, squeeze=False, height_ratios=[1, 1.15])
    for column in range(count):
        top, bottom = axes[0][column], axes[1][column]
        top.imshow(images[column])
        top.set_axis_off()
        top.set_title(titles[column], fontsize=8)
        curve = curves[column]
        bottom.plot(grid, curve, color="tab:blue", lw=1.4)
        best = int(np.argmin(curve))
        bottom.plot(grid[best], curve[best], "v", color="tab:green", ms=6, label="minimum")
        value = float(np.interp(recorded[column], grid, curve))
        bottom.plot(recorded[column], value, "o", color="red", ms=6, label="recorded")
        bottom.set_xlabel("steering command", fontsize=8)
        if column == 0:
            bottom.set_ylabel(ylabel, fontsize=8)
            bottom.legend(fontsize=6, loc="upper center")
        bottom.tick_params(labelsize=7)
        bottom.grid(alpha=0.3)
    return figure
