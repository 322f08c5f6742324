"""MCAP files, through the ``mcap`` reader and its ROS 1, ROS 2 and JSON decoders."""

from __future__ import annotations

import json
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from anomon_forensics.errors import LogOpenError, describe_exception

from .base import RawMessage


class JsonDecoderFactory(DecoderFactory):  # type: ignore[misc]
    """Decodes ``json`` message encoding (Foxglove schemas) to plain dicts."""

    def decoder_for(
        self, message_encoding: str, schema: Schema | None
    ) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return lambda data: json.loads(bytes(data))


class McapLog:
    """An MCAP file.

    With a summary section the reader seeks chunk by chunk in log-time order. Without one
    (a recording cut off before its footer) it reads the file front to back and stops at the
    first damaged record, recording in ``warnings`` where it stopped.
    """

    format_name = "mcap"

    def __init__(self, path: Path) -> None:
        self.path = path
        self.warnings: list[str] = []
        self._stream: IO[bytes] = path.open("rb")
        self._factories: list[DecoderFactory] = [
            Ros2DecoderFactory(),
            Ros1DecoderFactory(),
            JsonDecoderFactory(),
        ]
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._channels: dict[int, tuple[Channel, Schema | None]] = {}
        self._topic_types: dict[str, str] | None = None
        try:
            self._summary: Summary | None = SeekingReader(self._stream).get_summary()
        except Exception:  # a damaged footer or summary: fall back to a linear read
            self._summary = None
        if self._summary is not None and not self._summary.chunk_indexes:
            self._summary = None  # unchunked: the seeking reader would sort all of it in memory
        if self._summary is not None:
            for channel in self._summary.channels.values():
                schema = self._summary.schemas.get(channel.schema_id)
                self._channels[channel.id] = (channel, schema)

    def topic_types(self) -> dict[str, str]:
        if self._topic_types is None:
            if self._summary is None:
                for _ in self._iter_records(None):
                    pass  # a linear scan learns the channels
            self._topic_types = {
                channel.topic: _schema_name(schema) for channel, schema in self._channels.values()
            }
        return dict(self._topic_types)

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        ordinals: dict[str, int] = {}
        for channel, schema, record in self._iter_records(topics):
            ordinal = ordinals.get(channel.topic, 0)
            ordinals[channel.topic] = ordinal + 1
            yield RawMessage(
                topic=channel.topic,
                msgtype=_schema_name(schema),
                log_time_ns=int(record.log_time),
                data=record.data,
                ordinal=ordinal,
                channel=channel.id,
            )

    def _iter_records(
        self, topics: Collection[str] | None
    ) -> Iterator[tuple[Channel, Schema | None, Message]]:
        self.warnings.clear()
        self._stream.seek(0)
        wanted = list(topics) if topics is not None else None
        count = 0
        last_time: int | None = None
        try:
            if self._summary is not None:
                records = SeekingReader(self._stream).iter_messages(
                    topics=wanted, log_time_order=True
                )
            else:
                records = NonSeekingReader(self._stream).iter_messages(
                    topics=wanted, log_time_order=False
                )
            for schema, channel, record in records:
                self._channels.setdefault(channel.id, (channel, schema))
                count += 1
                last_time = record.log_time
                yield channel, schema, record
        except (McapError, EOFError, ValueError, KeyError, OSError, RuntimeError) as err:
            where = f"after {count} messages" + (
                f" (log time {last_time} ns)" if last_time is not None else ""
            )
            self.warnings.append(f"{self.path}: reading stopped {where}: {describe_exception(err)}")

    def decode(self, message: RawMessage) -> Any:
        decoder = self._decoders.get(message.channel)
        if decoder is None:
            channel, schema = self._channels[message.channel]
            for factory in self._factories:
                decoder = factory.decoder_for(channel.message_encoding, schema)
                if decoder is not None:
                    break
            if decoder is None:
                raise LogOpenError(
                    self.path,
                    f"topic {channel.topic}: no decoder for message encoding "
                    f"{channel.message_encoding!r}",
                )
            self._decoders[message.channel] = decoder
        return decoder(bytes(message.data))

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> McapLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def _schema_name(schema: Schema | None) -> str:
    return schema.name if schema is not None and schema.name else "(no schema)"
