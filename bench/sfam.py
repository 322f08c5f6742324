"""SFAM speed: DSSIM-curve frames per second (fast vs naive, M = 15) and training time.

    python bench/sfam.py [--frames 32] [--batch 8] [--rounds 9] [--default-malloc]

For the ``fast`` and ``paper`` presets with random weights: frames per second of DSSIM curves
over 15 candidates by the exact fast path (shared recurrent state, split gate convolutions)
and by the naive path (the whole model once per candidate), timed in alternating rounds of
one batch each: the ratio of their best rates, and the median and lowest ratio of a round.
Then the time of stage-1 training steps (batch 16, with the ranking hinge's second pass), as
seconds per 1,000 sequences.

Like the command line, it first tunes glibc's malloc to keep freed memory
(``anomon_forensics.allocator``); ``--default-malloc`` leaves the allocator as it is, to see
what that setting is worth (run both, the machine is shared).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np
import torch

from anomon_forensics.allocator import keep_freed_memory
from anomon_forensics.models.sfam import PredNet, SfamConfig, mean_error
from anomon_forensics.scoring.dssim import DssimScorer, naive_dssim_curves
from anomon_forensics.scoring.ssim import ssim, ssim_candidates


def paired(
    fast: Callable[[], object], naive: Callable[[], object], batch: int, rounds: int
) -> tuple[float, float, list[float]]:
    """Frames per second of the fast and the naive path, timed in alternating rounds (one
    batch each, after a warm-up) so that a disturbed stretch of this shared machine slows
    both: the best rate of each, and the ratio fast/naive of every round."""
    runs = (fast, naive)
    for run in runs:
        run()
    seconds: list[list[float]] = [[], []]
    for _ in range(rounds):
        for run, times in zip(runs, seconds, strict=True):
            start = time.perf_counter()
            run()
            times.append(time.perf_counter() - start)
    ratios = [n / f for f, n in zip(*seconds, strict=True)]
    return batch / min(seconds[0]), batch / min(seconds[1]), ratios


def rate(run: object, frames: int, batch: int, rounds: int = 3) -> float:
    """Frames per second of ``run`` (one batch per call): the best of ``rounds`` timings of
    ``frames // batch`` calls, after a warm-up (the machine is shared: the best is the
    least disturbed)."""
    run()  # warm-up
    calls = max(1, frames // batch)
    best = float("inf")
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(calls):
            run()
        best = min(best, time.perf_counter() - start)
    return calls * batch / best


@torch.inference_mode()
def fast_path_parts(
    scorer: DssimScorer, frames: torch.Tensor, actions: torch.Tensor, target: torch.Tensor, n: int
) -> str:
    """Where the fast path's time goes: milliseconds per frame of each part."""
    batch = frames.shape[0]
    state = scorer.observe(frames, actions)
    predicted = scorer.predictions(frames, actions)
    parts = {
        "observe": rate(lambda: scorer.observe(frames, actions), n, batch),
        "last pass": rate(lambda: scorer._last_pass(state), n, batch),
        "DSSIM": rate(lambda: ssim_candidates(predicted, target), n, batch),
    }
    return "       fast path per frame: " + ", ".join(
        f"{k} {1000 / v:.2f} ms" for k, v in parts.items()
    )


@torch.inference_mode()
def building_blocks(scorer: DssimScorer, batch: int) -> str:
    """Blocks of the fast path next to what they replace, same run: 2x2 max pooling by
    strided maxima vs ``F.max_pool2d`` (layer 0's targets); SSIM filtering by banded matrix
    products vs depthwise convolutions (15 candidates' statistics); adding the shared gate
    part to a phase's per-candidate gates from the phase-split copy vs through a stride-2
    view (layer 1); and layer 0's four phase convolutions as one over the bordered input vs
    four over copied windows."""
    import torch.nn.functional as F

    from anomon_forensics.models.sfam import max_pool2x2
    from anomon_forensics.scoring.dssim import split_phases
    from anomon_forensics.scoring.ssim import _blur, gaussian_window

    config, grid = scorer.model.config, scorer.grid.numel()
    pooled = torch.rand(batch, config.channels[1], config.height, config.width)
    stats = torch.rand(batch * grid, 9, config.height, config.width)
    window = gaussian_window()
    taps = window.numel()
    horizontal = window.reshape(1, 1, 1, taps).expand(9, 1, 1, taps)
    vertical = window.reshape(1, 1, taps, 1).expand(9, 1, taps, 1)

    def depthwise() -> torch.Tensor:
        return F.conv2d(F.conv2d(stats, horizontal, groups=9), vertical, groups=9)

    (h1, w1), units = config.size_at(1), config.channels[1]
    shared1 = torch.rand(batch, 4 * units, h1, w1)
    split1 = split_phases(shared1)
    gates = torch.rand(batch, grid, 4 * units, h1 // 2, w1 // 2)

    (h0, w0), units0 = config.size_at(0), config.channels[0]
    upper = torch.rand(batch * grid, units, h1 + 2, w1 + 2)
    shared0 = torch.rand(batch, 4, 4 * units0, h0 // 2, w0 // 2)
    phases = scorer.splits[0].down_phases
    assert phases is not None

    def windows() -> list[torch.Tensor]:
        out = []
        for phase, kernel in enumerate(phases):
            a, b = divmod(phase, 2)
            part = F.conv2d(upper[:, :, a : a + h1 + 1, b : b + w1 + 1], kernel)
            out.append(part.unflatten(0, (batch, -1)).add_(shared0[:, None, phase]))
        return out

    rates = {
        "max pooling": (
            rate(lambda: max_pool2x2(pooled), batch, batch),
            rate(lambda: F.max_pool2d(pooled, 2), batch, batch),
        ),
        "SSIM filtering": (
            rate(lambda: _blur(stats, window), batch, batch),
            rate(depthwise, batch, batch),
        ),
        "phase-split add": (
            rate(lambda: gates.add_(split1[:, None, 0]), batch, batch),
            rate(lambda: gates.add_(shared1[:, None, :, 0::2, 0::2]), batch, batch),
        ),
        "layer 0 in one convolution": (
            rate(lambda: list(scorer._phase_gates(0, upper, shared0)), batch, batch),
            rate(windows, batch, batch),
        ),
    }
    return "       blocks vs what they replace: " + ", ".join(
        f"{name} {new / old:.1f}x" for name, (new, old) in rates.items()
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=32)
    parser.add_argument("--batch", type=int, default=8)
    parser.add_argument("--rounds", type=int, default=9, help="Paired rounds (paper: half).")
    parser.add_argument("--default-malloc", action="store_true", help="Leave malloc untuned.")
    args = parser.parse_args()
    tuned = not args.default_malloc and keep_freed_memory()
    torch.manual_seed(0)
    print(
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU, malloc "
        + ("keeping freed memory (as the CLI)" if tuned else "as the system sets it")
    )
    grid = torch.linspace(-1, 1, 15)
    for preset in ("fast", "paper"):
        config = SfamConfig.preset(preset)
        model = PredNet(config).eval()
        frames = torch.rand(args.batch, 4, 3, config.height, config.width)
        actions = torch.rand(args.batch, 4) * 2 - 1
        target = torch.rand(args.batch, 3, config.height, config.width)
        scorer = DssimScorer(model, grid)
        fast, naive, ratios = paired(
            lambda s=scorer, f=frames, a=actions, t=target: s.curves(f, a, t),
            lambda m=model, f=frames, a=actions, t=target: naive_dssim_curves(m, f, a, grid, t),
            args.batch,
            args.rounds if preset == "fast" else max(3, args.rounds // 2),
        )
        print(
            f"{preset:>5} ({config.width}x{config.height}): fast {fast:7.1f} frames/s, naive "
            f"{naive:7.1f} frames/s, fast/naive {fast / naive:5.1f}x (per round: median "
            f"{np.median(ratios):.1f}x, lowest {min(ratios):.1f}x of {len(ratios)})"
        )
        if preset == "fast":
            print(fast_path_parts(scorer, frames, actions, target, args.frames))
            print(building_blocks(scorer, args.batch))
        model.train()
        optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
        batch = torch.rand(16, 4, 3, config.height, config.width)
        nxt, last = torch.rand(16, 3, config.height, config.width), batch[:, -1]
        acts = torch.rand(16, 5)
        steps = 6 if preset == "fast" else 2
        start = time.perf_counter()
        for _ in range(steps):
            state, errors = model.observe(batch, acts[:, :4])
            prediction = model.predict_frame(model.top_down(state, acts[:, 4])[0][0])
            wrong = model.predict_frame(model.top_down(state, -acts[:, 4])[0][0])
            match = ssim(prediction, nxt)
            hinge = torch.relu(0.05 * (2 * acts[:, 4]).abs() - (match - ssim(wrong, nxt)))
            loss = 0.1 * mean_error(errors) - match + 0.1 * ssim(prediction, last) + hinge
            optimiser.zero_grad()
            loss.mean().backward()
            optimiser.step()
        per_sequence = (time.perf_counter() - start) / (steps * 16)
        print(
            f"{'':>5}  training: {1000 * per_sequence:6.1f} s per 1,000 sequences "
            f"({1 / per_sequence:.1f} sequences/s, batch 16)"
        )


if __name__ == "__main__":
    main()
