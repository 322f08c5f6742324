"""The evaluation set, its baselines and the table in bench/results.md, in one command.

    python bench/evaluation.py [--train-monitors] [--out bench/results/evaluation]

1. Simulates (once, into bench/_data/evaluation/) the evaluation set: ten 120 s nominal drives
   (seeds 500-509, 20 minutes in all) and three 40 s drives of every fault scenario (seeds
   600-602), all with the simulator's defaults.
2. Monitors: the shipped CFAM and SFAM (trained by ``scripts/train_shipped_models.py`` on the
   nominal drives of seeds 100-103, and for SFAM also the dithered drives of seeds 110-113,
   which the evaluation never sees); with ``--train-monitors`` that recipe is rerun here
   first (about an hour on two cores).
3. Baselines, each on its monitor's training drives: the steering regressor (5 epochs,
   CFAM's) and the image-motion fit (SFAM's); like the shipped monitors, their thresholds
   and windows are then calibrated on the nominal drives of seeds 200-207
   (``anomon-forensics calibrate``).
4. Runs ``anomon-forensics evaluate`` over the set, writes its folder to ``--out`` and the
   table to ``bench/results.md``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from anomon_forensics.baselines.motion import MotionOptions, train_motion
from anomon_forensics.baselines.regressor import RegressorOptions, train_regressor
from anomon_forensics.calibration import recalibrate
from anomon_forensics.shipped import (
    CFAM,
    SFAM,
    calibration_drives,
    sfam_training_drives,
    training_drives,
)
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.simulate.scenarios import SCENARIOS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "_data" / "evaluation"
sys.path.insert(0, str(ROOT / "scripts"))

import train_shipped_models as recipe  # noqa: E402

NOMINAL_SEEDS = range(500, 510)
FAULT_SEEDS = range(600, 603)


#: Ends the tables this bench writes at the top of ``bench/results.md``; the reading of them
#: that follows, and every other benchmark's section, is kept as it was.
END_OF_TABLES = "\n<!-- end of the tables bench/evaluation.py writes -->\n"


def text_after_tables(results: str) -> str:
    """What follows this bench's tables in ``results``: from its end marker, or, in a file
    written before the marker, from the first ``## `` heading (the next benchmark's)."""
    if END_OF_TABLES in results:
        return results.partition(END_OF_TABLES)[2]
    return results[results.index("\n## ") :] if "\n## " in results else "\n"


def evaluation_set() -> list[Path]:
    DATA.mkdir(parents=True, exist_ok=True)
    plan = [("nominal", seed, 120.0) for seed in NOMINAL_SEEDS]
    plan += [(s, seed, 40.0) for s in SCENARIOS if s != "nominal" for seed in FAULT_SEEDS]
    paths = []
    for scenario, seed, seconds in plan:
        path = DATA / f"{scenario}{seed}.mcap"
        if not path.exists():
            simulate(path, SimConfig(scenario=scenario, seed=seed, seconds=seconds))
        paths.append(path)
    return paths


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train-monitors", action="store_true")
    parser.add_argument("--out", type=Path, default=Path("bench/results/evaluation"))
    parser.add_argument("--results", type=Path, default=ROOT / "bench" / "results.md")
    args = parser.parse_args()
    started = time.perf_counter()
    drives = evaluation_set()
    models = DATA / "models"
    models.mkdir(exist_ok=True)
    shipped_data = ROOT / "bench" / "_data" / "shipped"
    training = training_drives(shipped_data)
    sfam_training = sfam_training_drives(shipped_data)
    calibration = calibration_drives(shipped_data)
    cfam, sfam = CFAM, SFAM
    if args.train_monitors:
        cfam, sfam = models / "cfam.pt", models / "sfam.pt"
        recipe.train_cfam(training, cfam, recipe.CFAM_OPTIONS)
        recipe.train_sfam(sfam_training, sfam, recipe.SFAM_OPTIONS)
        for model in (cfam, sfam):
            recalibrate(model, calibration, model, echo=lambda line: None)
    regressor, motion = models / "regressor.pt", models / "motion.pt"
    train_regressor(training, regressor, RegressorOptions(quiet=True))
    train_motion(sfam_training, motion, MotionOptions())
    for model in (regressor, motion):  # the same calibration drives as the monitors
        recalibrate(model, calibration, model, echo=lambda line: None)
    print(f"set and baselines ready in {time.perf_counter() - started:.0f} s", file=sys.stderr)
    scratch = DATA / "evaluate-out"
    command = [
        "anomon-forensics",
        "evaluate",
        *(str(p.relative_to(ROOT)) for p in drives),
        "--cfam",
        str(cfam.relative_to(ROOT)),
        "--sfam",
        str(sfam.relative_to(ROOT)),
        "--regressor",
        str(regressor.relative_to(ROOT)),
        "--motion",
        str(motion.relative_to(ROOT)),
        "--out",
        os.path.relpath(scratch, ROOT),
    ]
    executable = Path(sys.executable).with_name("anomon-forensics")
    shutil.rmtree(scratch, ignore_errors=True)  # this bench's own last output
    result = subprocess.run(
        [str(executable), *command[1:]], cwd=ROOT, capture_output=True, text=True
    )
    if result.returncode != 0:
        raise SystemExit(f"evaluate failed: {result.stderr.strip()}")
    # evaluate writes only into a folder it owns; the results folder is refreshed from it.
    shutil.copytree(scratch, args.out, dirs_exist_ok=True)
    table = result.stdout
    print(table)
    minutes = (time.perf_counter() - started) / 60
    nominal = sum(1 for p in drives if p.name.startswith("nominal"))
    earlier = args.results.read_text() if args.results.is_file() else ""
    kept = text_after_tables(earlier)
    args.results.write_text(
        "# Evaluation\n\n"
        "Reproduce with `.venv/bin/python bench/evaluation.py` (it simulates the set, fits the "
        f"baselines and runs `anomon-forensics evaluate`; {minutes:.0f} minutes here).\n\n"
        f"Set: {nominal} nominal drives of 120 s (seeds {NOMINAL_SEEDS.start}-"
        f"{NOMINAL_SEEDS.stop - 1}) and {len(FAULT_SEEDS)} drives of 40 s for every fault "
        f"scenario (seeds {FAULT_SEEDS.start}-{FAULT_SEEDS.stop - 1}); monitors and baselines "
        "trained on other nominal drives (seeds 100-103; SFAM and image motion also on the "
        "dithered drives of seeds 110-113) and calibrated on others again (seeds 200-207). "
        "A fault counts as detected when an "
        "alarm goes off inside its window or within 0.5 s after it; latency from the fault's "
        "onset; frame AUROC of the fault-window frames against every nominal frame. "
        '"Own class" marks the faults a monitor (and its baseline) is meant to catch.\n\n'
        + table
        + END_OF_TABLES
        + kept
    )
    print(f"wrote {args.results} and {args.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
