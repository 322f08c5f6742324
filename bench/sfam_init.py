"""SFAM fine-tuned from the shipped monitor (``train sfam --init shipped``) against SFAM from
random weights, on vehicles the shipped one never saw.

    python bench/sfam_init.py [--variants shuttle van] [--evaluate]

Per variant, on the drives of ``bench/generalisation.py`` (simulated there once, same seeds,
into ``bench/_data/generalisation/<variant>/``) and with the command line at its defaults
otherwise, ``train sfam`` runs twice into ``bench/_data/sfam_init/<variant>/``: from random
weights (``cold.pt``; the generalisation run's own ``models/sfam.pt`` is copied instead when it
exists, as it is that same run, and then its time is not this run's) and with ``--init
shipped`` (``warm.pt``). Printed per run: the held-back median deviation after every epoch
(the figure early stopping reads; in units of the steering range), the epochs run, the best
epoch and the training time; and, replayed from each history, where early stopping would have
ended the run with ``--min-epochs`` 1 to 5 (patience 2), and the held-back deviation kept then.

``--evaluate`` then calibrates ``warm.pt`` on the variant's calibration drives and runs
``evaluate`` on its unseen drives with the generalisation run's CFAM, printing SFAM's rows
next to those of the generalisation run's evaluation (the cold model).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from generalisation import DATA as GENERALISATION  # noqa: E402
from generalisation import drives, run  # noqa: E402

DATA = ROOT / "bench" / "_data" / "sfam_init"
PATIENCE = 2


def history(model: Path) -> list[float]:
    """The held-back median deviation after each epoch of a model's training."""
    record = torch.load(model, weights_only=True)
    return [float(h["val_median_deviation"]) for h in record["provenance"]["history"]]


def stops_at(deviations: list[float], min_epochs: int, patience: int = PATIENCE) -> int:
    """The epoch count at which ``train/loop.py``'s early stopping ends a one-stage run
    whose held-back deviations are ``deviations`` (the run up to there is the same)."""
    best_epoch, best = 0, float("inf")
    for epoch, value in enumerate(deviations, start=1):
        if epoch - 1 >= min_epochs and epoch - 1 - best_epoch >= patience:
            return epoch - 1
        if value < best:
            best_epoch, best = epoch, value
    return len(deviations)


def train(variant: str, kind: str, logs: list[Path], folder: Path) -> tuple[Path, float | None]:
    """``cold.pt`` or ``warm.pt`` of one variant (trained once), and its training time in
    seconds when this run trained it."""
    out = folder / f"{kind}.pt"
    if out.is_file():
        return out, None
    if kind == "cold" and (GENERALISATION / variant / "models" / "sfam.pt").is_file():
        shutil.copyfile(GENERALISATION / variant / "models" / "sfam.pt", out)
        return out, None
    extra = ["--init", "shipped"] if kind == "warm" else []
    started = time.perf_counter()
    run("train", "sfam", *map(str, logs), "--out", str(out), *extra)
    return out, time.perf_counter() - started


def sfam_rows(evaluation: Path) -> dict[str, dict[str, Any]]:
    """SFAM's detection rows by scenario, and its nominal row under ``nominal``."""
    record = json.loads((evaluation / "evaluation.json").read_text())
    rows = {r["scenario"]: r for r in record["detection"] if r["monitor"] == "sfam"}
    rows["nominal"] = next(r for r in record["nominal"] if r["monitor"] == "sfam")
    return rows


def evaluate(variant: str, warm: Path, sets: dict[str, Any], folder: Path) -> None:
    models = GENERALISATION / variant / "models"
    run("calibrate", str(warm), *map(str, sets["calibration"]), "--out", str(warm))
    out = folder / "evaluation"
    run(
        "evaluate",
        *map(str, sets["evaluation"]),
        "--out",
        str(out),
        *("--cfam", str(models / "cfam.pt"), "--sfam", str(warm)),
    )
    before = GENERALISATION / variant / "evaluation"
    mine = sfam_rows(out)
    theirs = sfam_rows(before) if (before / "evaluation.json").is_file() else {}
    print(f"{variant}: SFAM on unseen drives, cold (generalisation run) -> warm")
    nominal = mine.pop("nominal")
    cold_nominal = theirs.pop("nominal", {})
    print(
        f"  false alarms in {nominal['hours'] * 60:.0f} min: "
        f"{cold_nominal.get('false_alarms', '-')} -> {nominal['false_alarms']}"
    )
    for scenario in ("actuator-stuck", "actuator-bias", "low-friction"):
        row, old = mine[scenario], theirs.get(scenario, {})

        def cell(r: dict[str, Any]) -> str:
            if not r:
                return "-"
            latency = r["median_latency_s"]
            latency_text = "-" if latency is None else f"{latency:.2f} s"
            return f"{r['detected']}/{r['windows']}, {latency_text}, AUROC {r['frame_auroc']:.3f}"

        print(f"  {scenario}: {cell(old)} -> {cell(row)}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["shuttle", "van"])
    parser.add_argument("--evaluate", action="store_true")
    parser.add_argument("--nominal-minutes", type=float, default=16.0)
    args = parser.parse_args()
    for variant in args.variants:
        sets = drives(GENERALISATION / variant, variant, args.nominal_minutes, 2)
        folder = DATA / variant
        folder.mkdir(parents=True, exist_ok=True)
        runs = {kind: train(variant, kind, sets["sfam"], folder) for kind in ("cold", "warm")}
        for kind, (model, seconds) in runs.items():
            curve = history(model)
            best = min(range(len(curve)), key=curve.__getitem__)
            timing = "trained before this run" if seconds is None else f"{seconds / 60:.1f} min"
            print(
                f"{variant} {kind}: {len(curve)} epochs ({timing}), best epoch {best + 1} "
                f"at {curve[best]:.4f}; per epoch " + " ".join(f"{value:.4f}" for value in curve)
            )
            for min_epochs in range(1, 6):
                stop = stops_at(curve, min_epochs)
                kept = min(curve[:stop])
                print(f"    --min-epochs {min_epochs}: stops after {stop}, keeps {kept:.4f}")
        if args.evaluate:
            evaluate(variant, runs["warm"][0], sets, folder)


if __name__ == "__main__":
    main()
