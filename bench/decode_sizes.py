"""Decoding one drive at two monitor sizes: each size by its own decoder against one shared
decode resized.

    python bench/decode_sizes.py [--seconds 60] [--width 480 --height 360]

Simulates (once, into ``bench/_data/``) a drive at the given camera size, then decodes every
frame to CFAM's 128x128 and SFAM's 64x48, both ways, in the same process:

- shared (the former path): one decode at a size covering both, resized to each;
- per size (``Drive.batches(.., also=..)``): each size decoded from the message by its own
  decoder, so SFAM beside CFAM sees exactly the pixels it sees alone.

Prints frames per second of both, their ratio, and how far the shared path's SFAM frames were
from the ones SFAM is trained on (mean absolute grey-level difference); then the per-size
decode again with the sensor channel's detail (``detail=True``: each frame decoded once more
in grey at the camera's size), and what that adds per frame.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

from anomon_forensics import open_drive
from anomon_forensics.ingest.decode import ImageDecoder
from anomon_forensics.simulate import SimConfig, simulate

ROOT = Path(__file__).resolve().parents[1]
CFAM_SIZE, SFAM_SIZE = (128, 128), (64, 48)


def shared_decode(path: Path) -> tuple[float, np.ndarray]:
    """Seconds and SFAM-size frames of the former path: one cover decode, then resize."""
    started = time.perf_counter()
    frames = []
    with open_drive(path) as drive:
        plan = drive.plan
        cover = (max(CFAM_SIZE[0], SFAM_SIZE[0]), max(CFAM_SIZE[1], SFAM_SIZE[1]))
        decoder = ImageDecoder(cover)
        topic, msgtype = plan.selection.camera_topic, plan.selection.camera_type
        wanted = set(plan.ordinal.tolist())
        for message in drive.reader.messages([topic]):
            if message.ordinal not in wanted:
                continue
            image = decoder.decode(drive.reader.decode(message), msgtype)
            if cover != CFAM_SIZE:
                cv2.resize(image, CFAM_SIZE, interpolation=cv2.INTER_AREA)
            frames.append(cv2.resize(image, SFAM_SIZE, interpolation=cv2.INTER_AREA))
    return time.perf_counter() - started, np.stack(frames)


def per_size_decode(path: Path) -> tuple[float, np.ndarray, np.ndarray]:
    """Seconds, SFAM-size frames beside CFAM, and SFAM-size frames decoded alone."""
    started = time.perf_counter()
    with open_drive(path) as drive:
        beside = [b.extra[SFAM_SIZE] for b in drive.batches(CFAM_SIZE, 64, also=[SFAM_SIZE])]
    seconds = time.perf_counter() - started
    with open_drive(path) as drive:
        alone = [b.images for b in drive.batches(SFAM_SIZE, 64)]
    return seconds, np.concatenate(beside), np.concatenate(alone)


def with_detail(path: Path) -> float:
    """Seconds of the per-size decode that also measures each frame's detail, as ``analyze``."""
    started = time.perf_counter()
    with open_drive(path) as drive:
        for _ in drive.batches(CFAM_SIZE, 64, also=[SFAM_SIZE], detail=True):
            pass
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--width", type=int, default=480)
    parser.add_argument("--height", type=int, default=360)
    args = parser.parse_args()
    path = ROOT / "bench" / "_data" / f"decode_{args.width}x{args.height}_{args.seconds:g}s.mcap"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        config = SimConfig(seconds=args.seconds, seed=9, width=args.width, height=args.height)
        simulate(path, config)
    shared_decode(path)  # warm the page cache
    shared_s, shared = shared_decode(path)
    per_size_s, beside, alone = per_size_decode(path)
    frames = len(alone)
    grey = np.abs(shared.astype(np.float32) - alone.astype(np.float32)).mean()
    print(f"{frames} frames of {args.width}x{args.height} to {CFAM_SIZE} and {SFAM_SIZE}")
    print(f"shared decode, resized : {frames / shared_s:7.1f} frames/s")
    print(f"per-size decoders      : {frames / per_size_s:7.1f} frames/s")
    print(f"ratio per-size / shared: {shared_s / per_size_s:.2f}")
    print(f"SFAM frames beside CFAM equal SFAM's own: {np.array_equal(beside, alone)}")
    print(f"shared path's SFAM frames off SFAM's own by {grey:.2f} grey levels on average")
    detail_s = with_detail(path)
    per_size_again, _, _ = per_size_decode(path)  # again, after: the machine's pace may move
    plain_s = (per_size_s + per_size_again) / 2
    print(f"per-size with the detail: {frames / detail_s:7.1f} frames/s")
    print(
        f"the detail at the camera's size adds {(detail_s - plain_s) / frames * 1e3:.2f} ms "
        f"a frame ({detail_s / plain_s:.2f}x the per-size decode without it)"
    )


if __name__ == "__main__":
    main()
