"""Alarms on a vehicle standing still, with and without leaving its stands unjudged.

    python bench/standing.py [--vehicles shipped van sedan] [--drives 4] [--seconds 60]
        [--stop-s 15]

For each vehicle (``shipped``: the shipped monitors, the demo's, on the default vehicle; any
other: the models ``bench/generalisation.py`` trained for that variant, skipped where it has
not run), simulates
``--drives`` nominal drives (seeds 5000 on, used by no other bench) in which the vehicle brakes
to a stand of ``--stop-s`` seconds around the drive's middle and drives on, as at a junction.
Each drive is analysed twice in this run, as ``analyze`` does: once as the tool reads it (the
speed in the steering message marks the stand, whose frames no monitor judges) and once with
the speed ignored (the analysis before the stand was read). Prints per vehicle and way: the
incidents that overlap a stand, by channel, those elsewhere in the drives, and whether those
elsewhere are the same both ways.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from anomon_forensics import align  # noqa: E402
from anomon_forensics.analysis import AnalyzeOptions  # noqa: E402
from anomon_forensics.monitors import load_monitor  # noqa: E402
from anomon_forensics.pipeline import analyze_drive  # noqa: E402
from anomon_forensics.simulate import SimConfig, simulate  # noqa: E402

DATA = ROOT / "bench" / "_data" / "standing"
SHIPPED = ROOT / "anomon_forensics" / "shipped"
GENERALISATION = ROOT / "bench" / "_data" / "generalisation"
FIRST_SEED = 5000


def models(vehicle: str) -> tuple[Path, Path] | None:
    folder = SHIPPED if vehicle == "shipped" else GENERALISATION / vehicle / "models"
    cfam, sfam = folder / "cfam.pt", folder / "sfam.pt"
    return (cfam, sfam) if cfam.is_file() and sfam.is_file() else None


@contextmanager
def speed_ignored() -> Iterator[None]:
    """Analyses inside read no speed from any log: nothing stands still."""
    kept = align.is_speed
    align.is_speed = lambda values: False  # type: ignore[assignment]
    try:
        yield
    finally:
        align.is_speed = kept  # type: ignore[assignment]


def incidents(path: Path, cfam: object, sfam: object) -> list[tuple[float, float, str]]:
    analysis = analyze_drive(path, cfam, sfam, AnalyzeOptions())  # type: ignore[arg-type]
    return [(i.start_s, i.end_s, "+".join(i.monitors)) for i in analysis.incidents]


def stand_s(path: Path) -> tuple[float, float]:
    """The first and last second of the drive at which the vehicle stood (its truth)."""
    import json

    truth = json.loads(path.with_name(path.name + ".truth.json").read_text())
    frames = truth["frames"]
    stamps = np.asarray(frames["stamp_ns"], dtype=np.int64)
    standing = np.asarray(frames["speed_m_s"]) < align.STANDING_M_S
    t = (stamps - stamps[0]) / 1e9
    return float(t[standing][0]), float(t[standing][-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicles", nargs="+", default=["shipped", "van", "sedan"])
    parser.add_argument("--drives", type=int, default=4)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--stop-s", type=float, default=15.0)
    args = parser.parse_args()
    print(
        "| vehicle | stands read | drives | stand (s) | incidents overlapping a stand "
        "| incidents elsewhere | elsewhere the same both ways |"
    )
    print("|---|---|---|---|---|---|---|")
    for vehicle in args.vehicles:
        found = models(vehicle)
        if found is None:
            print(f"| {vehicle} | - | no models: run bench/generalisation.py first |", flush=True)
            continue
        cfam, sfam = (
            load_monitor(p, kind) for p, kind in zip(found, ("cfam", "sfam"), strict=True)
        )
        folder = DATA / vehicle
        folder.mkdir(parents=True, exist_ok=True)
        drives = []
        for seed in range(FIRST_SEED, FIRST_SEED + args.drives):
            path = folder / f"stop{seed}.mcap"
            if not path.exists():
                simulated = "sedan" if vehicle == "shipped" else vehicle
                config = SimConfig(
                    seconds=args.seconds, seed=seed, stop_s=args.stop_s, vehicle=simulated
                )
                simulate(path, config)
            drives.append(path)
        elsewhere: dict[bool, list[tuple[str, float, float, str]]] = {}
        for read in (False, True):
            overlapping: Counter[str] = Counter()
            elsewhere[read] = []
            for path in drives:
                first, last = stand_s(path)
                if read:
                    found_incidents = incidents(path, cfam, sfam)
                else:
                    with speed_ignored():
                        found_incidents = incidents(path, cfam, sfam)
                for start, end, channels in found_incidents:
                    if start <= last and end >= first:
                        overlapping[channels] += 1
                    else:
                        elsewhere[read].append(
                            (path.name, round(start, 2), round(end, 2), channels)
                        )
            same = "-" if not read else ("yes" if elsewhere[True] == elsewhere[False] else "no")
            over = ", ".join(f"{n} {c}" for c, n in sorted(overlapping.items())) or "0"
            print(
                f"| {vehicle} | {'yes' if read else 'no (before)'} | {len(drives)} "
                f"| {args.stop_s:g} | {over} | {len(elsewhere[read])} | {same} |",
                flush=True,
            )
        for name, start, end, channels in elsewhere[True]:
            print(f"  elsewhere: {vehicle} {name} {start}-{end} s {channels}")


if __name__ == "__main__":
    main()
