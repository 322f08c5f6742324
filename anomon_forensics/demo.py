"""``demo``: simulate drives, get monitors, analyse, write the report, all in one go.

Uses the monitors shipped in :mod:`anomon_forensics.shipped` (trained on simulated nominal
drives by ``scripts/train_shipped_models.py``); with ``train=True``, or when they are missing,
it trains small ones on the spot instead.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .evaluation.labels import read_truth
from .evaluation.table import GRACE_S
from .folders import claim_folder
from .pipeline import run_analysis
from .shipped import CFAM, SFAM
from .simulate import SimConfig, simulate

#: The demo's drives: one with a controller fault and a system fault, and a nominal one.
DRIVES = (
    ("incident.mcap", "late-right+actuator-stuck", 60.0, 5),
    ("nominal.mcap", "nominal", 40.0, 200),
)


def _train_on_the_spot(folder: Path, echo: Callable[[str], None]) -> tuple[Path, Path]:
    from .train.cfam import CfamTrainOptions, train_cfam
    from .train.sfam import SfamTrainOptions, train_sfam

    logs = []
    for seed in (100, 101):
        path = folder / f"train{seed}.mcap"
        if not path.exists():
            simulate(path, SimConfig(seed=seed, seconds=60))
        logs.append(path)
    echo("training small monitors on two simulated nominal drives")
    cfam, sfam = folder / "cfam.pt", folder / "sfam.pt"
    train_cfam(logs, cfam, CfamTrainOptions(preset="small", epochs=4))
    train_sfam(
        logs, sfam, SfamTrainOptions(preset="small", epochs=2, adversarial_epochs=0, stride=2)
    )
    return cfam, sfam


def run_demo(
    out: Path, train: bool = False, device: str = "cpu", echo: Callable[[str], None] = print
) -> list[dict[str, Any]]:
    out = claim_folder(Path(out), "demo")
    drives = out / "drives"
    drives.mkdir(parents=True, exist_ok=True)
    logs, truths = [], []
    for name, scenario, seconds, seed in DRIVES:
        path = drives / name
        if not path.exists():
            truth = simulate(path, SimConfig(scenario=scenario, seconds=seconds, seed=seed))
            faults = ", ".join(
                f"{f['kind']} at {f['start_s']:.1f}-{f['end_s']:.1f} s"
                for f in truth["fault_intervals"]
            )
            echo(f"simulated {path} ({scenario}{': ' + faults if faults else ''})")
        logs.append(path)
        truths.append(read_truth(path))
    if train or not (CFAM.is_file() and SFAM.is_file()):
        cfam, sfam = _train_on_the_spot(out / "models", echo)
    else:
        cfam, sfam = CFAM, SFAM
    summaries = run_analysis(
        logs,
        out / "report",
        cfam,
        sfam,
        device=device,
        command=f"anomon-forensics analyze {' '.join(str(p) for p in logs)} --out {out / 'report'}"
        f" --cfam {cfam} --sfam {sfam}",
        echo=echo,
    )
    for summary, truth in zip(summaries, truths, strict=True):
        for line in caught_or_missed(summary, truth):
            echo(line)
    echo(f"open {out / 'report' / 'index.html'} in a browser")
    return summaries


def caught_or_missed(summary: dict[str, Any], truth: dict[str, Any]) -> list[str]:
    """Per simulated fault, whether an incident of the channel meant to catch it overlaps its
    window (or the half second after it); per incident on no fault, a false alarm."""
    lines, explained = [], set()
    name = summary["input"]["name"]
    for fault in truth["fault_intervals"]:
        wanted = set(fault["monitors"])
        hits = [
            i
            for i in summary["incidents"]
            if i["start_s"] <= fault["end_s"] + GRACE_S
            and i["end_s"] >= fault["start_s"]
            and wanted & set(i["monitors"])
        ]
        explained |= {i["id"] for i in hits}
        where = f"{fault['kind']} at {fault['start_s']:.1f}-{fault['end_s']:.1f} s"
        channels = "/".join(sorted(wanted)).upper()
        if hits:
            first = min(hits, key=lambda i: i["start_s"])
            lines.append(
                f"{name}: caught {where} ({channels}, incident #{first['id']} from "
                f"{first['start_s']:.2f} s)"
            )
        else:
            lines.append(
                f"{name}: MISSED {where}: no {channels} alarm in its window; see Known limits "
                "in the README"
            )
    for incident in summary["incidents"]:
        if incident["id"] not in explained and not any(
            incident["start_s"] <= f["end_s"] + GRACE_S + 2.0 and incident["end_s"] >= f["start_s"]
            for f in truth["fault_intervals"]
        ):
            lines.append(
                f"{name}: false alarm #{incident['id']} at {incident['start_s']:.2f} s "
                f"({'+'.join(incident['monitors']).upper()})"
            )
    return lines
