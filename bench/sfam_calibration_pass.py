"""SFAM training's last held-back pass: every held-back sequence, or only those calibration reads.

    python bench/sfam_calibration_pass.py [--variants compact shuttle sedan van] [--seconds 60]
        [--rounds 3]

After its epochs, ``train sfam`` scores DSSIM curves over the held-back part of its drives to
calibrate the monitor. Calibration reads one sequence in ``stride`` (the model's own interval,
about 0.2 s, as ``analyze`` scores a log with SFAM alone), so ``train sfam`` now scores only
those. For one simulated nominal drive of each variant (its camera's rate sets the stride;
the held-back part is the drive's last fifth) and the ``fast`` network with random weights,
both passes are timed in alternating rounds: the best seconds of each and their ratio. The
bench also prints the seconds of 100 training sequences, to place the pass in a training run
(``train sfam``'s defaults run 3,000 sequences an epoch).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from anomon_forensics.allocator import keep_freed_memory
from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.simulate.variants import VARIANTS
from anomon_forensics.train.data import load_frames
from anomon_forensics.train.progress import TrainingProgress
from anomon_forensics.train.sfam import STEP_S, SfamTrainer, SfamTrainOptions, step_frames


def best_seconds(runs: dict[str, object], rounds: int) -> dict[str, float]:
    """The best of ``rounds`` timings of each run, the runs alternating within each round."""
    best = dict.fromkeys(runs, float("inf"))
    for _ in range(rounds):
        for name, run in runs.items():
            start = time.perf_counter()
            run()  # type: ignore[operator]
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def measure(variant: str, seconds: float, rounds: int, folder: Path) -> str:
    path = folder / f"{variant}.mcap"
    simulate(path, SimConfig(seconds=seconds, seed=7, vehicle=variant))
    frames = load_frames([path], (64, 48))
    stride = step_frames(STEP_S, frames.frame_interval_ns)
    trainer = SfamTrainer(frames, SfamTrainOptions(stride=stride, quiet=True))
    chosen = trainer.calibration_ends()
    timed = best_seconds(
        {
            "every": trainer.held_back_curves,
            "at stride": lambda: trainer.held_back_curves(ends=chosen),
        },
        rounds,
    )
    with TrainingProgress("sfam", 1, 1, quiet=True) as bar:
        order = np.random.default_rng(0).permutation(trainer.train_ends)[:100]
        start = time.perf_counter()
        for first in range(0, order.size, 16):
            trainer.stage1_step(order[first : first + 16])
            bar.step({})
        training = time.perf_counter() - start
    hz = VARIANTS[variant].camera_hz
    return (
        f"| {variant} | {hz:g} | {stride} | {trainer.val_ends.size} | {chosen.size} "
        f"| {timed['every']:.1f} | {timed['at stride']:.1f} "
        f"| {timed['every'] / timed['at stride']:.2f}x | {training * 30:.0f} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["compact", "shuttle", "sedan", "van"])
    parser.add_argument("--seconds", type=float, default=60.0, help="The simulated drive's.")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    keep_freed_memory()
    print(
        f"one {args.seconds:g} s nominal drive per variant, last fifth held back; best of "
        f"{args.rounds} alternating rounds"
    )
    print(
        "| variant | camera (Hz) | stride | held-back sequences | at stride "
        "| every one (s) | at stride (s) | speed-up | an epoch's 3,000 training sequences (s) |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as folder:
        for variant in args.variants:
            print(measure(variant, args.seconds, args.rounds, Path(folder)), flush=True)


if __name__ == "__main__":
    main()
