from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from anomon_forensics import align

stamps = st.lists(st.integers(0, 10**10), min_size=0, max_size=60).map(
    lambda xs: np.asarray(sorted(xs), dtype=np.int64)
)


def test_hold_takes_latest_command_at_or_before_frame() -> None:
    commands = np.array([0, 100, 200], dtype=np.int64)
    frames = np.array([-5, 0, 50, 100, 199, 250, 1000], dtype=np.int64)
    index = align.hold_indices(frames, commands, max_age_ns=300)
    assert index.tolist() == [-1, 0, 0, 1, 1, 2, -1]


def test_hold_values_marks_stale_commands_missing() -> None:
    values = align.hold_values(
        np.array([10, 500], dtype=np.int64),
        np.array([0, 20], dtype=np.int64),
        np.array([1.0, 2.0]),
        max_age_ns=100,
    )
    assert values[0] == 1.0
    assert np.isnan(values[1])


def test_default_max_age_is_three_command_periods() -> None:
    assert align.default_max_age(np.arange(0, 200, 20, dtype=np.int64)) == 60


def test_interpolation_is_linear_between_commands() -> None:
    values = align.interpolate_values(
        np.array([0, 25, 100, 150], dtype=np.int64),
        np.array([0, 100], dtype=np.int64),
        np.array([0.0, 1.0]),
        max_age_ns=100,
    )
    assert values[:3].tolist() == [0.0, 0.25, 1.0]
    assert values[3] == 1.0  # after the last command: held


def test_next_commands_pairs_frame_t_with_command_at_t_plus_1() -> None:
    out = align.next_commands(np.array([1.0, 2.0, 3.0]))
    assert out[:2].tolist() == [2.0, 3.0]
    assert np.isnan(out[2])


def test_resample_halves_a_20hz_stream_to_10hz() -> None:
    frames = np.arange(0, 2_000_000_000, 50_000_000, dtype=np.int64)
    jitter = np.tile(np.array([0, 3_000_000, -2_000_000, 1_000_000]), 10)
    picked = align.resample_indices(frames + jitter, 100_000_000)
    assert picked.tolist() == list(range(0, 40, 2))


def test_gaps_duplicates_and_backwards_stamps_are_counted() -> None:
    frames = np.array([0, 50, 100, 100, 90, 150, 400, 450], dtype=np.int64)
    assert align.count_stamp_faults(frames) == (1, 1)
    kept = frames[align.monotonic_mask(frames)]
    assert kept.tolist() == [0, 50, 100, 150, 400, 450]
    gaps = align.find_gaps(kept)
    assert [(g.start_ns, g.end_ns) for g in gaps] == [(150, 400)]
    assert align.gap_flags(kept, gaps).tolist() == [False] * 4 + [True, False]


@settings(max_examples=200, deadline=None)
@given(frames=stamps, commands=stamps, max_age=st.integers(0, 10**10))
def test_hold_never_uses_a_command_from_the_future(
    frames: np.ndarray, commands: np.ndarray, max_age: int
) -> None:
    index = align.hold_indices(frames, commands, max_age)
    matched = index >= 0
    assert np.all(commands[index[matched]] <= frames[matched])
    assert np.all(frames[matched] - commands[index[matched]] <= max_age)


@settings(max_examples=200, deadline=None)
@given(frames=stamps, commands=stamps, max_age=st.integers(0, 10**10))
def test_every_frame_is_matched_or_counted_unmatched(
    frames: np.ndarray, commands: np.ndarray, max_age: int
) -> None:
    values = align.hold_values(frames, commands, np.ones(commands.size), max_age)
    assert values.shape == frames.shape
    matched = int(np.sum(values == 1.0))
    unmatched = int(np.sum(np.isnan(values)))
    assert matched + unmatched == frames.size
    # an unmatched frame really has no fresh command at or before it
    for t in frames[np.isnan(values)]:
        earlier = commands[commands <= t]
        assert earlier.size == 0 or t - earlier.max() > max_age


@settings(max_examples=200, deadline=None)
@given(frames=stamps, interval=st.integers(1, 10**9))
def test_resampling_never_invents_frames(frames: np.ndarray, interval: int) -> None:
    picked = align.resample_indices(frames, interval)
    assert picked.size <= frames.size
    assert np.all(np.diff(picked) > 0)
    if frames.size:
        assert picked[0] == 0
        assert picked.max() < frames.size


@settings(max_examples=100, deadline=None)
@given(frames=stamps)
def test_monotonic_mask_keeps_strictly_increasing_stamps(frames: np.ndarray) -> None:
    shuffled = np.random.default_rng(0).permutation(frames)
    kept = shuffled[align.monotonic_mask(shuffled)]
    assert np.all(np.diff(kept) > 0)
