"""End-to-end benchmark: a 10-minute simulated drive through ``analyze`` with both monitors.

    python bench/analyze.py [--minutes 10] [--cfam M] [--sfam M]

Prints the wall time, frames per second and how the time splits between decoding, CFAM, SFAM
and the report; and, measured in the same run on the same drive, each stage alone (a
decode-only pass; CFAM and SFAM scoring of 1,024 frames already in memory). From those it
prints the rate the stages allow together, 1 / sum(1 / rate), and the end-to-end share of it.

Against the machine's limit: each network's floating-point operations per frame are counted
by ``torch.utils.flop_counter`` on one batch of its scoring, and this machine's peak is
measured in the same run by a matmul and a convolution microbenchmark (float32, every core
torch uses). Printed per network: GFLOP/s reached, the share of the convolution peak, and the
time a frame would take at that peak (the FLOP floor) against the time it takes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from anomon_forensics.allocator import keep_freed_memory
from anomon_forensics.analysis import AnalyzeOptions
from anomon_forensics.drive import open_drive
from anomon_forensics.hashing import path_sha256
from anomon_forensics.pipeline import analyze_drive, describe_source
from anomon_forensics.report.render import write_report
from anomon_forensics.scoring.drive_pass import sfam_stride
from anomon_forensics.scoring.dssim import SfamMonitor
from anomon_forensics.scoring.energy import CfamMonitor
from anomon_forensics.shipped import CFAM, SFAM
from anomon_forensics.simulate import SimConfig, simulate

DATA = Path(__file__).parent / "_data"


def _best_seconds(run: object, repeats: int = 5) -> float:
    """The fastest of ``repeats`` timed calls (after one warm-up): the machine's best."""
    assert callable(run)
    run()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - start)
    return best


def peak_gflops() -> dict[str, float]:
    """This machine's float32 GFLOP/s on a 1024x1024 matmul and on a 3x3 convolution of
    the size the monitors' towers run (64 images, 32 to 32 channels, 64x64)."""
    a, b = torch.randn(1024, 1024), torch.randn(1024, 1024)
    matmul = 2 * 1024**3 / _best_seconds(lambda: torch.mm(a, b)) / 1e9
    x, w = torch.randn(64, 32, 64, 64), torch.randn(32, 32, 3, 3)
    flops = 2 * 64 * 32 * 64 * 64 * 32 * 9
    conv = flops / _best_seconds(lambda: torch.nn.functional.conv2d(x, w, padding=1)) / 1e9
    return {"matmul": matmul, "conv": conv}


def counted_flops(run: object) -> int:
    """Floating-point operations of one call of ``run`` (counted, not timed)."""
    assert callable(run)
    with FlopCounterMode(display=False) as counter:
        run()
    return int(counter.get_total_flops())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--cfam", type=Path, default=CFAM)
    parser.add_argument("--sfam", type=Path, default=SFAM)
    args = parser.parse_args()
    keep_freed_memory()  # as the command line does
    DATA.mkdir(exist_ok=True)
    log = DATA / f"analyze_{args.minutes:g}min.mcap"
    if not log.exists():
        simulate(
            log, SimConfig(scenario="late-right+actuator-stuck", seconds=60 * args.minutes, seed=9)
        )
    cfam, sfam = CfamMonitor.load(args.cfam), SfamMonitor.load(args.sfam)

    start = time.perf_counter()
    analysis = analyze_drive(log, cfam, sfam, AnalyzeOptions(), evidence=True)
    analysed = time.perf_counter() - start
    # Scoring: the whole analysis but the incidents' evidence (which the report shows).
    gathered = analysis.timings.get("evidence", 0.0)
    scored = analysed - gathered
    models = {
        name: {"path": str(path), "sha256": path_sha256(path)}
        for name, path in (("cfam", args.cfam), ("sfam", args.sfam))
    }
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        write_report(analysis, Path(tmp) / "report", describe_source(log), models, "bench")
        report = time.perf_counter() - start
    frames = len(analysis.plan)
    total = scored + gathered + report
    split = {**analysis.timings, "report": report}
    print(
        f"drive: {args.minutes:g} min, {frames} frames; analyze wall time {total:.1f} s, "
        f"{frames / total:.1f} frames/s end to end"
    )
    print("split: " + ", ".join(f"{k} {v:.1f} s ({v / total:.0%})" for k, v in split.items()))

    # Each stage alone, on the same drive.
    with open_drive(log) as drive:
        start = time.perf_counter()
        kept_cfam, kept_sfam, kept_u = [], [], []
        for batch in drive.batches(cfam.image_size, 64, also=[sfam.image_size]):
            if sum(len(b) for b in kept_cfam) < 1024:
                kept_cfam.append(batch.images)
                kept_sfam.append(batch.extra[sfam.image_size])
                kept_u.append(batch.steering)
        decode_rate = frames / (time.perf_counter() - start)
    images = np.concatenate(kept_cfam)[:1024]
    small = np.concatenate(kept_sfam)[:1024]
    steering = np.concatenate(kept_u)[:1024]
    start = time.perf_counter()
    for i in range(0, 1024, 64):
        cfam.score(images[i : i + 64], steering[i : i + 64])
    cfam_rate = 1024 / (time.perf_counter() - start)
    stride = sfam_stride(cfam, sfam)
    offsets = np.arange(-4, 1) * stride
    ends = np.arange(-offsets[0], 1024)
    start = time.perf_counter()
    for i in range(0, ends.size, 64):
        chunk = ends[i : i + 64, None] + offsets[None, :]
        sfam.score(
            small[chunk[:, :4]], steering[chunk[:, :4]], small[chunk[:, 4]], steering[chunk[:, 4]]
        )
    sfam_rate = ends.size / (time.perf_counter() - start)
    chunk = ends[:64, None] + offsets[None, :]
    per_frame = {
        "CFAM": counted_flops(lambda: cfam.score(images[:64], steering[:64])) / 64,
        "SFAM": counted_flops(
            lambda: sfam.score(
                small[chunk[:, :4]],
                steering[chunk[:, :4]],
                small[chunk[:, 4]],
                steering[chunk[:, 4]],
            )
        )
        / 64,
    }
    peak = peak_gflops()
    print(
        f"peak here: matmul {peak['matmul']:.1f} GFLOP/s, convolution {peak['conv']:.1f} GFLOP/s "
        f"({torch.get_num_threads()} threads)"
    )
    for name, rate in (("CFAM", cfam_rate), ("SFAM", sfam_rate)):
        flops = per_frame[name]
        reached = flops * rate / 1e9
        floor_s = flops / (peak["conv"] * 1e9)
        print(
            f"{name}: {flops / 1e6:.1f} MFLOP a frame, {reached:.1f} GFLOP/s = "
            f"{reached / peak['conv']:.0%} of the convolution peak; a frame takes "
            f"{1e3 / rate:.2f} ms against a FLOP floor of {floor_s * 1e3:.2f} ms "
            f"({1 / rate / floor_s:.1f}x)"
        )
    allowed = 1 / (1 / decode_rate + 1 / cfam_rate + 1 / sfam_rate)
    print(
        f"stages alone: decode {decode_rate:.1f}, CFAM {cfam_rate:.1f}, SFAM {sfam_rate:.1f} "
        f"frames/s; together they allow {allowed:.1f} frames/s"
    )
    print(
        f"end to end (scoring only) {frames / scored:.1f} frames/s = "
        f"{frames / scored / allowed:.0%} of what the stages allow; with the report "
        f"{frames / total / allowed:.0%}"
    )


if __name__ == "__main__":
    main()
