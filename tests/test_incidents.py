"""Incident finding on hand-made channels: runs, onsets, merging across channels, peaks."""

from __future__ import annotations

import numpy as np
import pytest

from anomon_forensics.detection.channels import DeviationChannel, SensorChannel, SensorPart
from anomon_forensics.detection.incidents import find_incidents
from anomon_forensics.detection.triggers import TriggerRule, alarm_runs

FRAMES = 40
STAMPS = 1_000_000_000 + np.arange(FRAMES, dtype=np.int64) * 50_000_000  # 20 Hz
EVERY_FRAME = TriggerRule("k-of-n", 0.5, k=1, n=1)


def channel(name: str, deviation: np.ndarray, rule: TriggerRule = EVERY_FRAME) -> DeviationChannel:
    grid = np.linspace(-1, 1, 3)
    curves = np.zeros((deviation.size, 3), dtype=np.float32)
    best = np.zeros(deviation.size)
    return DeviationChannel(
        name=name,
        grid=grid,
        curves=curves,
        best=best,
        deviation=deviation,
        detail=np.full(deviation.size, np.nan),
        camera_detail=np.full(deviation.size, np.nan),
        model={},
        rule=rule,
    )


def spikes(*runs: tuple[int, int], value: float = 1.0) -> np.ndarray:
    deviation = np.zeros(FRAMES)
    for start, stop in runs:
        deviation[start:stop] = value
    return deviation


def test_each_run_of_fired_frames_is_an_incident() -> None:
    cfam = channel("cfam", spikes((5, 8), (20, 22)))
    found = find_incidents({"cfam": cfam}, STAMPS)
    assert [(i.start_index, i.end_index) for i in found] == [(5, 7), (20, 21)]
    assert [i.id for i in found] == [1, 2]
    first = found[0]
    assert first.monitors == ["cfam"]
    assert first.start_ns == int(STAMPS[5])
    assert first.start_s == pytest.approx(0.25)
    assert first.end_s == pytest.approx(0.35)
    assert first.frames == 3
    assert first.as_dict()["duration_s"] == pytest.approx(0.1)


def test_overlapping_and_touching_runs_merge_with_every_channel_named() -> None:
    cfam = channel("cfam", spikes((5, 10), value=2.0))
    sfam = channel("sfam", spikes((10, 14), value=3.0))  # starts right after cfam's run ends
    other = channel("other", spikes((30, 31)))
    found = find_incidents({"cfam": cfam, "sfam": sfam, "other": other}, STAMPS)
    assert [(i.start_index, i.end_index, i.monitors) for i in found] == [
        (5, 13, ["cfam", "sfam"]),
        (30, 30, ["other"]),
    ]
    assert found[0].peak_by_monitor == {"cfam": 2.0, "sfam": 3.0}
    assert found[0].peak_deviation == 3.0


def test_a_cusum_incident_starts_where_its_evidence_began() -> None:
    # A small excess from frame 10 on: CUSUM alarms a few frames later, but the incident
    # starts at frame 10, where the excursion that led to the alarm began.
    deviation = np.full(FRAMES, 0.1)
    deviation[10:] = 1.0
    rule = TriggerRule("cusum", 0.5, level=3.0)
    found = find_incidents({"cfam": channel("cfam", deviation, rule)}, STAMPS)
    fired = rule.fires(deviation)
    assert int(np.argmax(fired)) > 10
    assert [(i.start_index, i.end_index) for i in found] == [(10, FRAMES - 1)]


def test_the_sensor_channel_takes_part_like_any_other() -> None:
    score = spikes((3, 6), value=4.0)
    sensor = SensorChannel([SensorPart("cfam", score, TriggerRule("k-of-n", 2.0))])
    found = find_incidents({"sensor": sensor}, STAMPS)
    assert [(i.start_index, i.end_index, i.monitors) for i in found] == [(3, 5, ["sensor"])]
    # Its deviation is the score over the part's reference.
    assert found[0].peak_deviation == 2.0


def test_no_fired_frame_no_incident() -> None:
    assert find_incidents({"cfam": channel("cfam", np.zeros(FRAMES))}, STAMPS) == []
    assert find_incidents({}, STAMPS) == []


def test_a_cusum_alarm_that_flickers_within_one_build_up_is_one_alarm() -> None:
    rule = TriggerRule("cusum", 1.0, level=2.0)
    score = np.zeros(FRAMES)
    # Statistic: 1 2 3 4 3 2 4 3 2 from frame 5 (fired from 6), 1.2 at 14 (dropped), 2.7 at
    # 15 (fired again), resting at 0 from 18; a second build-up fires at 26-29.
    score[5:9] = 2.0
    score[11] = 3.0
    score[14] = 0.2
    score[15] = 2.5
    score[25:28] = 2.5
    fired = rule.fires(score)
    assert int(np.count_nonzero(np.diff(fired.astype(int)) == 1)) == 3  # three rising edges
    runs = alarm_runs(fired, lambda alarm: rule.onset(score, alarm))
    assert runs == [(5, int(np.flatnonzero(fired[:20])[-1])), (25, int(np.flatnonzero(fired)[-1]))]
    incidents = find_incidents({"cfam": channel("cfam", score, rule)}, STAMPS)
    assert [(i.start_index, i.end_index) for i in incidents] == runs
