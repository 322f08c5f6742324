"""A drive: one log's camera frames paired with the steering command in force at each.

Reading takes two passes. The first reads the camera and steering topics without decoding
any image and builds a :class:`FramePlan` of per-frame scalars (stamps, commands, data
quality). The second decodes only the planned frames' images, in bounded batches. Memory
therefore grows with the number of frames (a few numbers each), never with image data.

Example::

    from anomon_forensics import open_drive

    with open_drive("drive.mcap") as drive:
        print(drive.plan.selection)
        for batch in drive.batches(size=(128, 128), batch_size=64):
            batch.images    # (B, 128, 128, 3) uint8 RGB
            batch.steering  # (B,) command in force at each frame
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from . import align
from .errors import DecodeError, FieldPathError, LogOpenError, UnknownTopicError, UsageError
from .ingest import (
    ImageDecoder,
    LogReader,
    get_field,
    open_log,
    pick_camera,
    pick_speed,
    pick_steering,
    stamp_ns,
)
from .ingest.decode import (
    ImageError,
    camera_grey,
    scene_detail,
    speed_value,
    steering_value,
)
from .ingest.decode import speed_field as default_speed_field
from .times import parse_time

TimeSource = Literal["header", "log"]
#: ``--speed-field none``: read no speed, judge every frame.
NO_SPEED = "none"


@dataclass(frozen=True)
class DriveOptions:
    """Which streams of a log make the drive, as the user chose them (None: found by type).
    Built once from the command line and passed whole to every stage that opens a log."""

    camera_topic: str | None = None
    steering_topic: str | None = None
    #: Dotted path of the steering value inside its message, e.g. ``drive.steering_angle``.
    steering_field: str | None = None
    #: Which stamps align the streams: the messages' ``header`` stamps or their ``log`` times.
    time_source: str = "header"
    #: The part of the log to analyse (see :func:`times.parse_time`); None: from the start,
    #: to the end.
    start: str | None = None
    end: str | None = None
    #: Dotted path of the vehicle's speed inside the steering message (None: by its type,
    #: ``ingest.decode.SPEED_FIELDS``; ``"none"``: no speed is read, every frame is judged).
    speed_field: str | None = None
    #: A topic of its own that gives the vehicle's speed (odometry, a speed report); None: the
    #: steering message's. ``speed_field`` then is the field inside it.
    speed_topic: str | None = None

    def as_kwargs(self) -> dict[str, Any]:
        return {
            "camera_topic": self.camera_topic,
            "steering_topic": self.steering_topic,
            "steering_field": self.steering_field,
            "time_source": self.time_source,
            "start": self.start,
            "end": self.end,
            "speed_field": self.speed_field,
            "speed_topic": self.speed_topic,
        }


@dataclass(frozen=True)
class Selection:
    """Which topics and field a drive is read from, and which clock."""

    camera_topic: str
    camera_type: str
    steering_topic: str
    steering_type: str
    steering_field: str
    time_source: TimeSource
    #: Where the vehicle's speed was read (None: nowhere, every frame is judged).
    speed_topic: str | None = None
    speed_field: str | None = None


@dataclass
class FramePlan:
    """Per-frame scalars of the frames to score, ``(F,)`` each, in time order.

    ``ordinal`` is each frame's position among its topic's messages, used to find it again
    in the second pass. ``steering`` is the command in force at the frame (NaN when none
    is); ``steering_next`` the one in force at the next frame (the paper's u_{t+1}).
    ``after_gap`` marks frames whose predecessor lies across a gap. ``speed`` is the vehicle's
    speed the steering message in force gave (NaN where its type has none, or none is in
    force); ``standing`` marks the frames where the vehicle stood still.
    """

    selection: Selection
    ordinal: npt.NDArray[np.int64]
    stamp_ns: npt.NDArray[np.int64]
    log_ns: npt.NDArray[np.int64]
    steering: npt.NDArray[np.float64]
    steering_next: npt.NDArray[np.float64]
    after_gap: npt.NDArray[np.bool_]
    command_ns: npt.NDArray[np.int64]
    command_values: npt.NDArray[np.float64]
    quality: align.DataQuality
    warnings: list[str] = field(default_factory=list)
    streams: Streams | None = None
    speed: npt.NDArray[np.float64] | None = None
    options: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stamp_ns.size)

    @property
    def standing(self) -> npt.NDArray[np.bool_]:
        """``(F,)`` frames where the vehicle stood still (none where no speed is known)."""
        if self.speed is None:
            return np.zeros(len(self), dtype=bool)
        return align.standing_mask(self.speed)

    def resampled(self, frame_interval_ns: int | None) -> FramePlan:
        """The same streams at another frame interval, without reading the log again."""
        assert self.streams is not None
        return align_streams(self.streams, frame_interval_ns, **self.options)


@dataclass
class FrameBatch:
    """A batch of decoded frames: ``index``, ``stamp_ns``, ``steering``, ``steering_next``
    are ``(B,)``; ``images`` is ``(B, H, W, 3)`` uint8 RGB; ``extra`` the same frames at other
    sizes; ``detail (B,)`` each frame's fine detail at the camera's own size
    (``ingest.decode.scene_detail``, 0 for a blank frame; NaN unless asked for). ``index``
    points into the plan."""

    index: npt.NDArray[np.int64]
    stamp_ns: npt.NDArray[np.int64]
    images: npt.NDArray[np.uint8]
    steering: npt.NDArray[np.float64]
    steering_next: npt.NDArray[np.float64]
    extra: dict[tuple[int, int], npt.NDArray[np.uint8]] = field(default_factory=dict)
    detail: npt.NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


def _message_time(message: Any, log_time_ns: int, time_source: TimeSource) -> int:
    if time_source == "header":
        stamp = stamp_ns(message)
        if stamp is not None:
            return stamp
    return log_time_ns


@dataclass(frozen=True)
class SpeedSources:
    """Where the vehicle's speed may be read: the steering message's ``own_field`` (None:
    not there), and a ``topic`` of its own with its ``topic_field``; ``named``: the user
    named the topic or field, so a message that lacks it is refused. ``ambiguous``: the
    measured-speed topics none of which was taken, for the user to choose from."""

    own_field: str | None = None
    topic: str | None = None
    topic_field: str | None = None
    named: bool = False
    ambiguous: tuple[str, ...] = ()


def _speed_sources(
    path: Path,
    types: Mapping[str, str],
    steering: str,
    speed_topic: str | None,
    speed_field: str | None,
) -> SpeedSources:
    """Where to read the speed: ``speed_topic`` (its type's field unless ``speed_field``
    names one), else the steering message's field (``speed_field`` or its type's); where
    neither is named, a log's only measured-speed topic as well (``ingest.pick_speed``),
    which is preferred where it moves. Nothing with ``--speed-field none``."""
    if speed_field == NO_SPEED:
        return SpeedSources()
    if speed_topic is not None:
        chosen = speed_field or default_speed_field(types[speed_topic], own_topic=True)
        if chosen is None:
            raise UsageError(
                f"{path}: {speed_topic} ({types[speed_topic]}) has no known speed field; "
                "give one with --speed-field"
            )
        return SpeedSources(topic=speed_topic, topic_field=chosen, named=True)
    if speed_field is not None:
        return SpeedSources(own_field=speed_field, named=True)
    found, candidates = pick_speed({t: m for t, m in types.items() if t != steering})
    return SpeedSources(
        own_field=default_speed_field(types[steering]),
        topic=found,
        topic_field=None if found is None else default_speed_field(types[found], own_topic=True),
        ambiguous=tuple(candidates) if found is None and len(candidates) > 1 else (),
    )


def _chosen_speed(
    sources: SpeedSources,
    own: list[tuple[int, float]],
    topic: list[tuple[int, float]],
    steering: str,
) -> tuple[str | None, str | None, list[tuple[int, float]]]:
    """The speed source read: the topic's where it says the vehicle moved, else the steering
    message's where that does (``align.is_speed``); ``(topic, field, rows)``, or no topic."""
    for name, field_path, rows in (
        (sources.topic, sources.topic_field, topic),
        (steering, sources.own_field, own),
    ):
        values = np.asarray([r[1] for r in rows], dtype=np.float64)
        if name is not None and field_path is not None and align.is_speed(values):
            return name, field_path, sorted(rows, key=lambda row: row[0])
    return None, None, []


def _speed_in(path: Path, msgtype: str, message: Any, field: str | None, named: bool) -> float:
    """The speed at ``field`` of ``message``; a ``named`` field (the user's, or a speed
    topic's) that the message lacks is refused, another is NaN."""
    try:
        return speed_value(message, field, strict=named)
    except KeyError as err:
        walked, fields = err.args
        raise FieldPathError(path, walked, msgtype, fields) from err


def _in_span(
    path: Path, rows: list[tuple[int, int, int]], start: str | None, end: str | None
) -> list[tuple[int, int, int]]:
    """The frame rows ``(ordinal, stamp, log time)`` whose stamp lies in the asked span."""
    first = min(row[1] for row in rows)
    low = parse_time(start, first, "--start") if start is not None else None
    high = parse_time(end, first, "--end") if end is not None else None
    if low is not None and high is not None and high <= low:
        raise UsageError(f"--end must come after --start ({high} <= {low} ns)")
    kept = [
        row for row in rows if (low is None or row[1] >= low) and (high is None or row[1] <= high)
    ]
    if not kept:
        raise UsageError(f"{path}: no camera frame lies between --start and --end")
    return kept


def build_plan(
    reader: LogReader,
    *,
    camera_topic: str | None = None,
    steering_topic: str | None = None,
    steering_field: str | None = None,
    time_source: TimeSource = "header",
    interpolate: bool = False,
    frame_interval_ns: int | None = None,
    max_age_ns: int | None = None,
    start: str | None = None,
    end: str | None = None,
    speed_field: str | None = None,
    speed_topic: str | None = None,
) -> FramePlan:
    """First pass: pick the topics, read stamps and commands, align them (DESIGN.md 6).
    ``start``/``end`` keep only the camera frames in that span of the log; ``speed_field``
    and ``speed_topic`` (:class:`DriveOptions`) where the vehicle's speed is."""
    if time_source not in ("header", "log"):
        raise UsageError(f"--time-source must be 'header' or 'log', not {time_source!r}")
    path = reader.path
    types = reader.topic_types()
    camera = pick_camera(path, types, camera_topic)
    if speed_topic is not None and speed_topic not in types:
        raise UnknownTopicError(path, speed_topic, sorted(types))
    # A speed topic of a steering-like type (std_msgs/Float64) is no candidate for steering.
    candidates = types if steering_topic else {t: m for t, m in types.items() if t != speed_topic}
    steering, field_path = pick_steering(path, candidates, steering_topic, steering_field)
    need_camera_decode = time_source == "header"

    frame_rows: list[tuple[int, int, int]] = []  # (ordinal, stamp, log time)
    command_rows: list[tuple[int, float]] = []
    speeds = _speed_sources(path, types, steering, speed_topic, speed_field)
    own_speed: list[tuple[int, float]] = []  # (stamp, speed) from the steering messages
    topic_speed: list[tuple[int, float]] = []  # and from a speed topic of its own
    camera_failures: list[DecodeError] = []
    bad_commands = 0
    topics = [camera, steering]
    if speeds.topic is not None:
        topics.append(speeds.topic)
    for message in reader.messages(topics):
        if message.topic == camera:
            t = message.log_time_ns
            if need_camera_decode:
                try:
                    t = _message_time(reader.decode(message), t, time_source)
                except DecodeError as err:  # a damaged message: its log time stands in
                    camera_failures.append(err)
            frame_rows.append((message.ordinal, t, message.log_time_ns))
        if message.topic == steering:
            try:
                decoded = reader.decode(message)
            except DecodeError:  # a damaged command: counted, and the one before holds
                bad_commands += 1
                continue
            try:
                value = steering_value(decoded, field_path)
            except KeyError as err:
                walked, fields = err.args
                raise FieldPathError(path, walked, message.msgtype, fields) from err
            stamp = _message_time(decoded, message.log_time_ns, time_source)
            command_rows.append((stamp, value))
            if speeds.own_field is not None:
                speed = _speed_in(path, message.msgtype, decoded, speeds.own_field, speeds.named)
                own_speed.append((stamp, speed))
        elif message.topic == speeds.topic:
            try:
                decoded = reader.decode(message)
            except DecodeError:  # a damaged speed message: the one before holds
                continue
            # A topic found by its type, not named, is read leniently: NaN where it lacks the field.
            speed = _speed_in(path, message.msgtype, decoded, speeds.topic_field, speeds.named)
            topic_speed.append((_message_time(decoded, message.log_time_ns, time_source), speed))
    if not frame_rows:
        raise LogOpenError(path, f"camera topic {camera} has no messages")
    if len(camera_failures) == len(frame_rows):  # not one: the wrong type, not damage
        raise camera_failures[0]
    if start is not None or end is not None:
        frame_rows = _in_span(path, frame_rows, start, end)

    quality = align.DataQuality(camera_messages=len(frame_rows))
    quality.undecodable_commands = bad_commands
    frames = np.asarray(frame_rows, dtype=np.int64).reshape(-1, 3)
    ordinal, stamps, log_ns = frames[:, 0], frames[:, 1], frames[:, 2]
    quality.duplicate_stamps, quality.backwards_stamps = align.count_stamp_faults(stamps)
    keep = align.monotonic_mask(stamps)
    ordinal, stamps, log_ns = ordinal[keep], stamps[keep], log_ns[keep]

    command_ns = np.asarray([c[0] for c in command_rows], dtype=np.int64)
    command_values = np.asarray([c[1] for c in command_rows], dtype=np.float64)
    quality.command_messages = int(command_ns.size)
    finite = np.isfinite(command_values)
    quality.nonfinite_commands = int(np.sum(~finite))
    command_ns, command_values = command_ns[finite], command_values[finite]
    order = np.argsort(command_ns, kind="stable")
    command_ns, command_values = command_ns[order], command_values[order]
    speed_from, speed_at, speed_rows = _chosen_speed(speeds, own_speed, topic_speed, steering)
    warnings = list(reader.warnings)
    if speed_from is None and speeds.ambiguous:
        warnings.append(
            f"{path}: {len(speeds.ambiguous)} topics report the vehicle's speed "
            f"({', '.join(speeds.ambiguous)}) and none was read, so a stand is judged as "
            "driving (and a long one reads as a frozen camera): name one with --speed-topic"
        )
    speed_ns = np.asarray([r[0] for r in speed_rows], dtype=np.int64)
    speed_values = np.asarray([r[1] for r in speed_rows], dtype=np.float64)

    quality.median_frame_interval_ns = align.median_interval(stamps)
    selection = Selection(
        camera_topic=camera,
        camera_type=types[camera],
        steering_topic=steering,
        steering_type=types[steering],
        steering_field=field_path,
        time_source=time_source,
        speed_topic=speed_from,
        speed_field=speed_at,
    )
    streams = Streams(
        selection,
        ordinal,
        stamps,
        log_ns,
        command_ns,
        command_values,
        quality,
        warnings,
        speed_ns,
        speed_values,
    )
    return align_streams(streams, frame_interval_ns, interpolate, max_age_ns)


@dataclass
class Streams:
    """What the first pass read: the camera frames in time order (``(F,)`` each) and the
    finite steering commands sorted by time, before any resampling."""

    selection: Selection
    ordinal: npt.NDArray[np.int64]
    stamp_ns: npt.NDArray[np.int64]
    log_ns: npt.NDArray[np.int64]
    command_ns: npt.NDArray[np.int64]
    command_values: npt.NDArray[np.float64]
    quality: align.DataQuality
    warnings: list[str]
    #: The vehicle's speed ``(S,)`` at ``speed_ns (S,)``, sorted by time (NaN: none given):
    #: the steering messages' own or a speed topic's.
    speed_ns: npt.NDArray[np.int64] | None = None
    speed_values: npt.NDArray[np.float64] | None = None


def align_streams(
    streams: Streams,
    frame_interval_ns: int | None = None,
    interpolate: bool = False,
    max_age_ns: int | None = None,
) -> FramePlan:
    """Resample the frames (when asked) and pair each with its command."""
    quality = replace(streams.quality, gaps=[])
    ordinal, stamps, log_ns = streams.ordinal, streams.stamp_ns, streams.log_ns
    command_ns, command_values = streams.command_ns, streams.command_values
    if frame_interval_ns:
        picked = align.resample_indices(stamps, frame_interval_ns)
        quality.resampled_away = int(stamps.size - picked.size)
        ordinal, stamps, log_ns = ordinal[picked], stamps[picked], log_ns[picked]
    quality.gaps = align.find_gaps(stamps)
    after_gap = align.gap_flags(stamps, quality.gaps)

    age = max_age_ns if max_age_ns is not None else align.default_max_age(command_ns)
    aligner = align.interpolate_values if interpolate else align.hold_values
    values = aligner(stamps, command_ns, command_values, age)
    speed = None
    speed_ns, speed_values = streams.speed_ns, streams.speed_values
    if speed_ns is not None and speed_values is not None and align.is_speed(speed_values):
        speed_age = align.default_max_age(speed_ns)  # stale after 3 of its own periods
        speed = align.hold_values(stamps, speed_ns, speed_values, speed_age)
        quality.standing_frames = int(align.standing_mask(speed).sum())
    quality.frames = int(stamps.size)
    quality.frames_without_command = int(np.sum(np.isnan(values)))
    return FramePlan(
        selection=streams.selection,
        ordinal=ordinal,
        stamp_ns=stamps,
        log_ns=log_ns,
        steering=values,
        steering_next=align.next_commands(values),
        after_gap=after_gap,
        command_ns=command_ns,
        command_values=command_values,
        quality=quality,
        warnings=list(streams.warnings),
        streams=streams,
        options={"interpolate": interpolate, "max_age_ns": max_age_ns},
        speed=speed,
    )


class Drive:
    """An opened log with its frame plan; iterate :meth:`batches` for decoded frames."""

    def __init__(self, path: Path | str, **options: Any) -> None:
        self.path = Path(path)
        self.reader = open_log(self.path)
        self._undecodable: set[int] = set()  # camera message ordinals that did not decode
        self._absorbed: list[str] = []  # warnings of the parts read elsewhere (``absorb``)
        try:
            self.plan = build_plan(self.reader, **options)
        except BaseException:
            self.reader.close()
            raise

    @property
    def warnings(self) -> list[str]:
        """Damage found while reading, in both passes."""
        return list(dict.fromkeys([*self.plan.warnings, *self._absorbed, *self.reader.warnings]))

    @property
    def undecodable(self) -> set[int]:
        """Camera message ordinals that did not decode in any pass so far."""
        return set(self._undecodable)

    def absorb(self, parts: Iterable[Any]) -> None:
        """Take in what other readers of this log met while decoding parts of it for the
        scoring pass (``scoring.parts.ScoredPart``): the frames they could not decode and
        the damage they warned of, as if this drive had read them itself."""
        for part in parts:
            self._undecodable |= part.undecodable
            self._absorbed.extend(w for w in part.warnings if w not in self._absorbed)
        self.plan.quality.undecodable_frames = len(self._undecodable)

    def batches(
        self,
        size: tuple[int, int] = (128, 128),
        batch_size: int = 64,
        also: Sequence[tuple[int, int]] = (),
        only: Sequence[int] | None = None,
        span: tuple[int, int] | None = None,
        blocks: bool = False,
        detail: bool = False,
        detail_from: int = 0,
    ) -> Iterator[FrameBatch]:
        """Second pass: the planned frames decoded to ``size = (width, height)`` RGB.

        ``also`` asks for the same frames at more sizes (``batch.extra[size]``). Each size is
        decoded from the message by its own decoder, so a monitor sees exactly the pixels it
        was trained and calibrated on, whichever other monitors run beside it (resizing one
        shared decode would blur them differently). A frame whose image cannot be decoded is
        skipped and counted in ``plan.quality.undecodable_frames``. ``only`` restricts
        decoding to those plan positions, ``span = (start, stop)`` to those in
        ``start..stop-1``. With ``blocks``, a batch holds the decodable frames of one block of
        ``batch_size`` plan positions (``k * batch_size ..``), so that a pass over a part of
        the plan that starts at a block meets the very batches a pass over all of it does.
        With ``detail``, each frame's fine detail is measured on the message decoded once more
        at the camera's own size (``batch.detail``): shrinking a frame to a monitor's size
        averages pixel noise away. Frames before plan position ``detail_from`` are not
        measured (NaN), so a pass that needs the detail of a part pays for that part's second
        decode only.
        """
        plan = self.plan
        wanted = None if only is None else {int(i) for i in only}
        start, stop = (0, len(plan)) if span is None else span
        sizes = [size, *dict.fromkeys(s for s in also if s != size)]
        decoders = {s: ImageDecoder(s) for s in sizes}
        camera, msgtype = plan.selection.camera_topic, plan.selection.camera_type
        buffers = {s: np.empty((batch_size, s[1], s[0], 3), dtype=np.uint8) for s in sizes}
        details = np.full(batch_size, np.nan)
        picked: list[int] = []
        position = 0
        for message in self.reader.messages([camera]):
            if position >= stop:
                break
            if message.ordinal != plan.ordinal[position]:
                continue
            if position < start or (wanted is not None and position not in wanted):
                position += 1
                continue
            try:
                decoded = self.reader.decode(message)
                for target, buffer in buffers.items():
                    buffer[len(picked)] = decoders[target].decode(decoded, msgtype)
                if detail and position >= detail_from:
                    details[len(picked)] = scene_detail(camera_grey(decoded, msgtype))
                picked.append(position)
            except (ImageError, DecodeError, KeyError, ValueError):
                # Counted once per frame, however many passes (scoring, evidence) meet it.
                self._undecodable.add(int(plan.ordinal[position]))
                plan.quality.undecodable_frames = len(self._undecodable)
            position += 1
            full = position % batch_size == 0 if blocks else len(picked) == batch_size
            if picked and full:
                yield self._batch(picked, buffers, size, details)
                buffers = {s: np.empty_like(b) for s, b in buffers.items()}
                details = np.full(batch_size, np.nan)
                picked = []
        if picked:
            yield self._batch(picked, buffers, size, details)

    def _batch(
        self,
        picked: list[int],
        buffers: dict[tuple[int, int], npt.NDArray[np.uint8]],
        size: tuple[int, int],
        details: npt.NDArray[np.float64],
    ) -> FrameBatch:
        index = np.asarray(picked, dtype=np.int64)
        count = index.size  # a batch may hold fewer frames than its buffers
        return FrameBatch(
            index=index,
            stamp_ns=self.plan.stamp_ns[index],
            images=buffers[size][:count],
            steering=self.plan.steering[index],
            steering_next=self.plan.steering_next[index],
            extra={s: b[:count] for s, b in buffers.items() if s != size},
            detail=details[:count],
        )

    def close(self) -> None:
        self.reader.close()

    def __enter__(self) -> Drive:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def open_drive(path: Path | str, options: DriveOptions | None = None, **plan: Any) -> Drive:
    """Open a log as the drive ``options`` choose; ``plan``: the other options of
    :func:`build_plan` (``frame_interval_ns``, ``interpolate``, ``max_age_ns``)."""
    return Drive(path, **(options or DriveOptions()).as_kwargs(), **plan)


__all__ = [
    "Drive",
    "DriveOptions",
    "FrameBatch",
    "FramePlan",
    "Selection",
    "build_plan",
    "get_field",
    "open_drive",
]
