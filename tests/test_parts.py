"""A long log scored in time slices and joined: the same scores, channels and incidents as one
pass, bit for bit, damaged frames included."""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_damage import rewrite

from anomon_forensics.analysis import Analysis, AnalyzeOptions
from anomon_forensics.monitors import load_monitor
from anomon_forensics.pipeline import analyze_drive, score_part
from anomon_forensics.scoring.parts import ScoredPart, Span, slice_spans

CAMERA = "/camera/image/compressed"


def test_slices_are_whole_batches_that_cover_the_log_once() -> None:
    spans = slice_spans(1000, 50_000_000, 4.0, 64)  # 80 frames a slice: two batches
    assert spans[0] == (0, 128)
    assert spans[-1] == (896, 1000)
    assert all(a[1] == b[0] for a, b in itertools.pairwise(spans))
    assert all(start % 64 == 0 for start, _ in spans)
    assert slice_spans(10, 50_000_000, 0.001, 64) == [(0, 10)]  # never under one batch
    with pytest.raises(ValueError, match="longer than 0 s"):
        slice_spans(10, 50_000_000, 0.0, 64)


def test_a_frame_decodes_the_same_whichever_frame_a_pass_starts_at(
    tiny_monitors: dict[str, Path],
) -> None:
    from anomon_forensics.drive import open_drive

    with open_drive(tiny_monitors["faulty"]) as drive:
        whole = np.concatenate([b.images for b in drive.batches((40, 30), 64)])
        later = np.concatenate([b.images for b in drive.batches((40, 30), 64, span=(70, 90))])
    assert np.array_equal(whole[70:90], later)  # frame 70 is the second pass's first


def _monitors(tiny_monitors: dict[str, Path]) -> tuple[Any, Any]:
    return (
        load_monitor(tiny_monitors["cfam"], "cfam"),
        load_monitor(tiny_monitors["sfam"], "sfam"),
    )


def _in_slices(log: Path, cfam: Any, sfam: Any, seconds: float) -> tuple[Analysis, list]:
    """The log analysed in slices, scored here in reverse order (a join must not depend on
    the order parts come back in)."""
    options = AnalyzeOptions(slice_s=seconds)
    asked: list[Span] = []

    def runner(spans: list[Span]) -> list[ScoredPart]:
        asked.extend(spans)
        return [score_part(log, cfam, sfam, options, span) for span in reversed(spans)]

    analysis = analyze_drive(log, cfam, sfam, options, parts=runner)
    return analysis, asked


def _assert_same(whole: Analysis, sliced: Analysis) -> None:
    assert whole.monitors.keys() == sliced.monitors.keys()
    for name, channel in whole.monitors.items():
        other = sliced.monitors[name]
        for part in ("curves", "best", "deviation", "detail"):
            assert np.array_equal(getattr(channel, part), getattr(other, part), equal_nan=True), (
                name,
                part,
            )
        assert np.array_equal(channel.trigger, other.trigger)
    assert whole.sensor is not None
    assert sliced.sensor is not None
    assert np.array_equal(whole.sensor.deviation, sliced.sensor.deviation, equal_nan=True)
    assert [(i.start_ns, i.end_ns, i.monitors) for i in whole.incidents] == [
        (i.start_ns, i.end_ns, i.monitors) for i in sliced.incidents
    ]
    assert whole.warnings == sliced.warnings
    assert whole.plan.quality == sliced.plan.quality
    assert whole.examination() == sliced.examination()


def test_a_log_scored_in_slices_equals_one_pass(tiny_monitors: dict[str, Path]) -> None:
    cfam, sfam = _monitors(tiny_monitors)
    log = tiny_monitors["faulty"]
    whole = analyze_drive(log, cfam, sfam, AnalyzeOptions())
    assert whole.incidents, "the late turn should give the join something to agree on"
    sliced, spans = _in_slices(log, cfam, sfam, 2.0)
    assert len(spans) == 5  # 280 frames at 20 Hz, slices of two seconds: 64 frames
    _assert_same(whole, sliced)
    # SFAM scores the first frames of each slice from the frames before it, as one pass does.
    sfam_scored = np.isfinite(sliced.monitors["sfam"].deviation)
    assert sfam_scored[[64, 128, 192]].all()


def test_slices_of_a_damaged_log_skip_and_count_each_bad_frame_once(
    tiny_monitors: dict[str, Path], tmp_path: Path
) -> None:
    broken = {3, 63, 64, 130}  # two of them on either side of a slice's start

    def damage(topic: str, index: int, data: bytes) -> bytes:
        return data[: len(data) // 3] if topic == CAMERA and index in broken else data

    log = rewrite(tiny_monitors["faulty"], tmp_path / "damaged.mcap", damage)
    cfam, sfam = _monitors(tiny_monitors)
    whole = analyze_drive(log, cfam, sfam, AnalyzeOptions(), evidence=True)
    assert whole.plan.quality.undecodable_frames == len(broken)
    sliced, _ = _in_slices(log, cfam, sfam, 2.0)
    _assert_same(whole, sliced)
    assert not np.isfinite(sliced.monitors["cfam"].deviation[sorted(broken)]).any()


def test_without_a_slice_length_a_runner_is_not_asked(tiny_monitors: dict[str, Path]) -> None:
    cfam, sfam = _monitors(tiny_monitors)

    def runner(spans: list[Span]) -> list[ScoredPart]:
        raise AssertionError("asked to score slices")

    analyze_drive(tiny_monitors["weird"], cfam, None, AnalyzeOptions(), parts=runner)
    # a log within one slice is scored here, in one pass
    analyze_drive(
        tiny_monitors["weird"],
        cfam,
        sfam,
        AnalyzeOptions(slice_s=600.0),
        parts=runner,
    )
