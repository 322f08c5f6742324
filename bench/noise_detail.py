"""Pixel noise as the sensor channel's detail feature sees it, at the camera's size and at the
monitors' input sizes.

    python bench/noise_detail.py [--variants van compact shuttle sedan]

Reads the ``noise`` fault drives of ``bench/generalisation.py`` (``noise4000``, ``noise4001``
of each variant) and each variant's trained models (their input sizes), decodes every frame
at the camera's own size and at CFAM's and SFAM's input sizes (as ``analyze`` decodes them),
and prints per size the image detail (``scoring.images.image_detail``) of the frames before
the fault and of the noisy frames: the medians, the clean frames' 99th percentile and the
noisy median over it; the row ``sensor`` is the detail the sensor channel reads
(``Drive.batches(detail=True)``: the camera's frame in grey). Written to
``bench/results/noise_detail.txt``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from anomon_forensics.drive import open_drive
from anomon_forensics.scoring.images import image_detail

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "bench" / "_data" / "generalisation"
RESULTS = ROOT / "bench" / "results" / "noise_detail.txt"


def model_sizes(folder: Path) -> dict[str, tuple[int, int]]:
    """Each monitor's input ``(width, height)`` as its model file states it."""
    sizes = {}
    for kind in ("cfam", "sfam"):
        record = torch.load(folder / "models" / f"{kind}.pt", weights_only=True)
        width, height = record["image_size"]
        sizes[kind] = (int(width), int(height))
    return sizes


def details(log: Path, sizes: dict[str, tuple[int, int]]) -> dict[str, np.ndarray]:
    """Per size name: ``(F,)`` image detail of every frame, and ``in_fault`` ``(F,)``."""
    truth = json.loads(Path(f"{log}.truth.json").read_text())
    out: dict[str, list[np.ndarray]] = {name: [] for name in sizes}
    stamps = []
    with open_drive(log) as drive:
        names = list(sizes)
        first, *rest = (sizes[n] for n in names)
        out["sensor"] = []
        for batch in drive.batches(first, also=rest, detail=True):
            for name in names:
                images = batch.images if sizes[name] == first else batch.extra[sizes[name]]
                out[name].append(image_detail(images))
            out["sensor"].append(batch.detail)
            stamps.append(batch.stamp_ns)
    stamp = np.concatenate(stamps)
    in_fault = np.zeros(stamp.size, dtype=bool)
    for fault in truth["fault_intervals"]:
        in_fault |= (stamp >= fault["start_ns"]) & (stamp <= fault["end_ns"])
    return {**{n: np.concatenate(v) for n, v in out.items()}, "in_fault": in_fault}


def variant_lines(vehicle: str) -> list[str]:
    folder = DATA / vehicle
    width, height = json.loads((folder / "noise4000.mcap.truth.json").read_text())[
        "vehicle_variant"
    ]["image"]
    sizes = {"camera": (int(width), int(height)), **model_sizes(folder)}
    runs = [details(folder / f"noise{seed}.mcap", sizes) for seed in (4000, 4001)]
    in_fault = np.concatenate([r["in_fault"] for r in runs])
    lines = []
    for name, size in [*sizes.items(), ("sensor", sizes["camera"])]:
        values = np.concatenate([r[name] for r in runs])
        clean, noisy = values[~in_fault], values[in_fault]
        high = float(np.quantile(clean, 0.99))
        lines.append(
            f"{vehicle:8s} {name:6s} {size[0]:4d}x{size[1]:<4d} clean median "
            f"{np.median(clean):6.2f}, 99th percentile {high:6.2f}; noisy median "
            f"{np.median(noisy):6.2f} ({np.median(noisy) / high:5.2f}x the clean 99th)"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=["van", "compact", "shuttle", "sedan"])
    args = parser.parse_args()
    lines = []
    for vehicle in args.variants:
        if not (DATA / vehicle / "models" / "sfam.pt").is_file():
            raise SystemExit(f"{DATA / vehicle}: no trained models; run bench/generalisation.py")
        for line in variant_lines(vehicle):
            print(line, flush=True)
            lines.append(line)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
