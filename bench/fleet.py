"""A fleet of drives analysed one after the other and on a local Ray, in the same run.

    python bench/fleet.py [--drives 32] [--seconds 20] [--cpus N] [--one-thread]

Simulates (once, into ``bench/_data/fleet/``) ``--drives`` nominal and faulty drives of
``--seconds`` each, analyses them with the shipped CFAM and SFAM with ``analyze``'s default
executor (one log after the other in one process, torch using every core) and with
``--executor ray`` (one task per log, one CPU each, a Ray of ``--cpus`` CPUs started for the
run), checks that both runs wrote the same summaries, and prints both wall times and their
ratio (the speed-up; the ideal is about the number of cores, less Ray's start-up and the
parallelism torch already finds inside one process). ``--one-thread`` adds a third run, one
after the other with torch on one thread, as each Ray task runs (Ray gives a task of one CPU
one thread): its ratio to the Ray run is how the tasks themselves scale over the cores.

    python bench/fleet.py --drives 0 --long-log 240 [--slice-seconds 30]

One long drive instead: analysed in one piece here, and on local Ray in time slices of
``--slice-seconds`` (one task each, joined), with the same check and ratio.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import torch

from anomon_forensics.fleet.ray_executor import RayOptions, ray_executor
from anomon_forensics.pipeline import Executor, analyze_logs
from anomon_forensics.shipped import CFAM, SFAM
from anomon_forensics.simulate import SimConfig, simulate

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "_data" / "fleet"
SCENARIOS = ("nominal", "late-right", "actuator-stuck", "frozen-camera")


def fleet(count: int, seconds: float) -> list[Path]:
    DATA.mkdir(parents=True, exist_ok=True)
    paths = []
    for number in range(count):
        scenario = SCENARIOS[number % len(SCENARIOS)]
        path = DATA / f"{scenario}-{number:03d}-{seconds:g}s.mcap"
        if not path.exists():
            simulate(path, SimConfig(scenario=scenario, seed=7000 + number, seconds=seconds))
        paths.append(path)
    return paths


def timed_run(
    logs: list[Path], out: Path, executor: Executor | None = None, slice_s: float | None = None
) -> tuple[float, list[dict[str, Any]]]:
    shutil.rmtree(out, ignore_errors=True)
    started = time.perf_counter()
    results = analyze_logs(
        logs,
        out,
        CFAM,
        SFAM,
        echo=lambda line: None,
        live=False,
        executor=executor,
        slice_s=slice_s,
    )
    return time.perf_counter() - started, [r.as_record() for r in results]


def _analyse_share(logs: list[Path], out: Path) -> float:
    """One plain process's share of the fleet, torch on one thread (as a Ray task of one CPU)."""
    torch.set_num_threads(1)
    return timed_run(logs, out)[0]


def process_run(logs: list[Path], out: Path, processes: int) -> float:
    """Wall time of ``processes`` plain processes analysing ``logs`` in equal shares at once,
    started fresh (spawned, as Ray starts its workers), so that their start-up counts too."""
    shares = [logs[start::processes] for start in range(processes)]
    started = time.perf_counter()
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(processes, mp_context=context) as pool:
        list(pool.map(_analyse_share, shares, [out / f"share{n}" for n in range(processes)]))
    return time.perf_counter() - started


def long_log(seconds: float, slice_s: float, cpus: int) -> None:
    """One long drive in one piece here, and in slices on a local Ray."""
    DATA.mkdir(parents=True, exist_ok=True)
    log = DATA / f"long-{seconds:g}s.mcap"
    if not log.exists():
        simulate(log, SimConfig(scenario="late-right", seed=7999, seconds=seconds))
    frames = seconds * 20
    out = DATA / "reports-long"
    whole, here = timed_run([log], out / "whole")
    executor = ray_executor(RayOptions(local_cpus=cpus))
    sliced, there = timed_run([log], out / "sliced", executor, slice_s)
    same = here == there
    print(f"one drive of {seconds:g} s ({frames:.0f} frames), {cpus} CPUs")
    print(f"in one piece (one process):     {whole:.1f} s ({frames / whole:.0f} frames/s)")
    print(
        f"local Ray, {slice_s:g} s slices a task: {sliced:.1f} s ({frames / sliced:.0f} frames/s)"
    )
    print(f"speed-up: {whole / sliced:.2f}x (cores: {cpus}); summaries identical: {same}")
    if not same:
        raise SystemExit("the sliced run's summary differs from the one-piece run's")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--cpus", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--one-thread", action="store_true", help="add a one-thread run")
    parser.add_argument(
        "--processes", action="store_true", help="add plain processes, one thread each"
    )
    parser.add_argument("--long-log", type=float, default=0.0, help="one drive this long (s)")
    parser.add_argument("--slice-seconds", type=float, default=30.0)
    args = parser.parse_args()
    if args.long_log > 0:
        long_log(args.long_log, args.slice_seconds, args.cpus)
    if args.drives <= 0:
        return
    logs = fleet(args.drives, args.seconds)
    frames = len(logs) * args.seconds * 20  # the default vehicle's 20 Hz camera
    out = DATA / "reports"
    sequential, local = timed_run(logs, out / "sequential")
    executor = ray_executor(RayOptions(local_cpus=args.cpus))
    on_ray, remote = timed_run(logs, out / "ray", executor)
    same = local == remote
    fleet_json = json.loads((out / "ray" / "fleet.json").read_text())
    print(f"{len(logs)} drives of {args.seconds:g} s ({frames:.0f} frames), {args.cpus} CPUs")
    print(f"sequential (one process): {sequential:.1f} s ({frames / sequential:.0f} frames/s)")
    print(f"local Ray, 1 CPU a task:  {on_ray:.1f} s ({frames / on_ray:.0f} frames/s)")
    print(f"speed-up: {sequential / on_ray:.2f}x (cores: {args.cpus})")
    if args.one_thread:
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        one_thread, single = timed_run(logs, out / "one-thread")
        torch.set_num_threads(threads)
        same = same and single == local
        print(f"sequential, one thread:   {one_thread:.1f} s ({frames / one_thread:.0f} frames/s)")
        print(f"Ray against one thread:   {one_thread / on_ray:.2f}x (cores: {args.cpus})")
        if args.processes:
            plain = process_run(logs, out / "processes", args.cpus)
            print(
                f"{args.cpus} plain processes:       {plain:.1f} s ({frames / plain:.0f} frames/s)"
            )
            print(f"processes against one thread: {one_thread / plain:.2f}x (the ceiling)")
            print(f"Ray against the processes:    {plain / on_ray:.2f}x")
    print(f"summaries identical: {same}; fleet verdicts: {fleet_json['verdicts']}")
    if not same:
        raise SystemExit("the Ray run's summaries differ from the sequential run's")


if __name__ == "__main__":
    main()
