"""Where a stuck wheel matters: the gap between the executed and the recorded command inside
the fault window, for the wheel sticking 4 m before a bend (``actuator-stuck`` now) and 12 m
into it (where it was placed before, and where it mostly held what the controller wanted).

    python bench/stuck_wheel.py [--seeds 600 601 602 603 604]

Simulates 40 s ``actuator-stuck`` drives at 64x48 (into a temporary folder) for both
placements and prints, per seed, the median and largest |executed - recorded| in the window.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

import anomon_forensics.simulate.scenarios as scenarios
from anomon_forensics.simulate import SimConfig, simulate

PLACEMENTS = {"4 m before the bend": scenarios.BEND_ENTRY_LEAD_M, "12 m into the bend": 12.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[600, 601, 602, 603, 604])
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        for name, lead in PLACEMENTS.items():
            scenarios.BEND_ENTRY_LEAD_M = lead
            gaps = []
            for seed in args.seeds:
                config = SimConfig(
                    scenario="actuator-stuck", seed=seed, seconds=40.0, width=64, height=48
                )
                frames = simulate(Path(folder) / f"{seed}_{lead:g}.mcap", config)["frames"]
                window = np.array(frames["fault_kind"]) == "actuator-stuck"
                gap = np.abs(np.array(frames["executed"]) - np.array(frames["recorded"]))[window]
                gaps.append(f"{np.median(gap):.3f}/{gap.max():.3f}")
            print(f"{name:>20}: median/largest |executed - recorded| per seed: {', '.join(gaps)}")


if __name__ == "__main__":
    main()
