"""CFAM trained again from other seeds: how much of a vehicle's controller figures is one draw.

    python bench/cfam_seeds.py [--vehicles compact shuttle sedan van truck] [--seeds 0 1 2]
                               [--variant shared shape-median deviation-high-references]

One retrain that changed only float rounding moved the Generalisation table's controller
figures both ways (``bench/results.md``, Generalisation), so a single training run's recall
says little on its own. Per vehicle of ``bench/generalisation.py`` and per seed, this bench
trains CFAM at defaults with ``train cfam --seed S`` on the variant's CFAM training drives
(seed 0 is the model ``generalisation.py`` trained, read from ``models/``; the others are
kept in ``cfam_seed<S>/``), calibrates it on the variant's calibration drives exactly as
``calibrate`` does and applies its triggers to the unseen drives exactly as ``evaluate``
does (``calibration_replay.py``, CFAM scored alone), printing per seed:

- the training minutes, the calibrated deviation rule, its sensitivity (the smallest
  constant deviation alarming within 1 s), the predicted false alarms per hour of the
  channel and whether calibration called itself supported;
- false alarms on the unseen nominal drives;
- controller faults detected, their median latency (and each kind's), and each controller
  fault's frame AUROC and hits at 1 % FPR;

and, after the last vehicle, each seed's and all seeds' controller recall and false alarms
over every vehicle, and each kind's median latency over them all with how many alarmed within
0.5 s. ``--variant`` calibrates as ``calibrate`` does (``shared``) or as one of
``calibration_replay.py``'s alternatives, each in turn. The unseen drives are only counted,
never used to choose a setting.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
import calibration_replay  # noqa: E402
import generalisation  # noqa: E402

#: Unseen nominal minutes each variant was evaluated on (``bench/results.md``, Generalisation).
NOMINAL_MINUTES = {"compact": 32.0, "shuttle": 32.0, "sedan": 32.0, "van": 16.0, "truck": 16.0}


def trained(vehicle: str, seed: int) -> tuple[str, float | None]:
    """The replay's name of the variant's CFAM of ``seed`` (trained here where missing) and
    the minutes its training took (None: trained by an earlier run, time unknown)."""
    folder = generalisation.DATA / vehicle
    kept = folder / ("models" if seed == 0 else f"cfam_seed{seed}")
    model = kept / "cfam.pt"
    timing = kept / "train_seconds.json"
    if seed != 0 and not model.is_file():
        sets = generalisation.drives(folder, vehicle, NOMINAL_MINUTES[vehicle], 2)
        kept.mkdir(parents=True, exist_ok=True)
        started = time.perf_counter()
        generalisation.run(
            "train", "cfam", *map(str, sets["cfam"]), "--seed", str(seed), "--out", str(model)
        )
        timing.write_text(json.dumps({"cfam": time.perf_counter() - started}))
    seconds = json.loads(timing.read_text()) if timing.is_file() else {}
    minutes = seconds.get("cfam")
    name = vehicle if seed == 0 else f"{vehicle}:{kept.name}"
    return name, None if minutes is None else minutes / 60.0


def seed_row(vehicle: str, seed: int) -> dict[str, Any] | None:
    """One seed's CFAM deviation row of the replay, with its training minutes."""
    if not (generalisation.DATA / vehicle / "models" / "cfam.pt").is_file():
        print(f"{vehicle}: no trained models under bench/_data/generalisation; skipped")
        return None
    name, minutes = trained(vehicle, seed)
    rows = calibration_replay.replay(name, 1.0, NOMINAL_MINUTES[vehicle], monitors=("cfam",))
    (row,) = [r for r in rows if r["channel"] == "cfam"]
    return {**row, "seed": seed, "train_minutes": minutes}


def describe(row: dict[str, Any]) -> str:
    minutes = row["train_minutes"]
    faults = ", ".join(
        f"{kind} {auroc:.3f} ({hits:.2f})" for kind, (auroc, hits) in row["frame_auroc"].items()
    )
    latency = row["median_latency_s"]
    kinds = ", ".join(
        f"{kind} {np.median(seconds):.2f}" for kind, seconds in row["latencies_by_kind"].items()
    )
    return (
        f"{row['vehicle']:8} seed {row['seed']}: trained in "
        + ("?" if minutes is None else f"{minutes:.1f}")
        + f" min; {row['rule']}, sens {row['sensitivity']:.3g}, predicted "
        f"{row['predicted_per_hour']:.2g}/h {'supported' if row['supported'] else 'UNSUPPORTED'}; "
        f"unseen false alarms {row['false_alarms']}; controller faults {row['detected']}"
        + ("" if latency is None else f" at {latency:.2f} s ({kinds})")
        + "".join(f", missed {n} {kind}" for kind, n in row["missed"].items())
        + f"; frame AUROC (hits at 1 % FPR): {faults}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", nargs="+", default=list(NOMINAL_MINUTES))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument(
        "--variant", nargs="+", choices=calibration_replay.VARIANTS, default=["shared"]
    )
    args = parser.parse_args()
    unknown = [v for v in args.vehicles if v not in NOMINAL_MINUTES]
    if unknown:
        parser.error(f"no such vehicle: {', '.join(unknown)}")
    for variant in args.variant:
        calibration_replay.use_variant(variant)
        if variant != "shared" or len(args.variant) > 1:
            print(f"# calibrated as {variant}", flush=True)
        measure(args.vehicles, args.seeds)


def measure(vehicles: list[str], seeds: list[int]) -> None:
    """Every seed's row on every vehicle, and the totals."""
    #: per seed: [faults detected, faults, false alarms, unseen hours]
    totals: dict[int, list[float]] = {}
    latencies: dict[str, list[float]] = {}  # per fault kind, every seed and vehicle
    for vehicle in vehicles:
        for seed in seeds:
            row = seed_row(vehicle, seed)
            if row is None:
                break
            print(describe(row), flush=True)
            for kind, seconds in row["latencies_by_kind"].items():
                latencies.setdefault(kind, []).extend(seconds)
            detected, windows = map(int, row["detected"].split("/"))
            total = totals.setdefault(seed, [0, 0, 0, 0.0])
            total[0] += detected
            total[1] += windows
            total[2] += row["false_alarms"]
            total[3] += row["nominal_hours"]
    every = [0.0, 0.0, 0.0, 0.0]
    for seed, total in totals.items():
        print(
            f"seed {seed}, all vehicles: controller faults {total[0]:.0f}/{total[1]:.0f}, "
            f"false alarms {total[2]:.0f} in {total[3]:.2f} h of unseen nominal driving"
        )
        every = [a + b for a, b in zip(every, total, strict=True)]
    if len(totals) > 1:
        print(
            f"all seeds: controller faults {every[0]:.0f}/{every[1]:.0f}, false alarms "
            f"{every[2]:.0f} in {every[3]:.2f} h"
        )
    every_kind = ", ".join(
        f"{kind} {np.median(seconds):.2f} s ({sum(s <= 0.5 for s in seconds)}/{len(seconds)} "
        "within 0.5 s)"
        for kind, seconds in latencies.items()
    )
    print(f"median latency of the faults caught, by kind: {every_kind}")


if __name__ == "__main__":
    main()
