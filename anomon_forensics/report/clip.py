"""An incident's clip: its frames as an animated GIF (plays in any browser, offline)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
from PIL import Image

RED = (220, 30, 30)
#: How a frame's palette is chosen. Fast octree is about eight times faster than PIL's default
#: median cut at a slightly larger colour error (``python bench/clip.py``); a clip is for
#: seeing the motion, the frame strips beside it keep every pixel.
PALETTE_METHOD = Image.Quantize.FASTOCTREE


def quantized(frame: npt.NDArray[np.uint8], method: Image.Quantize = PALETTE_METHOD) -> Image.Image:
    """``frame (H, W, 3)`` RGB in 64 colours, undithered: far smaller than a dithered GIF
    frame, and as clear at this size."""
    return Image.fromarray(frame).quantize(colors=64, method=method, dither=Image.Dither.NONE)


def write_clip(
    frames: Sequence[npt.NDArray[np.uint8]],
    times_s: Sequence[float],
    inside: Sequence[bool],
    frame_ms: int,
    target: Path,
) -> None:
    """``frames`` (H, W, 3) RGB as a looping GIF, ``frame_ms`` per frame; each labelled
    with its time, those ``inside`` the incident framed in red."""
    images = []
    for frame, t, flagged in zip(frames, times_s, inside, strict=True):
        canvas = np.ascontiguousarray(frame.copy())
        if flagged:
            cv2.rectangle(canvas, (0, 0), (canvas.shape[1] - 1, canvas.shape[0] - 1), RED, 3)
        label = f"{t:.2f} s"
        cv2.putText(canvas, label, (5, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3)
        cv2.putText(canvas, label, (5, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
        images.append(quantized(canvas))
    first, *rest = images
    first.save(target, save_all=True, append_images=rest, duration=frame_ms, loop=0)
