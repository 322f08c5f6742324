"""Evidence: the frames and predictions the report shows for each incident.

Gathered while the drive is still open after scoring, so the report never reads the log
again: for every incident up to :data:`STRIP_FRAMES` frames spread across it (at
:data:`DISPLAY_SIZE`) and, where SFAM ran, its predicted next frame under the recorded
command beside the real one (paper Fig. 7). Only the frames shown are decoded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from anomon_forensics.detection.incidents import Incident
from anomon_forensics.drive import Drive
from anomon_forensics.scoring.dssim import SfamMonitor

STRIP_FRAMES = 6
DISPLAY_SIZE = (160, 120)
#: An incident's clip: from a second before it to a second after, at most this many frames
#: (spread evenly over a longer span).
CLIP_MARGIN_S, CLIP_FRAMES = 1.0, 80
Image = npt.NDArray[np.uint8]


@dataclass
class IncidentEvidence:
    """What one incident's figures show: ``frames`` (H, W, 3) at the frame positions
    ``positions``; ``real`` and ``predicted`` next frames at ``predicted_at``."""

    incident_id: int
    positions: list[int]
    frames: list[Image]
    predicted_at: list[int] = field(default_factory=list)
    real: list[Image] = field(default_factory=list)
    predicted: list[Image] = field(default_factory=list)
    #: The clip around the incident: frame positions and frames (H, W, 3).
    clip_positions: list[int] = field(default_factory=list)
    clip: list[Image] = field(default_factory=list)


def strip_positions(incident: Incident) -> list[int]:
    """Up to :data:`STRIP_FRAMES` frame positions spread evenly across ``incident``."""
    span = np.arange(incident.start_index, incident.end_index + 1)
    picks = np.unique(np.linspace(0, span.size - 1, min(STRIP_FRAMES, span.size)).round())
    return [int(span[int(i)]) for i in picks]


def clip_positions(incident: Incident, frames: int, interval_ns: int) -> list[int]:
    """Frame positions from :data:`CLIP_MARGIN_S` before ``incident`` to as much after it,
    at most :data:`CLIP_FRAMES` of them, spread evenly; ``frames``: the plan's length."""
    margin = int(CLIP_MARGIN_S * 1e9 / interval_ns) if interval_ns else 0
    first = max(0, incident.start_index - margin)
    last = min(frames - 1, incident.end_index + margin)
    span = np.arange(first, last + 1)
    picks = np.unique(np.linspace(0, span.size - 1, min(CLIP_FRAMES, span.size)).round())
    return [int(span[int(i)]) for i in picks]


def gather_evidence(
    drive: Drive,
    incidents: list[Incident],
    sfam: SfamMonitor | None = None,
    sfam_stride: int = 1,
) -> dict[int, IncidentEvidence]:
    """Decode the frames every incident's figures need from the open ``drive`` (its plan as
    scored) and predict SFAM's next frames; keyed by incident id."""
    if not incidents:
        return {}
    plan = drive.plan
    chosen = {i.id: strip_positions(i) for i in incidents}
    history = sfam.config.history if sfam is not None else 0
    # p-4s .. p: the window that predicts frame p (its last entry is p itself).
    offsets = [sfam_stride * k for k in range(history, -1, -1)]
    needed = {p - o for positions in chosen.values() for p in positions for o in offsets}
    interval = plan.quality.median_frame_interval_ns
    clips = {i.id: clip_positions(i, len(plan), interval) for i in incidents}
    needed |= {p for positions in clips.values() for p in positions}
    needed = {p for p in needed if 0 <= p < len(plan)}
    sizes = [DISPLAY_SIZE] + ([sfam.image_size] if sfam is not None else [])
    display: dict[int, Image] = {}
    small: dict[int, Image] = {}
    for batch in drive.batches(DISPLAY_SIZE, 64, also=sizes[1:], only=sorted(needed)):
        for row, position in enumerate(batch.index.tolist()):
            display[position] = batch.images[row]
            if sfam is not None:
                small[position] = batch.extra.get(sfam.image_size, batch.images)[row]
    steering = plan.steering
    out = {}
    for incident in incidents:
        positions = [p for p in chosen[incident.id] if p in display]
        evidence = IncidentEvidence(incident.id, positions, [display[p] for p in positions])
        evidence.clip_positions = [p for p in clips[incident.id] if p in display]
        evidence.clip = [display[p] for p in evidence.clip_positions]
        if sfam is not None:
            pairs = [
                p
                for p in positions
                if all(p - o in small for o in offsets)
                and np.isfinite([steering[p - o] for o in offsets]).all()
            ]
            if pairs:
                past = np.stack([np.stack([small[p - o] for o in offsets[:-1]]) for p in pairs])
                actions = np.stack([[steering[p - o] for o in offsets] for p in pairs])
                evidence.predicted_at = pairs
                evidence.real = [small[p] for p in pairs]
                evidence.predicted = list(sfam.predict(past, actions))
        out[incident.id] = evidence
    return out
