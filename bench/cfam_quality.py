"""CFAM detection quality on simulated drives the model never saw, and the paper's Figs. 5-6.

    python bench/cfam_quality.py [--epochs 8] [--model M] [--out bench/results]

Simulates (once, into bench/_data/cfam/) the shipped monitors' four 120 s nominal training
drives (seeds 100-103, gusts of 4.5 m/s instead of the default 2.5, for recoveries from further
off the lane),
trains CFAM on them with the paper preset (or takes ``--model``), then scores unseen drives:
two 120 s nominal drives (seeds 200-201) and six drives each of ``late-right`` and
``early-left`` (40 s, seeds 300-305). Prints, against the model's calibrated threshold:

- nominal: median |argmin - recorded| as a share of the steering range, and the share of
  frames over the threshold (target: under 10 % and under 2 %);
- faults: the share of the frames inside the fault windows over the threshold (target: at
  least 80 %), and whether the model's trigger fired inside the window or 0.5 s after it.

Writes ``cfam_fig5_nominal.png`` (a left bend, a straight, a right bend) and
``cfam_fig6_faults.png`` (frames across each fault window) with their energy curves.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from anomon_forensics import open_drive
from anomon_forensics.detection.calibrate import stored_rule
from anomon_forensics.report.plots import curve_strip
from anomon_forensics.scoring.energy import CfamMonitor
from anomon_forensics.shipped import TRAINING_GUST_M_S, TRAINING_SECONDS, TRAINING_SEEDS
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.train.cfam import CfamTrainOptions, train_cfam

DATA = Path(__file__).parent / "_data" / "cfam"


def drive(name: str, scenario: str, seed: int, seconds: float, gust: float | None = None) -> Path:
    path = DATA / f"{name}.mcap"
    if not path.exists():
        extra = {} if gust is None else {"gust": gust}
        simulate(path, SimConfig(scenario=scenario, seed=seed, seconds=seconds, **extra))
    return path


def score(monitor: CfamMonitor, path: Path) -> dict[str, np.ndarray]:
    energies, deviation, images, steering = [], [], [], []
    with open_drive(path) as opened:
        for batch in opened.batches(size=monitor.image_size, batch_size=128):
            energy, scores = monitor.score(batch.images, batch.steering)
            energies.append(energy)
            deviation.append(scores.deviation)
            images.append(batch.images)
            steering.append(batch.steering)
    truth = json.loads(path.with_name(path.name + ".truth.json").read_text())
    return {
        "energy": np.concatenate(energies),
        "deviation": np.concatenate(deviation),
        "images": np.concatenate(images),
        "steering": np.concatenate(steering),
        "in_fault": np.asarray(truth["frames"]["in_fault"], dtype=bool),
        "curvature": np.asarray(truth["frames"]["curvature"]),
        "stamp_ns": np.asarray(truth["frames"]["stamp_ns"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--epochs", type=int, default=8)
    parser.add_argument("--model", type=Path)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results")
    args = parser.parse_args()
    DATA.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)
    model_path = args.model
    if model_path is None:
        model_path = DATA / "cfam.pt"
        if not model_path.exists():
            train = [
                drive(f"train{s}", "nominal", s, TRAINING_SECONDS, TRAINING_GUST_M_S)
                for s in TRAINING_SEEDS
            ]
            train_cfam(train, model_path, CfamTrainOptions(epochs=args.epochs))
    monitor = CfamMonitor.load(model_path)
    rule = stored_rule(monitor.record)
    assert rule is not None
    threshold = rule.reference
    span = monitor.scale.span
    print(
        f"model {model_path}: threshold {threshold:.4f} ({threshold / span:.3f}"
        f" of the range), trigger: {rule.describe()}"
    )

    nominal = [score(monitor, drive(f"nominal{s}", "nominal", s, 120)) for s in (200, 201)]
    deviation = np.concatenate([r["deviation"] for r in nominal])
    over = deviation > threshold
    triggers = sum(int(rule.fires(r["deviation"]).any()) for r in nominal)
    print(
        f"nominal ({deviation.size} frames): median deviation {np.median(deviation) / span:.3f} "
        f"of the range; {over.mean():.2%} of frames over the threshold; "
        f"{triggers} of {len(nominal)} drives triggered"
    )

    fault_rows = {}
    for scenario in ("late-right", "early-left"):
        runs = [score(monitor, drive(f"{scenario}{s}", scenario, s, 40)) for s in range(300, 306)]
        inside = np.concatenate([r["deviation"][r["in_fault"]] for r in runs])
        caught = 0
        for r in runs:
            fired = rule.fires(r["deviation"])
            window = np.flatnonzero(r["in_fault"])
            late = window[-1] + int(0.5 * 20)
            caught += int(fired[window[0] : late + 1].any())
        print(
            f"{scenario} ({inside.size} frames in {len(runs)} windows): "
            f"{np.mean(inside > threshold):.1%} of window frames over the threshold; "
            f"median deviation {np.median(inside) / span:.3f} of the range; "
            f"trigger fired in {caught} of {len(runs)} windows"
        )
        fault_rows[scenario] = runs[0]

    first = nominal[0]
    picks = [
        ("left bend", int(np.argmax(first["curvature"]))),
        (
            "straight",
            int(np.argmin(np.abs(first["curvature"]) + (np.arange(first["curvature"].size) < 50))),
        ),
        ("right bend", int(np.argmin(first["curvature"]))),
    ]
    figure = curve_strip(
        [first["images"][i] for _, i in picks],
        np.stack([first["energy"][i] for _, i in picks]),
        monitor.grid,
        [float(first["steering"][i]) for _, i in picks],
        [f"{name} (frame {i})" for name, i in picks],
    )
    figure.savefig(args.out / "cfam_fig5_nominal.png", dpi=110)
    images, curves, recorded, titles = [], [], [], []
    for scenario, r in fault_rows.items():
        window = np.flatnonzero(r["in_fault"])
        for i in window[[0, len(window) // 3, 2 * len(window) // 3, -1]]:
            images.append(r["images"][i])
            curves.append(r["energy"][i])
            recorded.append(float(r["steering"][i]))
            titles.append(f"{scenario} +{(i - window[0]) / 20:.2f} s")
    figure = curve_strip(images, np.stack(curves), monitor.grid, recorded, titles)
    figure.savefig(args.out / "cfam_fig6_faults.png", dpi=110)
    print(f"figures in {args.out}")


if __name__ == "__main__":
    main()
