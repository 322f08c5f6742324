"""SFAM trained with a longer prediction step, per vehicle, for the calibration replay.

    python bench/sfam_step.py [--variants compact shuttle sedan] [--step-s 0.4]
    python bench/calibration_replay.py --vehicles shuttle shuttle:sfam_step0.4 ...

For each variant of ``bench/generalisation.py`` (its drives and models under
``bench/_data/generalisation/<variant>/``, trained there first) and each ``--step-s``,
``train sfam --step-s S`` on the SFAM training drives that bench uses, every other option at
its default, into ``sfam_step<S>/`` beside ``models/`` (timed, in ``train_seconds.json``;
kept: a rerun trains nothing). The variant's CFAM is linked in from ``models/`` so that the
replay scores both monitors together, as ``analyze`` does, and only SFAM differs.

Prints per variant and step: training minutes, the step the model was trained at (the
nearest whole number of frames), epochs run and the kept
epoch's held-back median deviation (a share of the steering range). Detection is measured
by ``bench/calibration_replay.py`` on ``VARIANT:sfam_step<S>`` against ``VARIANT`` (the step
of 0.2 s in ``models/``): calibrated on the calibration drives, counted on the unseen ones.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from anomon_forensics.models.checkpoint import load_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from generalisation import DATA, commit, drives, run


def trained(vehicle: str, step_s: float) -> dict[str, float]:
    folder = DATA / vehicle
    if not (folder / "models" / "cfam.pt").is_file():
        raise SystemExit(f"{vehicle}: run bench/generalisation.py --train-only first")
    sets = drives(folder, vehicle, 16.0, 2)
    models = folder / f"sfam_step{step_s:g}"
    models.mkdir(exist_ok=True)
    linked = models / "cfam.pt"
    if not linked.exists():
        linked.symlink_to(folder / "models" / "cfam.pt")
    model, timing = models / "sfam.pt", models / "train_seconds.json"
    if not model.is_file():
        started = time.perf_counter()
        logs = map(str, sets["sfam"])
        run("train", "sfam", *logs, "--step-s", f"{step_s:g}", "--out", str(model))
        timing.write_text(json.dumps({"sfam": time.perf_counter() - started}))
    record = load_model(model, ("sfam",))
    history = record["provenance"]["history"]
    best = record["provenance"].get("best_epoch", len(history))
    seconds = json.loads(timing.read_text())["sfam"] if timing.is_file() else float("nan")
    return {
        "minutes": seconds / 60,
        "interval_s": int(record["frame_interval_ns"]) / 1e9,
        "epochs": len(history),
        "held_back_median": float(history[best - 1]["val_median_deviation"]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["compact", "shuttle", "sedan"])
    parser.add_argument("--step-s", nargs="+", type=float, default=[0.4])
    args = parser.parse_args()
    print(f"code {commit()}")
    print(
        "| vehicle | step asked (s) | step trained (s) | train SFAM (min) | epochs "
        "| held-back median |"
    )
    print("|---|---|---|---|---|---|")
    for vehicle in args.variants:
        for step_s in args.step_s:
            f = trained(vehicle, step_s)
            print(
                f"| {vehicle} | {step_s:g} | {f['interval_s']:.3f} | {f['minutes']:.1f} "
                f"| {f['epochs']} | {f['held_back_median']:.4f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
