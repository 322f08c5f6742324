"""Render docs/scenarios.png: frames across the fault window of every scenario.

    python docs/make_scenario_strip.py

Each row is one scenario (seed 3, 30 s drive): one frame 0.5 s before the fault, four frames
across its 2 s window, and one frame 1 s after it. Nominal shows the same times as late-right.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np

from anomon_forensics import open_drive
from anomon_forensics.simulate import SCENARIOS, SimConfig, simulate

OFFSETS = (-10, 0, 13, 26, 39, 60)  # frames from fault onset, at 20 Hz


def strip_row(path: Path, onset: int) -> np.ndarray:
    wanted = [onset + k for k in OFFSETS]
    found: dict[int, np.ndarray] = {}
    with open_drive(path) as drive:
        for batch in drive.batches(size=(160, 120), batch_size=64):
            for index, image in zip(batch.index.tolist(), batch.images, strict=True):
                if index in wanted:
                    found[index] = image
    return np.hstack([found[i] for i in wanted])


def main() -> None:
    rows = []
    onset_of_nominal = 0
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in SCENARIOS:
            path = Path(tmp) / f"{scenario}.mcap"
            truth = simulate(path, SimConfig(scenario=scenario, seconds=30, seed=3))
            stamps = np.asarray(truth["frames"]["stamp_ns"])
            if truth["fault_intervals"]:
                onset = int(np.searchsorted(stamps, truth["fault_intervals"][0]["start_ns"]))
            else:
                onset = 280
            onset_of_nominal = onset_of_nominal or onset
            row = strip_row(path, onset)
            label = np.full((120, 130, 3), 255, np.uint8)
            cv2.putText(
                label, scenario, (4, 64), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA
            )
            rows.append(np.hstack([label, row]))
    out = Path(__file__).resolve().parent / "scenarios.png"
    cv2.imwrite(str(out), cv2.cvtColor(np.vstack(rows), cv2.COLOR_RGB2BGR))
    print(out)


if __name__ == "__main__":
    main()
