"""CFAM speed: energy-curve frames per second (fast vs naive) and training time per epoch.

    python bench/cfam.py [--frames 256] [--train-frames 5000]

On the paper's network (3x128x128 input) with random weights: frames per second of energy
curves at N = 15 and N = 101 by the exact fast path and by the naive per-candidate forward,
in the same run, and the ratio. Then the wall time of one training epoch over
``--train-frames`` frames (batch 64, D and G steps) on this machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from anomon_forensics.models.cfam import CfamConfig, Discriminator
from anomon_forensics.scoring.energy import EnergyScorer, naive_energy_curves
from anomon_forensics.train.cfam import CfamTrainer, CfamTrainOptions
from anomon_forensics.train.data import FrameSet
from anomon_forensics.train.progress import TrainingProgress


def frames_per_second(run: object, frames: int, batch: int) -> float:
    images = torch.rand(batch, 3, 128, 128)
    run(images)  # warm-up
    start = time.perf_counter()
    for _ in range(frames // batch):
        run(images)
    return (frames // batch) * batch / (time.perf_counter() - start)


def synthetic_frames(count: int) -> FrameSet:
    rng = np.random.default_rng(0)
    return FrameSet(
        images=rng.integers(0, 255, (count, 128, 128, 3), dtype=np.uint8),
        steering=rng.uniform(-0.3, 0.3, count),
        steering_next=rng.uniform(-0.3, 0.3, count),
        stamp_ns=np.arange(count, dtype=np.int64) * 50_000_000,
        log_index=np.zeros(count, dtype=np.int64),
        held_back=np.arange(count) >= count,  # all frames train
        after_gap=np.zeros(count, dtype=bool),
        frame_interval_ns=50_000_000,
        logs=[],
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=256)
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--train-frames", type=int, default=5000)
    args = parser.parse_args()
    torch.manual_seed(0)
    model = Discriminator(CfamConfig()).eval()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU")
    for n in (15, 101):
        grid = torch.linspace(-1, 1, n)
        scorer = EnergyScorer(model, grid)
        fast = frames_per_second(scorer.curves, args.frames, args.batch)
        naive = frames_per_second(
            lambda x, g=grid: naive_energy_curves(model, x, g),
            max(args.batch, args.frames // 8),
            args.batch,
        )
        print(
            f"N={n:>4}: fast {fast:8.1f} frames/s, naive {naive:8.1f} frames/s, "
            f"fast/naive {fast / naive:6.1f}x"
        )
    frames = synthetic_frames(args.train_frames + 64)
    frames.held_back[-64:] = True
    trainer = CfamTrainer(frames, CfamTrainOptions(epochs=1, quiet=True))
    start = time.perf_counter()
    with TrainingProgress("cfam", 1, trainer.batches_per_epoch(), quiet=True) as bar:
        trainer.run_epoch(bar)
    seconds = time.perf_counter() - start
    print(
        f"training: {seconds:.1f} s per epoch of {args.train_frames} frames "
        f"({args.train_frames / seconds:.0f} frames/s, paper network, batch 64)"
    )


if __name__ == "__main__":
    main()
