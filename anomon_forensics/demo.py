"""``demo``: simulate drives, get monitors, analyse, write the report, all in one go.

Uses the monitors shipped in :mod:`anomon_forensics.shipped` (trained on simulated nominal
drives by ``scripts/train_shipped_models.py``); with ``train=True``, or when they are missing,
it trains small ones on the spot instead.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .errors import UsageError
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
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} exists and is not a folder")
    drives = out / "drives"
    drives.mkdir(parents=True, exist_ok=True)
    logs = []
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
    echo(f"open {out / 'report' / 'index.html'} in a browser")
    return summaries
