"""An incident's clip: its frames as an animated GIF (plays in any browser, offline)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt
from PIL import Image

RED = (220, 30, 30)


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
        # 64 colours per frame, undithered: far smaller than the dithered default, and as
        # clear at this size.
        images.append(Image.fromarray(canvas).quantize(colors=64, dither=Image.Dither.NONE))
    first, *rest = images
    first.save(target, save_all=True, append_images=rest, duration=frame_ms, loop=0)
