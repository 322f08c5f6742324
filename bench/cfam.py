"""CFAM speed: energy curves and training steps, each fast path against its naive one.

    python bench/cfam.py [--frames 256] [--train-rounds 6] [--train-frames 5000]

On the paper's network (3x128x128 input) with random weights: frames per second of energy
curves at N = 15 and N = 101 by the exact fast path and by the naive per-candidate forward,
in the same run, and the ratio; the fast path also on the channels-last view of decoded
frames that ``analyze`` hands it. Then training steps (batch 64, D and G, contrastive term
on): the shared-tower step of ``CfamTrainer.train_step`` on the plain ``(B, 3, S, S)`` batch
it trains on, the same step on a channels-last batch (how training ran before), and
``naive_train_step`` (one discriminator pass per command), interleaved over
``--train-rounds`` rounds of 4 steps each, and the ratios, after the time of the input's
training-mode batch norm on each layout; then the wall time of one epoch over
``--train-frames`` frames.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from anomon_forensics.models.cfam import CfamConfig, Discriminator
from anomon_forensics.scoring.energy import EnergyScorer, naive_energy_curves
from anomon_forensics.train.cfam import CfamTrainer, CfamTrainOptions, naive_train_step
from anomon_forensics.train.data import FrameSet
from anomon_forensics.train.progress import TrainingProgress


def frames_per_second(
    run: object, frames: int, batch: int, layout: torch.memory_format = torch.contiguous_format
) -> float:
    images = torch.rand(batch, 3, 128, 128).contiguous(memory_format=layout)
    run(images)  # warm-up
    start = time.perf_counter()
    for _ in range(frames // batch):
        run(images)
    return (frames // batch) * batch / (time.perf_counter() - start)


def batch_norm_ms(layout: torch.memory_format, rounds: int = 20) -> float:
    """Milliseconds of one training-mode batch norm over the input's 3 channels (batch 64,
    128x128) in ``layout``, the best of ``rounds`` after a warm-up."""
    norm = torch.nn.BatchNorm2d(3).train()
    images = torch.rand(64, 3, 128, 128).contiguous(memory_format=layout)
    norm(images)
    best = float("inf")
    for _ in range(rounds):
        start = time.perf_counter()
        norm(images)
        best = min(best, time.perf_counter() - start)
    return best * 1e3


def synthetic_frames(count: int) -> FrameSet:
    rng = np.random.default_rng(0)
    return FrameSet(
        images=rng.integers(0, 255, (count, 128, 128, 3), dtype=np.uint8),
        camera_detail=rng.uniform(5.0, 10.0, count),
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
    parser.add_argument("--train-rounds", type=int, default=6)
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
        viewed = frames_per_second(scorer.curves, args.frames, args.batch, torch.channels_last)
        print(
            f"N={n:>4}: fast {fast:8.1f} frames/s, naive {naive:8.1f} frames/s, "
            f"fast/naive {fast / naive:6.1f}x; fast on channels-last frames {viewed:8.1f} "
            f"frames/s ({viewed / fast:.2f}x)"
        )
    plain, viewed = batch_norm_ms(torch.contiguous_format), batch_norm_ms(torch.channels_last)
    print(
        f"training-mode batch norm of the input (64x3x128x128): plain {plain:.2f} ms, "
        f"channels-last {viewed:.2f} ms ({viewed / plain:.1f}x)"
    )
    frames = synthetic_frames(args.train_frames + 64)
    frames.held_back[-64:] = True
    trainer = CfamTrainer(frames, CfamTrainOptions(epochs=1, quiet=True))
    steps = {
        "shared tower": trainer.train_step,
        "channels-last": lambda u, x: trainer.train_step(
            u, x.contiguous(memory_format=torch.channels_last)
        ),
        "naive": lambda u, x: naive_train_step(trainer, u, x),
    }
    seconds_of = dict.fromkeys(steps, 0.0)
    rng = np.random.default_rng(1)
    for round_ in range(args.train_rounds + 1):  # the first round warms up
        for name, step in steps.items():
            batches = [trainer._batch(rng.choice(trainer.train_index, 64), True) for _ in range(4)]
            start = time.perf_counter()
            for u, x in batches:
                step(u, x)
            if round_:
                seconds_of[name] += time.perf_counter() - start
    count = 4 * args.train_rounds
    for name, seconds in seconds_of.items():
        print(f"training step, {name:>13}: {seconds / count * 1e3:7.1f} ms ({count} steps)")
    fast = seconds_of["shared tower"]
    print(f"shared tower / naive: {seconds_of['naive'] / fast:.2f}x faster")
    print(f"plain batch / channels-last batch: {seconds_of['channels-last'] / fast:.2f}x faster")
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
