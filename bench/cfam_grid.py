"""CFAM's energy curve on a finer grid of candidate commands, the same networks.

    python bench/cfam_grid.py [--vehicles shipped van sedan] [--grid-sizes 15 31 61]
                              [--nominal-minutes 32]

CFAM's grid (``train cfam --grid-size``, 15 as in the paper) only samples the trained
discriminator's energy: the networks never see it in training but for choosing the kept epoch.
Its step bounds how finely the curve's minimum is resolved, and so the least deviation
calibration may take for nominal (``detection.calibrate.resolution_floor``: no CUSUM reference
under one step, the command scale blurred by one step, the trained range widened by one).

For each vehicle (``shipped``: the shipped CFAM on the evaluation set of
``bench/evaluation.py``; otherwise a variant trained by ``bench/generalisation.py``, or
``VEHICLE:FOLDER`` for the CFAM ``bench/steering_balance.py`` kept in that folder), this writes
the same CFAM with each grid size other than its own under ``cfam_grid<N>/cfam.pt``
(``FOLDER_grid<N>/``) beside the vehicle's models (the weights untouched), then runs
``bench/calibration_replay.py --monitors cfam`` on every grid size: calibrated on the
vehicle's calibration drives as ``calibrate`` does and triggered on its unseen drives as
``evaluate`` does, printing each channel's rule, its
predicted and measured false alarms, and the controller and sensor faults' recall, latency and
frame AUROC.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from generalisation import DATA  # noqa: E402

from anomon_forensics.models.checkpoint import (  # noqa: E402
    load_model,
    model_payload,
    save_model,
)

SHIPPED_DATA = ROOT / "bench" / "_data" / "shipped"


def model_folder(vehicle: str) -> tuple[Path, Path, str]:
    """The vehicle's CFAM file, the folder its grid variants are kept in and the prefix of
    their folders' names (``VEHICLE:FOLDER``: the CFAM kept in that folder of the vehicle's,
    as ``bench/steering_balance.py`` keeps them)."""
    vehicle, _, kept = vehicle.partition(":")
    if vehicle == "shipped":
        from anomon_forensics.shipped import CFAM

        return CFAM, SHIPPED_DATA, "cfam"
    return DATA / vehicle / (kept or "models") / "cfam.pt", DATA / vehicle, kept or "cfam"


def with_grid(source: Path, target: Path, size: int) -> None:
    """``source``'s CFAM with a grid of ``size`` candidates, written to ``target``."""
    if target.is_file():
        return
    record = load_model(source, "cfam")
    payload = model_payload(record)
    payload["steering"] = {**payload["steering"], "grid_size": size}
    target.parent.mkdir(parents=True, exist_ok=True)
    save_model(target, "cfam", payload)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", nargs="+", default=["shipped", "van", "sedan"])
    parser.add_argument("--grid-sizes", nargs="+", type=int, default=[15, 31, 61])
    parser.add_argument("--nominal-minutes", type=float, default=32.0)
    args = parser.parse_args()
    names = []
    for vehicle in args.vehicles:
        source, folder, prefix = model_folder(vehicle)
        if not source.is_file():
            sys.exit(f"{vehicle}: no trained CFAM at {source}; run bench/generalisation.py first")
        trained = int(load_model(source, "cfam")["steering"]["grid_size"])
        for size in args.grid_sizes:
            if size == trained:
                names.append(vehicle)
                continue
            with_grid(source, folder / f"{prefix}_grid{size}" / "cfam.pt", size)
            names.append(f"{vehicle.partition(':')[0]}:{prefix}_grid{size}")
    command = [
        sys.executable,
        str(ROOT / "bench" / "calibration_replay.py"),
        "--monitors",
        "cfam",
        "--nominal-minutes",
        f"{args.nominal_minutes:g}",
        "--vehicles",
        *names,
    ]
    print("$", " ".join(command[1:]), flush=True)
    subprocess.run(command, check=True)


if __name__ == "__main__":
    main()
