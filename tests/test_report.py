"""The report writer is a sink: given an analysis with its evidence, it writes the folder
without reading the log again."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from make_golden import GOLDEN

from anomon_forensics.analysis import Analysis, AnalyzeOptions
from anomon_forensics.pipeline import analyze_drive
from anomon_forensics.report.render import write_report
from anomon_forensics.scoring.dssim import SfamMonitor
from anomon_forensics.scoring.energy import CfamMonitor

SOURCE = {"format": "MCAP", "size_bytes": 123, "sha256": "ab" * 32}
MODELS = {
    "cfam": {"path": "models/cfam.pt", "sha256": "cd" * 32},
    "sfam": {"path": "models/sfam.pt", "sha256": "ef" * 32},
}


@pytest.fixture(scope="module")
def analysis(tmp_path_factory: pytest.TempPathFactory) -> Analysis:
    """The golden drive analysed with its evidence, then the log moved out of reach."""
    folder = tmp_path_factory.mktemp("report")
    log = folder / "drive.mcap"
    shutil.copy(GOLDEN / "drive.mcap", log)
    cfam = CfamMonitor.load(GOLDEN / "cfam.pt")
    sfam = SfamMonitor.load(GOLDEN / "sfam.pt")
    result = analyze_drive(log, cfam, sfam, AnalyzeOptions(), evidence=True)
    log.unlink()
    return result


def test_the_report_is_written_from_the_analysis_alone(analysis: Analysis, tmp_path: Path) -> None:
    out = tmp_path / "out"
    summary = write_report(analysis, out, SOURCE, MODELS, "anomon-forensics analyze x")
    assert sorted(p.name for p in out.iterdir()) == [
        "anomon-forensics.json",
        "curves.npz",
        "figures",
        "frames.csv",
        "index.html",
        "results.mcap",
        "summary.json",
    ]
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk == summary
    assert summary["input"]["sha256"] == SOURCE["sha256"]
    assert summary["input"]["format"] == "MCAP"
    assert summary["models"]["sfam"]["path"] == "models/sfam.pt"
    assert summary["verdict"] == ("incident" if analysis.incidents else "pass")
    assert len(summary["incidents"]) == len(analysis.incidents) > 0
    frames = pd.read_csv(out / "frames.csv")
    assert len(frames) == len(analysis.plan)
    np.testing.assert_allclose(
        frames["cfam_deviation"], analysis.monitors["cfam"].deviation, rtol=1e-5, atol=1e-6
    )
    curves = np.load(out / "curves.npz")
    np.testing.assert_array_equal(curves["sfam_dssim"], analysis.monitors["sfam"].curves)
    figures = {p.name for p in (out / "figures").iterdir()}
    assert "timeline.png" in figures
    for incident in analysis.incidents:
        evidence = analysis.evidence[incident.id]
        assert evidence.positions
        assert all(incident.start_index <= p <= incident.end_index for p in evidence.positions)
        for kind in ("frames", "cfam", "sfam"):
            assert f"incident_{incident.id}_{kind}.png" in figures
        assert f"incident_{incident.id}_clip.gif" in figures
        from PIL import Image

        with Image.open(out / "figures" / f"incident_{incident.id}_clip.gif") as clip:
            assert clip.n_frames == len(evidence.clip) > len(evidence.positions)
            # The clip's frames are the evidence's, in at most 64 colours and close to them
            # (its first frame is outside the incident: no red frame drawn on it).
            first = np.asarray(clip.convert("RGB"), dtype=np.float64)
            assert len(np.unique(first.reshape(-1, 3), axis=0)) <= 64
            assert first.shape == evidence.clip[0].shape
            assert np.abs(first[20:] - evidence.clip[0][20:]).mean() < 6.0
        assert evidence.clip_positions[0] < incident.start_index  # a second before it
        if evidence.predicted_at:
            assert f"incident_{incident.id}_prediction.png" in figures
            assert evidence.predicted[0].shape == evidence.real[0].shape
    html = (out / "index.html").read_text()
    assert "figures/timeline.png" in html
    assert f"sha256 {SOURCE['sha256']}" in html
    assert "models/cfam.pt" in html


def test_without_evidence_the_report_has_no_incident_figures(tmp_path: Path) -> None:
    cfam = CfamMonitor.load(GOLDEN / "cfam.pt")
    analysis = analyze_drive(GOLDEN / "drive.mcap", cfam, None, AnalyzeOptions())
    assert analysis.incidents
    assert not analysis.evidence
    out = tmp_path / "out"
    summary = write_report(analysis, out, SOURCE, {"cfam": MODELS["cfam"]}, "x")
    assert [p.name for p in (out / "figures").iterdir()] == ["timeline.png"]
    assert summary["verdict"] == "incident"
    assert "incident_1_frames.png" not in (out / "index.html").read_text()


def test_a_long_logs_timeline_is_wider_to_keep_its_detail() -> None:
    from anomon_forensics.report.plots import timeline_width_in

    assert timeline_width_in(14.0) == 11.0
    assert timeline_width_in(600.0) == 20.0  # 30 s per inch
    assert timeline_width_in(3600.0) == 80.0  # capped


@pytest.mark.parametrize("layout", ["fixed", "constrained"])
def test_incident_figures_leave_room_for_every_label(layout: str) -> None:
    """Each axes with its titles, ticks, labels and legend lies inside the figure, clear of the
    others."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from anomon_forensics.report import plots

    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (96, 128, 3), dtype=np.uint8) for _ in range(6)]
    grid = np.linspace(-0.35, 0.35, 15)
    curves = np.stack([(grid - 0.05 * i) ** 2 for i in range(6)])
    titles = [f"t={10 + i:.2f} s" for i in range(6)]
    figures = [
        plots.frame_strip(frames, titles, layout=layout),
        plots.frame_strip(frames, titles, rows=2, layout=layout),
        plots.curve_strip(frames, curves, grid, [0.0] * 6, titles, "DSSIM", layout=layout),
        plots.prediction_pairs(frames, frames, titles, layout=layout),
    ]
    t_s = np.arange(600) / 20.0
    score = rng.gamma(2.0, 0.02, t_s.size)
    rows = [(name, score, 0.1, score > 0.12) for name in ("CFAM", "SFAM", "SENSOR")]
    known = [(9.0, 12.0, "late-right")]
    figures.append(plots.timeline(t_s, t_s / 100, rows, [(10.0, 11.0)], [True] * 3, known, layout))
    for figure in figures:
        canvas = FigureCanvasAgg(figure)
        canvas.draw()
        renderer = canvas.get_renderer()
        whole = figure.bbox
        boxes = [axis.get_tightbbox(renderer) for axis in figure.axes]
        for box in boxes:
            assert whole.x0 - 1 <= box.x0
            assert box.x1 <= whole.x1 + 1
            assert whole.y0 - 1 <= box.y0
            assert box.y1 <= whole.y1 + 1
        for i, first in enumerate(boxes):
            for second in boxes[i + 1 :]:
                overlap_x = min(first.x1, second.x1) - max(first.x0, second.x0)
                overlap_y = min(first.y1, second.y1) - max(first.y0, second.y0)
                assert overlap_x <= 1 or overlap_y <= 1


def test_an_unknown_layout_is_refused() -> None:
    from anomon_forensics.report import plots

    with pytest.raises(ValueError, match="layout must be one of"):
        plots.frame_strip([np.zeros((4, 4, 3), dtype=np.uint8)], ["t"], layout="tight")
