"""The test suite's wall time in one process and in two (pytest-xdist), in the same run.

    python bench/test_suite.py [pytest arguments, e.g. -m "not slow"]

Runs the suite as ``scripts/test.sh`` does, first with ``-n 0`` (one process, torch on every
core), then with ``-n 2 --dist loadfile`` (two processes, a test file each at a time, one torch
thread each, ``tests/conftest.py``); prints each wall time, its exit code and the ratio.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def wall_seconds(workers: str, extra: list[str]) -> tuple[float, int]:
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", workers]
    command += ["--dist", "loadfile", *extra]
    start = time.perf_counter()
    done = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    return time.perf_counter() - start, done.returncode


def main() -> None:
    extra = sys.argv[1:]
    times = {}
    for workers in ("0", "2"):
        seconds, code = wall_seconds(workers, extra)
        times[workers] = seconds
        print(f"-n {workers}: {seconds / 60:.2f} min (exit {code})", flush=True)
    print(f"two processes: {times['0'] / times['2']:.2f}x faster than one")


if __name__ == "__main__":
    main()
