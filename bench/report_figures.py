"""The report's figures laid out with fixed margins (the report's) against matplotlib's
constrained layout.

    python bench/report_figures.py [--rounds 5]

Renders the figures the report writes for one incident (``report/render.py``): the frame
strip, CFAM's and SFAM's curve strips and the real-vs-predicted pairs, each with
:data:`anomon_forensics.evidence.STRIP_FRAMES` frames at the report's display size, to PNG in
memory at the report's 100 dpi. Both layouts alternate in rounds in the same process; prints
milliseconds per incident of each (the median over rounds) and their ratio; then the same for
the timeline every report holds, of a 120 s drive at 20 Hz with both monitors and the sensor
channel.
"""

from __future__ import annotations

import argparse
import io
import time

import numpy as np

from anomon_forensics.evidence import DISPLAY_SIZE, STRIP_FRAMES
from anomon_forensics.report import plots


def render_incident(layout: str, rng: np.random.Generator) -> None:
    """Every figure of one incident, saved as the report saves them."""
    width, height = DISPLAY_SIZE
    frames = [rng.integers(0, 256, (height, width, 3), dtype=np.uint8) for _ in range(STRIP_FRAMES)]
    grid = np.linspace(-0.35, 0.35, 15)
    curves = np.stack(
        [(grid - 0.04 * i) ** 2 + rng.random(grid.size) * 0.01 for i in range(STRIP_FRAMES)]
    )
    titles = [f"t={12 + 0.4 * i:.2f} s" for i in range(STRIP_FRAMES)]
    recorded = [0.02 * i for i in range(STRIP_FRAMES)]
    figures = [
        plots.frame_strip(frames, titles, layout=layout),
        plots.curve_strip(frames, curves, grid, recorded, titles, "energy", layout=layout),
        plots.curve_strip(frames, curves, grid, recorded, titles, "DSSIM", layout=layout),
        plots.prediction_pairs(frames, frames[::-1], titles, layout=layout),
    ]
    for figure in figures:
        figure.savefig(io.BytesIO(), dpi=100)


def render_timeline(layout: str, rng: np.random.Generator) -> None:
    """The timeline of a 120 s drive at 20 Hz, saved as the report saves it."""
    t_s = np.arange(2400) / 20.0
    steering = 0.2 * np.sin(t_s / 7)
    rows = []
    for name in ("CFAM", "SFAM", "SENSOR"):
        score = rng.gamma(2.0, 0.02, t_s.size)
        rows.append((name, score, 0.1, score > 0.12))
    figure = plots.timeline(
        t_s, steering, rows, [(40.0, 44.0)], [True] * 3, [(39.0, 45.0, "late-right")], layout
    )
    figure.savefig(io.BytesIO(), dpi=100)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    for what, render in (
        (f"incident ({STRIP_FRAMES} frames a figure)", render_incident),
        ("timeline (120 s, 3 channels)", render_timeline),
    ):
        render("fixed", rng)  # fonts and caches warmed before timing
        seconds: dict[str, list[float]] = {layout: [] for layout in plots.LAYOUTS}
        for _ in range(args.rounds):
            for layout in plots.LAYOUTS:
                started = time.perf_counter()
                render(layout, rng)
                seconds[layout].append(time.perf_counter() - started)
        medians = {layout: float(np.median(times)) for layout, times in seconds.items()}
        for layout, median in medians.items():
            print(f"{layout:12} {1000 * median:7.0f} ms per {what}")
        ratio = medians["constrained"] / medians["fixed"]
        print(f"fixed margins are {ratio:.2f}x faster than constrained layout", flush=True)


if __name__ == "__main__":
    main()
