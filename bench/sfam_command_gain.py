"""How soon SFAM's predictor starts to follow the command, by the start of its command weights.

    python bench/sfam_command_gain.py [--variant compact] [--gains 1 10 30] [--steps 564]

On the SFAM drives of ``bench/generalisation.py``'s variant (simulated there once, into
``bench/_data/generalisation/<variant>/``), one stage-1 run per ``train sfam --command-gain``
value, each at the command line's defaults otherwise (copy penalty 0.1, a step of about 0.2 s,
batch 16, seed 0) and with the same random batches. Every ``--every`` steps (47: a quarter of a
default 3,000-sequence epoch) it prints the held-back figures the trainer validates on: the
spread of the DSSIM curves across candidates (0 while the prediction ignores the command), the
median deviation (in units of the steering range; about 0.5 is chance) and the mean DSSIM
under the recorded command. Then, per gain, the first step whose spread reaches 0.01 and
whose median deviation is under 0.25 (the predictor follows the command), as a ratio to gain
1's in the same run.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from generalisation import DATA, drives  # noqa: E402

from anomon_forensics.allocator import keep_freed_memory  # noqa: E402
from anomon_forensics.models.sfam import SfamConfig  # noqa: E402
from anomon_forensics.train.data import load_frames  # noqa: E402
from anomon_forensics.train.sfam import STEP_S, SfamTrainer, SfamTrainOptions, step_frames  # noqa: E402

FOLLOWS_SPREAD, FOLLOWS_DEVIATION = 0.01, 0.25


def follows_at(gain: float, args: argparse.Namespace) -> int | None:
    """Run ``args.steps`` stage-1 steps at ``gain``, printing the held-back figures; the
    first checked step at which the predictor follows the command (None: not within)."""
    options = SfamTrainOptions(copy_penalty=0.1, command_gain=gain, quiet=True)
    logs = drives(DATA / args.variant, args.variant, 0.0, 0)["sfam"]
    config = SfamConfig.preset(options.preset)
    frames = load_frames(logs, (config.width, config.height), options.held_back_fraction)
    stride = step_frames(STEP_S, frames.frame_interval_ns)
    trainer = SfamTrainer(frames, replace(options, stride=stride))
    batches = np.random.default_rng(0)
    started, first = time.perf_counter(), None
    for step in range(1, args.steps + 1):
        trainer.stage1_step(batches.choice(trainer.train_ends, options.batch_size, False))
        if step % args.every:
            continue
        held = trainer.validate()
        spread, deviation = held["val_dssim_spread"], held["val_median_deviation"]
        if first is None and spread >= FOLLOWS_SPREAD and deviation < FOLLOWS_DEVIATION:
            first = step
        print(
            f"gain {gain:g} step {step:4d}: spread {spread:.4f}, median deviation "
            f"{deviation:.3f}, DSSIM {held['val_dssim']:.4f} "
            f"({time.perf_counter() - started:.0f} s)",
            flush=True,
        )
    return first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--variant", default="compact")
    parser.add_argument("--gains", type=float, nargs="+", default=[1.0, 10.0, 30.0])
    parser.add_argument("--steps", type=int, default=564)
    parser.add_argument("--every", type=int, default=47)
    args = parser.parse_args()
    keep_freed_memory()
    found = {gain: follows_at(gain, args) for gain in args.gains}
    plain = found.get(1.0)
    for gain, step in found.items():
        ratio = f", {step / plain:.2f}x gain 1's" if step and plain else ""
        where = f"step {step}" if step else f"not within {args.steps} steps"
        print(f"{args.variant}: gain {gain:g} follows the command from {where}{ratio}")


if __name__ == "__main__":
    main()
