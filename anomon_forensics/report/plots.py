"""Figures in the paper's style. Functions return matplotlib figures and write nothing."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")

import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure

#: How the report's figures are laid out: margins fixed in inches (``fixed``), or matplotlib's
#: constrained layout, which measures every tick label first and takes most of a report's
#: time (``constrained``; ``bench/report_figures.py`` compares the two).
LAYOUTS = ("fixed", "constrained")


def _grid(
    figure: Figure,
    rows: int,
    columns: int,
    layout: str,
    margins_in: tuple[float, float, float, float],
    gaps_in: tuple[float, float],
    height_ratios: Sequence[float] | None = None,
    sharex: bool = False,
) -> npt.NDArray[np.object_]:
    """``(rows, columns)`` axes. ``fixed``: ``margins_in`` (left, right, bottom, top) and
    ``gaps_in`` (between columns, between rows), in inches, room for what is drawn there."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, not {layout!r}")
    if layout == "constrained":
        figure.set_layout_engine("constrained")
        return figure.subplots(
            rows, columns, squeeze=False, height_ratios=height_ratios, sharex=sharex
        )
    width, height = figure.get_size_inches()
    left, right, bottom, top = margins_in
    across, down = gaps_in
    cell_width = (width - left - right - across * (columns - 1)) / columns
    cell_height = (height - bottom - top - down * (rows - 1)) / rows
    return figure.subplots(
        rows,
        columns,
        squeeze=False,
        height_ratios=height_ratios,
        sharex=sharex,
        gridspec_kw={
            "left": left / width,
            "right": 1 - right / width,
            "bottom": bottom / height,
            "top": 1 - top / height,
            "wspace": across / cell_width,
            "hspace": down / cell_height,
        },
    )


def curve_strip(
    images: Sequence[npt.NDArray[np.uint8]],
    curves: npt.NDArray[np.floating],
    grid: npt.NDArray[np.float64],
    recorded: Sequence[float],
    titles: Sequence[str],
    ylabel: str = "energy",
    layout: str = "fixed",
) -> Figure:
    """Frames on top, each frame's curve below it with the recorded command as a red dot.

    Paper Figs. 5-6 (CFAM energy) and 8-9 (SFAM DSSIM). ``curves: (K, N)`` over ``grid: (N,)``.
    """
    count = len(images)
    figure = Figure(figsize=(2.3 * count, 4.2))
    # Room for the y tick labels left of every curve, the x label below, a title on top.
    axes = _grid(figure, 2, count, layout, (0.55, 0.1, 0.42, 0.22), (0.5, 0.2), [1, 1.15])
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


#: The timeline's width: 11 inches up to five and a half minutes, then 30 s per inch (at
#: 100 dpi, 0.3 s per pixel) up to 80 inches, so a long log keeps its detail.
TIMELINE_MIN_IN, TIMELINE_MAX_IN, TIMELINE_S_PER_IN = 11.0, 80.0, 30.0


def timeline_width_in(span_s: float) -> float:
    return min(TIMELINE_MAX_IN, max(TIMELINE_MIN_IN, span_s / TIMELINE_S_PER_IN))


def timeline(
    t_s: npt.NDArray[np.float64],
    steering: npt.NDArray[np.float64],
    monitors: Sequence[tuple[str, npt.NDArray[np.float64], float, npt.NDArray[np.bool_]]],
    incidents: Sequence[tuple[float, float]] = (),
    cusum: Sequence[bool] = (),
    known: Sequence[tuple[float, float, str]] = (),
    layout: str = "fixed",
    scaled: Sequence[str] = (),
    led: Mapping[str, float] | None = None,
    standing: npt.NDArray[np.bool_] | None = None,
) -> Figure:
    """Steering over time, then each monitor's deviation with its threshold, anomalous frames as
    red dots and the trigger band shaded (paper Fig. 4). ``monitors``: (name, deviation,
    threshold, trigger) per monitor; ``cusum``: per monitor, whether its line is a CUSUM's
    reference level (frames over it add evidence) rather than a k-of-n threshold; ``known``:
    (start, end, kind) of the faults a truth or labels file records, hatched on every row;
    ``scaled``: the monitors whose deviation is on their command scale
    (``detection.command_scale``); ``led``: those of them whose minimum meets the commands
    that follow, with how many seconds of them (``detection.command_lead``); ``standing``:
    ``(F,)`` frames where the vehicle stood still, shaded grey on every row (not judged)."""
    rows = 1 + len(monitors)
    span = float(t_s[-1] - t_s[0]) if t_s.size else 0.0
    figure = Figure(figsize=(timeline_width_in(span), 1.9 + 1.8 * rows))
    # Room for the y labels on the left, the x label below, a title above every row.
    axes = _grid(figure, rows, 1, layout, (0.8, 0.15, 0.5, 0.3), (0, 0.35), sharex=True)[:, 0]
    axes[0].plot(t_s, steering, color="black", lw=1)
    axes[0].set_ylabel("steering")
    axes[0].set_title("recorded steering command", fontsize=9, loc="left")
    for start, end in incidents:
        for axis in axes:
            axis.axvspan(start, end, color="orange", alpha=0.15, lw=0)
    if standing is not None and standing.any():
        for axis in axes:
            axis.fill_between(
                t_s,
                0,
                1,
                where=standing,
                transform=axis.get_xaxis_transform(),
                color="grey",
                alpha=0.18,
                lw=0,
            )
        axes[0].annotate(
            "standing still: not judged",
            (float(t_s[np.argmax(standing)]), 1.0),
            xycoords=("data", "axes fraction"),
            va="bottom",
            fontsize=8,
            color="dimgrey",
        )
    for start, end, kind in known:
        for axis in axes:
            axis.axvspan(start, end, facecolor="none", edgecolor="grey", hatch="//", lw=0)
        axes[0].annotate(
            f"known: {kind}",
            (start, 1.0),
            xycoords=("data", "axes fraction"),
            va="bottom",
            fontsize=8,
            color="dimgrey",
        )
    kinds = list(cusum) + [False] * (len(monitors) - len(cusum))
    for axis, (name, deviation, threshold, fired), evidence in zip(
        axes[1:], monitors, kinds, strict=True
    ):
        line, dots = (
            ("CUSUM reference", "adds evidence") if evidence else ("threshold", "anomalous")
        )
        score = "score" if name == "SENSOR" else "deviation"
        axis.plot(t_s, deviation, color="tab:blue", lw=0.9, label=score)
        axis.axhline(threshold, color="tab:red", ls="--", lw=1, label=line)
        over = np.nan_to_num(deviation, nan=0.0) > threshold
        axis.plot(t_s[over], deviation[over], ".", color="red", ms=3, label=dots)
        top = np.nanmax(deviation) if np.isfinite(deviation).any() else 1.0
        axis.fill_between(
            t_s,
            0,
            top * 1.05,
            where=fired,
            color="red",
            alpha=0.12,
            lw=0,
            label="trigger",
            step="mid",
        )
        if name == "SENSOR":
            axis.set_ylabel("sensor score")
            axis.set_title(
                "sensor health: the curves' fit, flatness and change and the image's fine "
                "detail, against nominal driving",
                fontsize=9,
                loc="left",
            )
        else:
            measure = (
                "share of nominal commands between the best candidate and the nearest "
                f"recorded command of the next {led[name]:g} s"
                if led and name in led
                else "share of nominal commands between the recorded and the best candidate"
                if name in scaled
                else "|recorded - best candidate|"
            )
            axis.set_ylabel(f"{name} deviation")
            axis.set_title(f"{name}: {measure}", fontsize=9, loc="left")
        axis.legend(fontsize=7, loc="upper right", ncols=4)
    axes[-1].set_xlabel("time from first frame (s)")
    for axis in axes:
        axis.grid(alpha=0.3)
    return figure


def frame_strip(
    images: Sequence[npt.NDArray[np.uint8]],
    titles: Sequence[str],
    rows: int = 1,
    layout: str = "fixed",
) -> Figure:
    """Frames side by side with a caption each (``rows`` rows)."""
    count = len(images)
    columns = int(np.ceil(count / rows))
    figure = Figure(figsize=(2.1 * columns, 1.9 * rows))
    grid = _grid(figure, rows, columns, layout, (0.05, 0.05, 0.05, 0.22), (0.1, 0.27))
    axes: list[Axes] = list(grid.ravel())
    for axis in axes:
        axis.set_axis_off()
    for axis, image, title in zip(axes, images, titles, strict=False):
        axis.imshow(image)
        axis.set_title(title, fontsize=7)
    return figure


def prediction_pairs(
    real: Sequence[npt.NDArray[np.uint8]],
    predicted: Sequence[npt.NDArray[np.uint8]],
    titles: Sequence[str],
    layout: str = "fixed",
) -> Figure:
    """Real next frames (top) over the frames SFAM predicted under the recorded command
    (bottom), paper Fig. 7."""
    count = len(real)
    figure = Figure(figsize=(2.1 * count, 3.6))
    axes = _grid(figure, 2, count, layout, (0.05, 0.05, 0.05, 0.22), (0.1, 0.27))
    for column in range(count):
        for row, (images, label) in enumerate(((real, "real"), (predicted, "predicted"))):
            axis = axes[row][column]
            axis.imshow(images[column])
            axis.set_axis_off()
            axis.set_title(f"{label} {titles[column]}", fontsize=7)
    return figure
