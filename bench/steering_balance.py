"""CFAM trained with and without steering-balanced draws, per vehicle, on unseen drives.

    python bench/steering_balance.py [--variants sedan compact shuttle] [--balance 0 0.5]
        [--frames-per-epoch 0] [--mirror off] [--lr-schedule constant] [--epochs 5] [--seeds 0]

For each variant of ``bench/generalisation.py`` (its drives, simulated there if missing, under
``bench/_data/generalisation/<variant>/``) and each ``--steering-balance`` value and training seed
(``--seeds``), epoch size (``--frames-per-epoch``, 0: every training frame), mirroring
(``--mirror off on``), learning-rate schedule (``--lr-schedule constant cosine``) and epochs
(``--epochs``, the most ``train cfam`` runs; ``..._epochs<N>/`` where not 5), with
every other option at its default:

1. ``train cfam`` on the five training drives (timed; kept under ``cfam_balance<B>_seed<S>/``,
   ``cfam_balance<B>_seed<S>_epoch<N>/`` with ``N`` frames per epoch, ``..._mirror/`` with
   ``--mirror``, ``..._cosine/`` with ``--lr-schedule cosine``);
2. ``calibrate`` on the four calibration drives;
3. ``evaluate`` with CFAM alone on the unseen nominal drives and every controller and sensor
   fault drive (kept too: a rerun prints the kept figures unless ``--again``).

Prints per variant, setting and seed: training minutes, epochs run, the held-back median
deviation of the kept epoch, CFAM's false alarms on the unseen nominal driving (count and per
hour) and its sensor part's, and on the two controller faults its recall, median latency,
frame AUROC and hits at 1 % FPR. The unseen
drives are never used to choose anything: they are only counted.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from generalisation import DATA, _n, commit, drives, run  # noqa: E402

CONTROLLER = ("late-right", "early-left")
#: Unseen nominal minutes per variant, as ``bench/generalisation.py`` was run with.
NOMINAL_MINUTES = {"sedan": 32.0, "van": 32.0}


def figures(
    vehicle: str,
    balance: str,
    seed: str,
    again: bool,
    frames_per_epoch: str = "0",
    mirror: str = "off",
    schedule: str = "constant",
    epochs: str = "5",
) -> dict[str, Any]:
    folder = DATA / vehicle
    sets = drives(folder, vehicle, NOMINAL_MINUTES.get(vehicle, 16.0), 2)
    epoch = "" if frames_per_epoch == "0" else f"_epoch{frames_per_epoch}"
    mirrored = "_mirror" if mirror == "on" else ""
    decayed = "" if schedule == "constant" else f"_{schedule}"
    longer = "" if epochs == "5" else f"_epochs{epochs}"
    models = folder / f"cfam_balance{balance}_seed{seed}{epoch}{mirrored}{decayed}{longer}"
    models.mkdir(exist_ok=True)
    model = models / "cfam.pt"
    timing = models / "train_seconds.json"
    if not model.is_file():
        started = time.perf_counter()
        trained = ("--out", str(model), "--steering-balance", balance, "--seed", seed)
        trained += ("--frames-per-epoch", frames_per_epoch)
        trained += ("--mirror",) if mirror == "on" else ("--no-mirror",)
        trained += ("--lr-schedule", schedule, "--epochs", epochs)
        run("train", "cfam", *map(str, sets["cfam"]), *trained)
        timing.write_text(json.dumps(time.perf_counter() - started))
    out = models / "evaluation"
    if again or not (out / "evaluation.json").is_file():
        run("calibrate", str(model), *map(str, sets["calibration"]), "--out", str(model))
        evaluated = [
            p
            for p in sets["evaluation"]
            if p.name.startswith(("nominal", *CONTROLLER, "stale", "frozen", "blackout", "noise"))
        ]
        run("evaluate", *map(str, evaluated), "--out", str(out), "--cfam", str(model))
    return kept_figures("cfam", model, out, timing, CONTROLLER)


def kept_figures(
    monitor: str, model: Path, out: Path, timing: Path, scenarios: tuple[str, ...]
) -> dict[str, Any]:
    """A trained and evaluated model's figures: training minutes (from ``timing``), epochs,
    the kept epoch's held-back median deviation, ``monitor``'s false alarms on the unseen
    nominal drives and its sensor part's, and its detection rows of ``scenarios``."""
    evaluation = json.loads((out / "evaluation.json").read_text())
    nominal = next(r for r in evaluation["nominal"] if r["monitor"] == monitor)
    sensor = next(r for r in evaluation["nominal"] if r["monitor"] == "sensor")
    faults = {
        r["scenario"]: r
        for r in evaluation["detection"]
        if r["monitor"] == monitor and r["scenario"] in scenarios
    }
    record = torch.load(model, weights_only=True)
    history = record["provenance"]["history"]
    best = record["provenance"].get("best_epoch", len(history))
    return {
        "train_minutes": json.loads(timing.read_text()) / 60 if timing.is_file() else None,
        "epochs": len(history),
        "held_back_median": history[best - 1]["val_median_deviation"],
        "hours": nominal["hours"],
        "false_alarms": nominal["false_alarms"],
        "per_hour": nominal["false_alarms_per_hour"],
        "sensor_alarms": sensor["false_alarms"],
        "faults": faults,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["sedan", "compact", "shuttle"])
    parser.add_argument("--balance", nargs="+", default=["0", "0.5"])
    parser.add_argument("--seeds", nargs="+", default=["0"], help="training seeds")
    parser.add_argument("--frames-per-epoch", nargs="+", default=["0"])
    parser.add_argument("--mirror", nargs="+", default=["off"], choices=["off", "on"])
    parser.add_argument(
        "--lr-schedule", nargs="+", default=["constant"], choices=["constant", "cosine"]
    )
    parser.add_argument("--epochs", nargs="+", default=["5"], help="most epochs trained")
    parser.add_argument(
        "--again", action="store_true", help="calibrate and evaluate kept models again"
    )
    args = parser.parse_args()
    print(f"code {commit()}")
    print(
        "| vehicle | balance | frames per epoch | mirror | lr schedule | seed | train (min) "
        "| epochs "
        "| held-back median | unseen (h) "
        "| CFAM false alarms (per hour) | sensor part's | late-right: found, latency (s), "
        "AUROC, hits at 1 % FPR | early-left: the same |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for vehicle in args.variants:
        settings = [
            (b, n, m, r, e, s)
            for b in args.balance
            for n in args.frames_per_epoch
            for m in args.mirror
            for r in args.lr_schedule
            for e in args.epochs
            for s in args.seeds
        ]
        for balance, frames_per_epoch, mirror, schedule, epochs, seed in settings:
            f = figures(
                vehicle, balance, seed, args.again, frames_per_epoch, mirror, schedule, epochs
            )
            faults = [
                f"{r.get('detected', '-')}/{r.get('windows', '-')}, "
                f"{_n(r.get('median_latency_s'))}, {_n(r.get('frame_auroc'), 3)}, "
                f"{_n(r.get('hit_rate_at_1pct_fpr'))}"
                for r in (f["faults"].get(scenario, {}) for scenario in CONTROLLER)
            ]
            print(
                f"| {vehicle} | {balance} | {frames_per_epoch} | {mirror} | {schedule} | {seed} "
                f"| {_n(f['train_minutes'], 1)} "
                f"| {f['epochs']} | {f['held_back_median']:.4f} | {f['hours']:.2f} "
                f"| {f['false_alarms']} ({_n(f['per_hour'], 1)}) "
                f"| {f['sensor_alarms']} | {faults[0]} | {faults[1]} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
