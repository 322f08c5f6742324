"""SFAM quality on simulated drives the model never saw, and the paper's Figs. 7-9.

    python bench/sfam_quality.py --model anomon_forensics/shipped/sfam.pt [--out bench/results]

Scores, through the same path ``analyze`` uses (a CFAM model is not needed), drives of the
evaluation set of ``bench/evaluation.py`` (simulated here when missing): two unseen 120 s
nominal drives (seeds 500-501) and the three drives each of ``actuator-stuck``,
``actuator-bias`` and ``low-friction`` (40 s, seeds 600-602). Prints:

- nominal: the mean DSSIM of the prediction under the recorded command against the real next
  frame, next to copying the last frame; the median |best candidate - recorded| as a share of
  the steering range; the mean spread of DSSIM across candidates; the share of frames over the
  calibrated threshold (target: under 2 %);
- system faults: the share of frames inside the fault windows over the threshold (target: most),
  and whether the model's trigger fired inside the window or 0.5 s after it.

Writes ``sfam_fig7_prediction.png`` and ``sfam_fig8_9_curves.png``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from anomon_forensics.analysis import AnalyzeOptions
from anomon_forensics.detection.calibrate import stored_rule
from anomon_forensics.drive import open_drive
from anomon_forensics.pipeline import analyze_drive
from anomon_forensics.report.plots import curve_strip, prediction_pairs
from anomon_forensics.scoring.dssim import SfamMonitor
from anomon_forensics.scoring.images import images_to_tensor
from anomon_forensics.scoring.ssim import dssim
from anomon_forensics.simulate import SimConfig, simulate

DATA = Path(__file__).parent / "_data" / "evaluation"


def drive(name: str, scenario: str, seed: int, seconds: float) -> Path:
    path = DATA / f"{name}.mcap"
    if not path.exists():
        simulate(path, SimConfig(scenario=scenario, seed=seed, seconds=seconds))
    return path


def truth_of(path: Path) -> dict[str, np.ndarray]:
    frames = json.loads(path.with_name(path.name + ".truth.json").read_text())["frames"]
    return {k: np.asarray(v) for k, v in frames.items()}


def prediction_quality(monitor: SfamMonitor, path: Path, stride: int) -> tuple[float, float]:
    """Mean DSSIM of the prediction under the recorded command, and of copying the last frame."""
    with open_drive(path) as opened:
        images = np.concatenate([b.images for b in opened.batches(monitor.image_size, 256)])
        steering = opened.plan.steering
    ends = np.arange(3 * stride, images.shape[0] - stride, 7)
    offsets = np.arange(-3, 2) * stride
    window = ends[:, None] + offsets[None, :]
    predicted = monitor.predict(images[window[:, :4]], steering[window])
    real = images_to_tensor(images[window[:, -1]])
    ours = dssim(images_to_tensor(predicted), real).mean().item()
    copy = dssim(images_to_tensor(images[window[:, 3]]), real).mean().item()
    return ours, copy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    DATA.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    monitor = SfamMonitor.load(args.model)
    rule = stored_rule(monitor.record)
    assert rule is not None
    threshold = rule.reference
    span = monitor.scale.span
    print(
        f"model {args.model}: {monitor.image_size[0]}x{monitor.image_size[1]}, frame interval "
        f"{monitor.frame_interval_ns / 1e6:.0f} ms, threshold {threshold:.4f} "
        f"({threshold / span:.3f} of the range), trigger: {rule.describe()}"
    )
    options = AnalyzeOptions()
    nominal = [drive(f"nominal{s}", "nominal", s, 120) for s in (500, 501)]
    results = [analyze_drive(p, None, monitor, options).monitors["sfam"] for p in nominal]
    deviation = np.concatenate([r.deviation[r.scored] for r in results])
    spread = np.concatenate([np.ptp(r.curves[r.scored], axis=1) for r in results])
    log_stride = max(1, round(monitor.frame_interval_ns / 50_000_000))  # the drives are 20 Hz
    quality = [prediction_quality(monitor, p, log_stride) for p in nominal]
    ours, copy = np.mean([q[0] for q in quality]), np.mean([q[1] for q in quality])
    print(
        f"nominal: prediction DSSIM {ours:.4f} vs copy-last-frame {copy:.4f}; "
        f"median deviation {np.median(deviation) / span:.3f} of the range; "
        f"mean DSSIM spread across candidates {spread.mean():.5f}; "
        f"{np.mean(deviation > threshold):.2%} of frames over the threshold; "
        f"{sum(int(r.trigger.any()) for r in results)} of {len(results)} drives triggered"
    )
    examples = {}
    for scenario in ("actuator-stuck", "actuator-bias", "low-friction"):
        paths = [drive(f"{scenario}{s}", scenario, s, 40) for s in range(600, 603)]
        inside, caught = [], 0
        for path in paths:
            analysis = analyze_drive(path, None, monitor, options)
            result = analysis.monitors["sfam"]
            truth = truth_of(path)
            faulty_stamps = truth["stamp_ns"][truth["in_fault"].astype(bool)]
            fault = np.isin(analysis.plan.stamp_ns, faulty_stamps)
            window = np.flatnonzero(fault)
            inside.append(result.deviation[fault & result.scored])
            fired = result.trigger
            after = round(0.5e9 / monitor.frame_interval_ns)
            caught += int(fired[window[0] : window[-1] + after + 1].any())
            examples.setdefault(scenario, (path, analysis, window))
        values = np.concatenate(inside)
        print(
            f"{scenario}: {np.mean(values > threshold):.1%} of {values.size} window frames "
            f"over the threshold; median deviation {np.median(values) / span:.3f} of the range; "
            f"trigger fired in {caught} of {len(paths)} windows"
        )

    path, analysis, window = examples["actuator-stuck"]
    result = analysis.monitors["sfam"]
    with open_drive(path, frame_interval_ns=analysis.resampled_to_ns) as opened:
        images = np.concatenate([b.images for b in opened.batches(monitor.image_size, 256)])
        steering = opened.plan.steering
    t_s = analysis.t_s
    nominal_picks = [int(i) for i in np.linspace(30, window[0] - 10, 3)]
    fault_picks = [int(i) for i in np.linspace(window[0] + 2, window[-1], 3)]
    picks = nominal_picks + fault_picks
    titles = [f"nominal t={t_s[i]:.1f}s" for i in nominal_picks] + [
        f"stuck t={t_s[i]:.1f}s" for i in fault_picks
    ]
    figure = curve_strip(
        [images[i] for i in picks],
        result.curves[picks],
        monitor.grid,
        [float(steering[i]) for i in picks],
        titles,
        ylabel="DSSIM",
    )
    figure.savefig(args.out / "sfam_fig8_9_curves.png", dpi=110)
    offsets = np.arange(-4, 1)
    history = np.stack([images[i + offsets[:-1]] for i in picks])
    actions = np.stack([steering[i + offsets] for i in picks])
    predicted = monitor.predict(history, actions)
    figure = prediction_pairs([images[i] for i in picks], list(predicted), titles)
    figure.savefig(args.out / "sfam_fig7_prediction.png", dpi=110)
    print(f"figures in {args.out}")


if __name__ == "__main__":
    main()
