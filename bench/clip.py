"""An incident clip's palettes: fast octree (the report's) against PIL's default median cut.

    python bench/clip.py [--frames 150] [--rounds 3]

Decodes ``--frames`` camera frames of a simulated drive (made once, into ``bench/_data/``) at
the report's display size, the way an incident's evidence holds them, then quantizes every
frame to the clip's 64 colours both ways, in alternating rounds in the same process. Prints
milliseconds per frame of each, their ratio, the mean absolute colour error of each against
the decoded frames, and the size of the GIF each writes.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image

from anomon_forensics import open_drive
from anomon_forensics.evidence import DISPLAY_SIZE
from anomon_forensics.report.clip import PALETTE_METHOD, quantized
from anomon_forensics.simulate import SimConfig, simulate

ROOT = Path(__file__).resolve().parents[1]
METHODS = {"median cut (PIL's default)": Image.Quantize.MEDIANCUT, "report": PALETTE_METHOD}


def display_frames(count: int) -> list[np.ndarray]:
    """``count`` frames ``(H, W, 3)`` RGB at the display size, from a default-vehicle drive."""
    path = ROOT / "bench" / "_data" / "clip.mcap"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        simulate(path, SimConfig(seconds=max(10.0, count / 20 + 1), seed=7))
    frames: list[np.ndarray] = []
    with open_drive(path) as drive:
        for batch in drive.batches(DISPLAY_SIZE, 64):
            frames.extend(np.ascontiguousarray(image) for image in batch.images)
            if len(frames) >= count:
                break
    return frames[:count]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    frames = display_frames(args.frames)
    seconds = dict.fromkeys(METHODS, 0.0)
    for _ in range(args.rounds):
        for name, method in METHODS.items():
            started = time.perf_counter()
            for frame in frames:
                quantized(frame, method)
            seconds[name] += time.perf_counter() - started
    print(f"{len(frames)} frames at {DISPLAY_SIZE[0]}x{DISPLAY_SIZE[1]}, {args.rounds} rounds")
    for name, method in METHODS.items():
        images = [quantized(frame, method) for frame in frames]
        error = np.mean(
            [
                np.abs(np.asarray(i.convert("RGB"), float) - f).mean()
                for i, f in zip(images, frames, strict=True)
            ]
        )
        with tempfile.TemporaryDirectory() as folder:
            gif = Path(folder) / "clip.gif"
            images[0].save(gif, save_all=True, append_images=images[1:], duration=50, loop=0)
            size = gif.stat().st_size
        per_frame = 1000 * seconds[name] / (args.rounds * len(frames))
        print(
            f"{name:>28}: {per_frame:6.2f} ms a frame, colour error {error:.2f} "
            f"grey levels, GIF {size / 1024:.0f} KiB"
        )
    base, ours = seconds["median cut (PIL's default)"], seconds["report"]
    print(f"the report's palettes: {base / ours:.1f}x faster than median cut")


if __name__ == "__main__":
    main()
