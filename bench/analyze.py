"""End-to-end benchmark: a 10-minute simulated drive through ``analyze`` with both monitors.

    python bench/analyze.py [--minutes 10] [--cfam M] [--sfam M]

Prints the wall time, frames per second and how the time splits between decoding, CFAM, SFAM
and the report; and, measured in the same run on the same drive, each stage alone (a
decode-only pass; CFAM and SFAM scoring of 1,024 frames already in memory). From those it
prints the rate the stages allow together, 1 / sum(1 / rate), and the end-to-end share of it.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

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
