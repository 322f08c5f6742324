"""Blank frames: how far the grey levels of nominal and blacked-out frames spread.

    python bench/blank_frames.py [--variants compact shuttle sedan van truck] [--every 3]

The sensor channel counts a frame whose grey standard deviation is under
``ingest.decode.BLANK_GREY_STD`` as blank (no detail at all, ``scene_detail``). This reads
every variant's nominal drives of ``bench/generalisation.py`` (calibration and unseen ones:
every ``--every``-th frame) and its ``blackout`` fault drives (every frame), and prints per
variant the nominal frames' lowest grey standard deviation and 0.1 % quantile, how many of
them are blank (a false blank would be a sensor alarm on a working camera), and the share of
the blackout windows' frames that are blank with their highest standard deviation; and, from
the variant's calibrated CFAM and SFAM, the score a blank frame gets in each sensor part
against the persistent score the part needs to alarm within a second. Written to
``bench/results/blank_frames.txt``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import torch

from anomon_forensics.detection.calibrate import stored_sensor_norm
from anomon_forensics.detection.sensor import DETAIL
from anomon_forensics.drive import open_drive
from anomon_forensics.ingest.decode import BLANK_GREY_STD, camera_grey, scene_detail

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "_data" / "generalisation"
RESULTS = ROOT / "bench" / "results" / "blank_frames.txt"


def grey_spread(log: Path, every: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every ``every``-th camera frame's ``(F,)`` grey standard deviation, whether
    :func:`scene_detail` calls it blank, and whether the truth puts it inside a fault."""
    truth = json.loads(Path(f"{log}.truth.json").read_text())
    faults = [(f["start_ns"], f["end_ns"]) for f in truth["fault_intervals"]]
    spread, blank, inside = [], [], []
    with open_drive(log) as drive:
        plan = drive.plan
        topic, msgtype = plan.selection.camera_topic, plan.selection.camera_type
        for count, message in enumerate(drive.reader.messages([topic])):
            if count % every:
                continue
            grey = camera_grey(drive.reader.decode(message), msgtype)
            spread.append(float(cv2.meanStdDev(grey)[1][0, 0]))
            blank.append(scene_detail(grey) == 0.0)
            stamp = message.log_time_ns
            inside.append(any(start <= stamp <= end for start, end in faults))
    return np.array(spread), np.array(blank), np.array(inside)


def blank_scores(models: Path) -> str:
    """Per sensor part: a blank frame's score (its detail feature's robust z-score) and the
    persistent score the part needs to alarm within a second."""
    parts = []
    for kind in ("cfam", "sfam"):
        path = models / f"{kind}.pt"
        record = torch.load(path, weights_only=True) if path.is_file() else {}
        norm = stored_sensor_norm(record)
        if norm is None or norm.centre.size <= DETAIL:
            continue
        # No curve: only the detail feature is scored.
        score = float(norm.score(np.full((1, 2), np.nan), 1, np.zeros(1))[0])
        detection = record["detection"]
        needs = detection["sensor"][detection["rule"]]["sensitivity"]
        parts.append(f"{kind} part: blank frame {score:.1f}, needs {needs:.1f}")
    return "; ".join(parts) or "no calibrated sensor parts"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--variants", nargs="+", default=["compact", "shuttle", "sedan", "van", "truck"]
    )
    parser.add_argument("--every", type=int, default=3)
    args = parser.parse_args()
    lines = [f"blank: grey standard deviation under {BLANK_GREY_STD}"]
    for vehicle in args.variants:
        folder = DATA / vehicle
        nominal = sorted(folder.glob("calibrate*.mcap")) + sorted(folder.glob("nominal*.mcap"))
        blackouts = sorted(folder.glob("blackout*.mcap"))
        if not nominal or not blackouts:
            print(f"{vehicle}: no drives under {folder}, skipped")
            continue
        spreads, blanks = [], []
        for log in nominal:
            spread, blank, _ = grey_spread(log, args.every)
            spreads.append(spread)
            blanks.append(blank)
        nominal_spread, nominal_blank = np.concatenate(spreads), np.concatenate(blanks)
        fault_spread, fault_blank = [], []
        for log in blackouts:
            spread, blank, inside = grey_spread(log, 1)
            fault_spread.append(spread[inside])
            fault_blank.append(blank[inside])
        window_spread, window_blank = np.concatenate(fault_spread), np.concatenate(fault_blank)
        minutes = 2 * len(nominal)
        line = (
            f"{vehicle}: nominal {minutes} min ({nominal_spread.size} frames): grey std lowest "
            f"{nominal_spread.min():.1f}, 0.1 % quantile {np.quantile(nominal_spread, 0.001):.1f}, "
            f"blank {int(nominal_blank.sum())}; blackout windows ({window_spread.size} frames): "
            f"blank {window_blank.mean():.3f}, grey std highest {window_spread.max():.2f}, "
            f"median {np.median(window_spread):.2f}; {blank_scores(folder / 'models')}"
        )
        print(line, flush=True)
        lines.append(line)
    RESULTS.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
