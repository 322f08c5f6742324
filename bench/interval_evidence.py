"""SFAM's CUSUM evidence at the rate ``calibrate`` fits it at, against the rate an analysis
with CFAM beside it scores at.

    python bench/interval_evidence.py

``calibrate`` scores SFAM alone, at its own frame interval (5 Hz for the shipped monitor),
and fits the CUSUM's level there. Beside CFAM, an analysis reads the log at CFAM's finer
interval (20 Hz) and SFAM scores every frame; the rule then adds a quarter of the evidence a
frame (``TriggerRule.at_interval``), the same evidence a second. This bench scores the
default car's 10 nominal evaluation drives of ``bench/evaluation.py`` both ways (cached with
``bench/calibration_replay.py``'s caches, under ``bench/_data/replay/shipped/``), applies the
shipped SFAM's calibrated CUSUM rule at each rate, and prints per rate: how often per hour
the evidence reaches a quarter, a half and all of the alarm level, and its highest value.
Fewer or lower excursions at 20 Hz would mean that the level fitted at 5 Hz expects more
false alarms than an analysis with both monitors raises.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import calibration_replay
from evaluation import evaluation_set

from anomon_forensics.detection.calibrate import stored_rule
from anomon_forensics.evaluation.metrics import alarm_onsets
from anomon_forensics.models.checkpoint import load_model
from anomon_forensics.monitors import from_record
from anomon_forensics.shipped import CFAM, SFAM

FOLDER = calibration_replay.CACHE / "shipped"
SHARES = (0.25, 0.5, 1.0)


def nominal_drives(together: bool) -> list[calibration_replay.Drive]:
    """SFAM's scores of the nominal evaluation drives, alone or beside CFAM (scored here
    where not cached yet)."""
    logs = [log for log in evaluation_set() if log.name.startswith("nominal")]
    kinds = {"cfam": CFAM, "sfam": SFAM} if together else {"sfam": SFAM}
    folder = FOLDER / ("evaluation" if together else "evaluation-sfam-alone")
    loaded: dict[str, object] = {}
    out = []
    for log in logs:
        caches = {k: folder / k / f"{log.stem}.npz" for k in kinds}
        if not all(c.is_file() for c in caches.values()):
            if not loaded:
                loaded = {k: from_record(load_model(p, (k,)), "cpu", p) for k, p in kinds.items()}
            for name, drive in calibration_replay.score_log(log, loaded, tuple(kinds)).items():
                calibration_replay.save_cached(caches[name], drive)
        out.append(calibration_replay.load_cached(caches["sfam"]))
    return out


def main() -> None:
    record = load_model(SFAM, ("sfam",))
    rule = stored_rule(record, "deviation", "cusum")
    assert rule is not None
    print(f"shipped SFAM: {rule.describe()}, calibrated at {rule.interval_ns / 1e6:.0f} ms")
    for together in (False, True):
        drives = nominal_drives(together)
        hours = sum(float(d.stamp_ns[-1] - d.stamp_ns[0]) / 3.6e12 for d in drives)
        interval = int(np.median([d.interval_ns for d in drives]))
        applied = rule.at_interval(interval)
        counts = dict.fromkeys(SHARES, 0)
        highest = 0.0
        for drive in drives:
            evidence = applied.statistic(drive.deviation)
            highest = max(highest, float(np.nanmax(evidence)))
            for share in SHARES:
                counts[share] += alarm_onsets(evidence >= share * rule.level)
        label = "beside CFAM" if together else "alone       "
        reach = ", ".join(
            f"{share:g} of the level {counts[share] / hours:5.1f}/h" for share in SHARES
        )
        print(
            f"SFAM {label} ({interval / 1e6:3.0f} ms, {hours * 60:.0f} min): {reach}; "
            f"highest evidence {highest / rule.level:.2f} of the level",
            flush=True,
        )


if __name__ == "__main__":
    main()
