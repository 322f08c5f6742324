"""SFAM's curves pooled about the recorded command (``bench/sfam_pooling.py``, whose figures
``bench/results.md`` reports)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from anomon_forensics.scoring.energy import curve_minimum, score_curves

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from sfam_pooling import offset_grid, pooled_deviation, pooled_offsets

GRID = np.linspace(-0.5, 0.5, 21)


def parabolas(best: np.ndarray, width: float = 0.3) -> np.ndarray:
    """``(F, N)`` curves lowest at ``best (F,)``, on GRID."""
    return ((GRID[None, :] - best[:, None]) / width) ** 2 + 0.1


def naive_pooled_offsets(curves, grid, recorded, window):
    """One frame at a time, one offset at a time, with np.interp."""
    offsets = offset_grid(grid)
    out = np.full(len(recorded), np.nan)
    shifted = np.full((len(recorded), offsets.size), np.nan)
    for f in range(len(recorded)):
        if not np.isfinite(curves[f]).all() or not np.isfinite(recorded[f]):
            continue
        for j, offset in enumerate(offsets):
            command = recorded[f] + offset
            if grid[0] - 1e-12 <= command <= grid[-1] + 1e-12:
                shifted[f, j] = np.interp(command, grid, curves[f])
        shifted[f] -= np.nanmin(shifted[f])
    for f in range(len(recorded)):
        if np.isnan(shifted[f]).all():
            continue
        rows = shifted[max(0, f - window + 1) : f + 1]
        scored = np.isfinite(rows).any(axis=1).sum()
        counts = np.isfinite(rows).sum(axis=0)
        mean = np.where(
            counts >= 0.5 * scored, np.nansum(rows, axis=0) / np.maximum(counts, 1), np.inf
        )
        out[f] = curve_minimum(mean[None, :], offsets)[0]
    return out


def test_one_frame_windows_equal_each_curves_own_minimum_at_grid_commands():
    rng = np.random.default_rng(0)
    recorded = GRID[rng.integers(3, 18, size=50)]
    curves = parabolas(recorded + rng.normal(0, 0.08, size=50))
    expected = score_curves(curves, GRID, recorded).deviation
    np.testing.assert_allclose(pooled_deviation(curves, GRID, recorded, 1), expected, atol=1e-12)


def test_the_fast_path_equals_the_naive_one():
    rng = np.random.default_rng(1)
    frames = 60
    recorded = rng.uniform(-0.6, 0.6, size=frames)  # some commands past the grid
    curves = parabolas(np.clip(recorded + rng.normal(0, 0.1, frames), -0.5, 0.5))
    curves += rng.normal(0, 0.05, curves.shape)
    curves[[0, 1, 30]] = np.nan  # frames not scored
    recorded[12] = np.nan
    for window in (1, 4, 15):
        fast = pooled_offsets(curves, GRID, recorded, window)
        naive = naive_pooled_offsets(curves, GRID, recorded, window)
        np.testing.assert_allclose(fast, naive, atol=1e-9, equal_nan=True)
        assert np.isnan(fast[[0, 1, 12, 30]]).all()


def test_pooling_keeps_a_constant_offset_and_averages_the_scatter_away():
    rng = np.random.default_rng(2)
    frames, bias = 400, 0.1
    recorded = 0.2 * np.sin(np.linspace(0, 6, frames))
    scatter = rng.normal(0, 0.12, frames)
    nominal = parabolas(recorded + scatter)
    faulty = parabolas(recorded + bias + scatter)
    alone = pooled_deviation(nominal, GRID, recorded, 1)[20:]
    pooled = pooled_deviation(nominal, GRID, recorded, 15)[20:]
    assert np.median(pooled) < 0.4 * np.median(alone)
    offsets = pooled_offsets(faulty, GRID, recorded, 15)[20:]
    assert np.median(offsets) == pytest.approx(bias, abs=0.02)
    # The fault stands out of nominal driving more clearly once pooled.
    separation_alone = np.median(pooled_deviation(faulty, GRID, recorded, 1)[20:]) / np.median(
        alone
    )
    assert np.median(np.abs(offsets)) / np.median(pooled) > 2 * separation_alone


def test_a_window_of_no_frame_is_refused():
    with pytest.raises(ValueError, match="at least one frame"):
        pooled_offsets(parabolas(np.zeros(3)), GRID, np.zeros(3), 0)
