"""Ingest benchmark: read, decode to 128x128 and align a large MCAP drive.

    python bench/ingest.py [--frames 20000 5000] [--dir bench/_data]

Writes MCAP drives of 640x480 JPEG frames at 20 Hz plus a 50 Hz steering topic (about 75 kB a
frame), then, each in a fresh process, measures:

- bare: the mcap reader with its ROS 2 decoder, ``cv2.imdecode`` and ``cv2.resize`` to 128x128
  on the same camera messages (no alignment);
- ours: ``open_drive`` (topic picks, stamps, alignment) and ``Drive.batches`` to 128x128.

It prints frames per second and peak resident memory for both, and the ratio.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np

T0 = 1_700_000_000_000_000_000
CAMERA_PERIOD = 50_000_000
STEERING_PERIOD = 20_000_000
CAMERA = "/camera/image/compressed"


def make_jpegs(count: int = 32) -> list[bytes]:
    """Textured 640x480 road-like frames, JPEG quality 90 (about 75 kB each)."""
    rng = np.random.default_rng(0)
    out = []
    for k in range(count):
        img = np.zeros((480, 640, 3), np.uint8)
        img[:240] = (200, 170, 120)
        img[240:] = (90, 90, 90)
        img = cv2.add(img, rng.integers(0, 24, img.shape, dtype=np.uint8))
        cv2.line(img, (320 + k * 4, 240), (100, 479), (255, 255, 255), 6)
        cv2.line(img, (320 + k * 4, 240), (560, 479), (255, 255, 255), 6)
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 90])
        assert ok
        out.append(buf.tobytes())
    return out


def write_drive(path: Path, frames: int) -> None:
    from anomon_forensics.writers import LogWriter, stamp

    jpegs = make_jpegs()
    with LogWriter(path, "mcap", chunk_size=4 * 1024 * 1024) as writer:
        writer.add_topic(CAMERA, "sensor_msgs/msg/CompressedImage")
        writer.add_topic("/vehicle/cmd", "ackermann_msgs/msg/AckermannDriveStamped")
        steering_count = frames * CAMERA_PERIOD // STEERING_PERIOD
        k = 0
        for i in range(frames):
            t = T0 + i * CAMERA_PERIOD
            while k < steering_count and T0 + k * STEERING_PERIOD <= t:
                ts = T0 + k * STEERING_PERIOD
                value = 0.3 * math.sin(ts / 1e9)
                writer.write(
                    "/vehicle/cmd",
                    ts,
                    {"header": {"stamp": stamp(ts)}, "drive": {"steering_angle": value}},
                )
                k += 1
            message = {"header": {"stamp": stamp(t)}, "format": "jpeg", "data": jpegs[i % 32]}
            writer.write(CAMERA, t + 2_000_000, message)


def run_bare(path: Path) -> int:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    frames = 0
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        for _, _, _, message in reader.iter_decoded_messages(topics=[CAMERA]):
            img = cv2.imdecode(np.frombuffer(message.data, np.uint8), cv2.IMREAD_COLOR)
            small = cv2.resize(img, (128, 128), interpolation=cv2.INTER_AREA)
            frames += int(small.shape[0] > 0)
    return frames


def run_ours(path: Path) -> int:
    from anomon_forensics import open_drive

    frames = 0
    with open_drive(path) as drive:
        for batch in drive.batches(size=(128, 128), batch_size=64):
            frames += int(batch.images.shape[0])
    return frames


def child(mode: str, path: Path) -> None:
    start = time.perf_counter()
    frames = run_bare(path) if mode == "bare" else run_ours(path)
    seconds = time.perf_counter() - start
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"frames": frames, "seconds": seconds, "peak_mb": peak_mb}))


def measure(mode: str, path: Path) -> dict[str, float]:
    out = subprocess.run(
        [sys.executable, __file__, "--child", mode, str(path)],
        capture_output=True,
        text=True,
        check=True,
    )
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, nargs="+", default=[20000, 5000])
    parser.add_argument("--dir", type=Path, default=Path(__file__).parent / "_data")
    parser.add_argument("--child", nargs=2, metavar=("MODE", "PATH"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child[0], Path(args.child[1]))
        return
    args.dir.mkdir(parents=True, exist_ok=True)
    print(f"{'frames':>7} {'size GB':>8} {'mode':>5} {'frames/s':>9} {'peak MB':>8}")
    for frames in args.frames:
        path = args.dir / f"ingest_{frames}.mcap"
        if not path.exists():
            write_drive(path, frames)
        size_gb = path.stat().st_size / 1e9
        results = {}
        for mode in ("bare", "ours"):
            r = measure(mode, path)
            assert r["frames"] == frames, r
            results[mode] = r
            fps = r["frames"] / r["seconds"]
            print(f"{frames:>7} {size_gb:>8.2f} {mode:>5} {fps:>9.1f} {r['peak_mb']:>8.1f}")
        ratio = results["bare"]["seconds"] / results["ours"]["seconds"]
        print(f"{frames:>7} {'':>8} ratio ours/bare speed: {ratio:.2f}x")


if __name__ == "__main__":
    main()
