"""SFAM trained with and without mirrored sequences (and a cosine learning rate), per
vehicle, on unseen drives.

    python bench/sfam_mirror.py [--variants compact shuttle] [--mirror off on]
        [--lr-schedule constant] [--seeds 0]

For each variant of ``bench/generalisation.py`` (its drives, simulated there if missing, under
``bench/_data/generalisation/<variant>/``), each ``--mirror`` setting, ``--lr-schedule`` and
training seed, with every other option at its default:

1. ``train sfam`` on the variant's SFAM training drives (timed; kept under
   ``sfam_mirror<off|on>_seed<S>/``, ``..._cosine/`` with ``--lr-schedule cosine``);
2. ``calibrate`` on the four calibration drives;
3. ``evaluate`` with SFAM alone on the unseen nominal drives and every actuator fault drive
   (kept too: a rerun prints the kept figures unless ``--again``).

Prints per variant, setting and seed: training minutes, epochs run, the held-back median
deviation of the kept epoch, SFAM's false alarms on the unseen nominal driving (count and per
hour) and its sensor part's, and on each actuator fault its recall, median latency, frame
AUROC and hits at 1 % FPR. The unseen drives are never used to choose anything: they are only
counted.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from generalisation import DATA, _n, commit, drives, run  # noqa: E402
from steering_balance import kept_figures  # noqa: E402

ACTUATOR = ("actuator-stuck", "actuator-bias", "low-friction")
#: Unseen nominal minutes per variant, as ``bench/generalisation.py`` was run with.
NOMINAL_MINUTES = {"sedan": 32.0}


def figures(
    vehicle: str, mirror: str, seed: str, again: bool, schedule: str = "constant"
) -> dict[str, Any]:
    folder = DATA / vehicle
    sets = drives(folder, vehicle, NOMINAL_MINUTES.get(vehicle, 16.0), 2)
    decayed = "" if schedule == "constant" else f"_{schedule}"
    models = folder / f"sfam_mirror{mirror}_seed{seed}{decayed}"
    models.mkdir(exist_ok=True)
    model = models / "sfam.pt"
    timing = models / "train_seconds.json"
    if not model.is_file():
        started = time.perf_counter()
        flag = "--mirror" if mirror == "on" else "--no-mirror"
        trained = (flag, "--seed", seed, "--lr-schedule", schedule)
        run("train", "sfam", *map(str, sets["sfam"]), "--out", str(model), *trained)
        timing.write_text(json.dumps(time.perf_counter() - started))
    out = models / "evaluation"
    if again or not (out / "evaluation.json").is_file():
        run("calibrate", str(model), *map(str, sets["calibration"]), "--out", str(model))
        evaluated = [p for p in sets["evaluation"] if p.name.startswith(("nominal", *ACTUATOR))]
        run("evaluate", *map(str, evaluated), "--out", str(out), "--sfam", str(model))
    return kept_figures("sfam", model, out, timing, ACTUATOR)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["compact", "shuttle"])
    parser.add_argument("--mirror", nargs="+", default=["off", "on"], choices=["off", "on"])
    parser.add_argument(
        "--lr-schedule", nargs="+", default=["constant"], choices=["constant", "cosine"]
    )
    parser.add_argument("--seeds", nargs="+", default=["0"], help="training seeds")
    parser.add_argument(
        "--again", action="store_true", help="calibrate and evaluate kept models again"
    )
    args = parser.parse_args()
    print(f"code {commit()}")
    print(
        "| vehicle | mirror | lr schedule | seed | train (min) | epochs | held-back median "
        "| unseen (h) | SFAM false alarms (per hour) | sensor part's | "
        + " | ".join(f"{s}: found, latency (s), AUROC, hits at 1 % FPR" for s in ACTUATOR)
        + " |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for vehicle in args.variants:
        settings = [(m, r, s) for m in args.mirror for r in args.lr_schedule for s in args.seeds]
        for mirror, schedule, seed in settings:
            f = figures(vehicle, mirror, seed, args.again, schedule)
            faults = [
                f"{r.get('detected', '-')}/{r.get('windows', '-')}, "
                f"{_n(r.get('median_latency_s'))}, {_n(r.get('frame_auroc'), 3)}, "
                f"{_n(r.get('hit_rate_at_1pct_fpr'))}"
                for r in (f["faults"].get(scenario, {}) for scenario in ACTUATOR)
            ]
            print(
                f"| {vehicle} | {mirror} | {schedule} | {seed} | {_n(f['train_minutes'], 1)} "
                f"| {f['epochs']} | {f['held_back_median']:.4f} | {f['hours']:.2f} "
                f"| {f['false_alarms']} ({_n(f['per_hour'], 1)}) "
                f"| {f['sensor_alarms']} | " + " | ".join(faults) + " |",
                flush=True,
            )


if __name__ == "__main__":
    main()
