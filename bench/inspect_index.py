"""``inspect`` from the container's index against a full scan of the messages.

    python bench/inspect_index.py [--seconds 120] [--repeats 3]

Simulates one drive (MCAP, and the same as a ROS 1 bag), then times ``inspect_log`` from
the index and with ``scan=True`` alternately in the same run, and prints the best time of
each and their ratio. Both must report the same topics, counts and spans.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from anomon_forensics.inspection import inspect_log
from anomon_forensics.simulate import SimConfig, simulate


def best_of(path: Path, scan: bool, repeats: int) -> tuple[float, list[object]]:
    times, topics = [], []
    for _ in range(repeats):
        started = time.perf_counter()
        report = inspect_log(path, scan=scan)
        times.append(time.perf_counter() - started)
        topics = report.as_dict()["topics"]
    return min(times), topics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    work = Path(tempfile.mkdtemp(prefix="anomon-inspect-"))
    for fmt, name in (("mcap", "drive.mcap"), ("ros1", "drive.bag")):
        log = work / name
        simulate(log, SimConfig(seconds=args.seconds, seed=3), fmt)
        size = log.stat().st_size / 1e6
        indexed, fast = best_of(log, False, args.repeats)
        scanned, slow = best_of(log, True, args.repeats)
        assert fast == slow, "the index and the scan disagree"
        print(
            f"{fmt} ({size:.1f} MB, {args.seconds:g} s): index {indexed * 1e3:.1f} ms, "
            f"scan {scanned * 1e3:.1f} ms, index {scanned / indexed:.1f}x faster"
        )


if __name__ == "__main__":
    main()
