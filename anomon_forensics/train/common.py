"""What both monitors' training runs share: resuming, and the model file's common fields."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from anomon_forensics import __version__
from anomon_forensics.detection.calibrate import calibrate_monitor, legacy_fields
from anomon_forensics.models.steering import SteeringScale

from .data import FrameSet


def resume_path(out: Path) -> Path:
    return out.with_name(out.name + ".resume.pt")


def fingerprint(frames: FrameSet, options: Any) -> dict[str, Any]:
    """What a resume file must match: the same logs (by hash) and the same options."""
    return {"logs": [log["sha256"] for log in frames.logs], "options": asdict(options)}


def load_resume(out: Path, expected: dict[str, Any], device: torch.device) -> dict[str, Any] | None:
    """The saved training state for ``out``, when it belongs to the same run."""
    path = resume_path(out)
    if not path.is_file():
        return None
    state = torch.load(path, map_location=device, weights_only=True)
    return state if state.get("fingerprint") == expected else None


def keep_if_best(
    best: dict[str, Any] | None, score: float, epoch: int, module: torch.nn.Module
) -> dict[str, Any] | None:
    """The record of the best epoch so far (lowest ``score``): ``best`` itself, or a new
    ``{score, epoch, weights}`` holding a copy of ``module``'s weights when ``score`` is lower."""
    if best is not None and score >= best["score"]:
        return best
    weights = {k: v.clone() for k, v in module.state_dict().items()}
    return {"score": score, "epoch": epoch, "weights": weights}


def restore_best(best: dict[str, Any] | None, module: torch.nn.Module) -> None:
    """Load the best epoch's weights into ``module`` (nothing to do before any epoch)."""
    if best is not None:
        module.load_state_dict(best["weights"])


def common_fields(
    frames: FrameSet,
    detection: dict[str, Any],
    options: Any,
    *,
    image_size: list[int],
    frame_interval_ns: int,
    steering: dict[str, Any],
) -> dict[str, Any]:
    """The model-file fields (DESIGN.md section 4) every trained kind writes: the monitors'
    and the baselines' alike. ``steering``: the range fields, beside the field path."""
    return {
        "tool_version": __version__,
        "steering": {**steering, "field": frames.logs[0]["steering_field"]},
        **speed_range(frames),
        "image_size": image_size,
        "frame_interval_ns": frame_interval_ns,
        **legacy_fields(detection),
        "detection": detection,
        "provenance": {"logs": frames.logs, "options": asdict(options)},
    }


#: The share of training frames either side of the speed range a model keeps: a few frames
#: braking to a stand do not make a monitor one trained at every speed down to walking pace.
SPEED_TAIL = 0.05


def speed_range(frames: FrameSet) -> dict[str, Any]:
    """``{"speed": {"low", "high"}}``: the speeds the training frames went at, m/s, from
    their :data:`SPEED_TAIL` to their ``1 - SPEED_TAIL`` quantile (nothing where their logs
    give no speed); ``detection.coverage`` reads it."""
    return speed_span(frames.speed)


def speed_span(speed: npt.NDArray[np.float64] | None) -> dict[str, Any]:
    """:func:`speed_range` of the training frames' speeds ``(F,)`` (NaN: none given)."""
    if speed is None or not np.isfinite(speed).any():
        return {}
    moving = np.abs(speed[np.isfinite(speed)])
    low, high = np.quantile(moving, [SPEED_TAIL, 1.0 - SPEED_TAIL])
    return {"speed": {"low": float(low), "high": float(high)}}


def model_payload(
    *,
    config: dict[str, Any],
    state_dict: dict[str, Any],
    scale: SteeringScale,
    grid_size: int,
    frames: FrameSet,
    image_size: list[int],
    frame_interval_ns: int,
    detection: dict[str, Any],
    options: Any,
    epochs: int,
    history: list[dict[str, float]],
    **extra: Any,
) -> dict[str, Any]:
    """The model file of a monitor (CFAM or SFAM): :func:`common_fields`, its network and
    its training history."""
    steering = {"low": scale.low, "high": scale.high, "grid_size": grid_size}
    fields = common_fields(
        frames,
        detection,
        options,
        image_size=image_size,
        frame_interval_ns=frame_interval_ns,
        steering=steering,
    )
    return {
        **fields,
        "config": config,
        "state_dict": state_dict,
        "provenance": {
            "logs": frames.logs,
            "epochs": epochs,
            "seed": options.seed,
            "options": asdict(options),
            "final_losses": history[-1] if history else {},
            "history": history,
            **extra.pop("provenance", {}),
        },
        **extra,
    }


def held_back_detection(
    log_index: npt.NDArray[np.int64],
    deviation: npt.NDArray[np.float64],
    curves: npt.NDArray[np.floating],
    interval_ns: int,
    per_hour: float,
    floor: float,
    window: int,
    detail: npt.NDArray[np.float64],
    reach: float | None = None,
    commands: tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]] | None = None,
) -> dict[str, Any]:
    """The ``detection`` section calibrated on held-back frames ``(V,)`` in time order, split
    by the log they come from (``log_index``) so that no trigger spans two drives; ``detail
    (V,)``: the image detail of the frame each score sits on; ``reach``: the candidate grid's
    span; ``commands``: the recorded commands and curve minima ``(V,)`` each, for a monitor
    calibrated on a command scale (``detection.command_scale``)."""
    logs = np.unique(log_index)
    parts = [log_index == log for log in logs]
    return calibrate_monitor(
        [deviation[p] for p in parts],
        [curves[p] for p in parts],
        interval_ns,
        per_hour,
        floor=floor,
        window=window,
        details=[detail[p] for p in parts],
        reach=reach,
        commands=None if commands is None else [(commands[0][p], commands[1][p]) for p in parts],
    )
