"""Simulator benchmark: frames rendered per second on one core.

    python bench/simulate.py [--frames 600] [--size 320x240]

Renders frames of a drive along its road (road and corridor environments) with OpenCV held to
one thread, and, as the baseline in the same run, JPEG-encodes each rendered frame (the cost
every logged frame pays anyway). Also times a whole ``simulate`` run (physics, rendering,
encoding and writing the MCAP) in frames per second.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from anomon_forensics.simulate import SimConfig, simulate
from anomon_forensics.simulate.render import CameraConfig, Renderer, random_look
from anomon_forensics.simulate.road import generate_road
from anomon_forensics.simulate.simulator import environment_preset


def render_rate(environment: str, frames: int, width: int, height: int) -> tuple[float, float]:
    env = environment_preset(environment)
    road = generate_road(env.vehicle.speed_m_s * frames / 20 + 200, 3, env.road)
    camera = CameraConfig(
        width, height, mount_height_m=env.camera_height_m, max_range_m=env.max_range_m
    )
    renderer = Renderer(
        road, camera, random_look(np.random.default_rng(3), environment), 3, environment
    )
    poses = []
    for i in range(frames):
        s = i * env.vehicle.speed_m_s / 20
        x, y, h = (float(v) for v in road.at(s))
        poses.append((x, y, h + 0.05 * np.sin(i / 7), s, i / 20))
    start = time.perf_counter()
    images = [renderer.render(*pose) for pose in poses]
    render_s = time.perf_counter() - start
    start = time.perf_counter()
    for image in images:
        cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
    encode_s = time.perf_counter() - start
    return frames / render_s, frames / encode_s


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--size", default="320x240")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    cv2.setNumThreads(1)
    print(f"one core, {width}x{height}")
    for environment in ("road", "corridor"):
        render_fps, encode_fps = render_rate(environment, args.frames, width, height)
        print(
            f"{environment:>9}: render {render_fps:7.1f} frames/s; JPEG encode (baseline) "
            f"{encode_fps:7.1f} frames/s; render costs {encode_fps / render_fps:.2f}x an encode"
        )
    with tempfile.TemporaryDirectory() as tmp:
        seconds = args.frames / 20
        start = time.perf_counter()
        simulate(Path(tmp) / "drive.mcap", SimConfig(seconds=seconds, width=width, height=height))
        total = time.perf_counter() - start
    print(
        f" simulate: {args.frames / total:7.1f} frames/s end to end (physics, render, JPEG, MCAP)"
    )


if __name__ == "__main__":
    main()
