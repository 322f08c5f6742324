"""MCAP files, through the ``mcap`` reader and its ROS 1, ROS 2 and JSON decoders."""

from __future__ import annotations

import io
import json
from collections.abc import Callable, Collection, Iterator
from contextlib import redirect_stderr
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from mcap.decoder import DecoderFactory
from mcap.reader import NonSeekingReader, SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.summary import Summary
from mcap_ros1.decoder import DecoderFactory as Ros1DecoderFactory
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

from anomon_forensics.errors import DecodeError, LogOpenError, describe_exception

from .base import RawMessage
from .mcap_chunks import indexed_messages, indexed_topic_spans, summary_crc_ok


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

    With a summary section the reader seeks chunk by chunk in log-time order, checks each
    chunk's CRC and skips (with a warning naming it) every chunk that is damaged. Without one
    (a recording cut off before its footer) it reads the file front to back, checking CRCs,
    and stops at the first damaged record, recording in ``warnings`` where it stopped.
    """

    format_name = "mcap"

    def __init__(self, path: Path) -> None:
        self.path = path
        self.warnings: list[str] = []
        self._stream: IO[bytes] = path.open("rb")
        self._size = path.stat().st_size
        self._factories: list[DecoderFactory] = [
            Ros2DecoderFactory(),
            Ros1DecoderFactory(),
            JsonDecoderFactory(),
        ]
        self._decoders: dict[int, Callable[[bytes], Any]] = {}
        self._channels: dict[int, tuple[Channel, Schema | None]] = {}
        self._topic_types: dict[str, str] | None = None
        self._summary: Summary | None = None
        try:
            if summary_crc_ok(self._stream, self._size):
                self._stream.seek(0)  # the reader checks the magic where the stream stands
                reader = SeekingReader(self._stream, record_size_limit=self._size)
                self._summary = reader.get_summary()
            else:
                self._warn("its summary section fails its CRC; read front to back instead")
        except Exception:  # a damaged or missing footer or summary: fall back to a linear read
            self._summary = None
        self._open_warnings = list(self.warnings)
        if self._summary is not None and not self._summary.chunk_indexes:
            self._summary = None  # unchunked: the seeking reader would sort all of it in memory
        if self._summary is not None:
            for channel in self._summary.channels.values():
                schema = self._summary.schemas.get(channel.schema_id)
                self._channels[channel.id] = (channel, schema)

    def indexed_spans(self) -> dict[str, tuple[int, int, int]] | None:
        """``topic -> (count, first, last log time)`` from the file's index, without reading
        the messages; None when the file has no usable index."""
        if self._summary is None:
            return None
        try:
            return indexed_topic_spans(self._stream, self._summary, self._size)
        except Exception:  # a damaged index: the caller scans instead
            return None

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
        self.warnings[:] = self._open_warnings
        self._stream.seek(0)
        wanted = list(topics) if topics is not None else None
        count = 0
        last_time: int | None = None
        try:
            if self._summary is not None:
                records = indexed_messages(
                    self._stream, self._summary, wanted, self._size, self._warn
                )
            else:
                records = NonSeekingReader(
                    self._stream, validate_crcs=True, record_size_limit=self._size
                ).iter_messages(topics=wanted, log_time_order=False)
            for schema, channel, record in records:
                self._channels.setdefault(channel.id, (channel, schema))
                count += 1
                last_time = record.log_time
                yield channel, schema, record
        except Exception as err:  # damage met by the library's record parsers, of any kind
            where = f"after {count} messages" + (
                f" (log time {last_time} ns)" if last_time is not None else ""
            )
            self._warn(f"reading stopped {where}: {describe_exception(err)}")

    def _warn(self, text: str) -> None:
        self.warnings.append(f"{self.path}: {text}")

    def decode(self, message: RawMessage) -> Any:
        decoder = self._decoders.get(message.channel)
        if decoder is None:
            decoder = self._decoder_for(message)
            self._decoders[message.channel] = decoder
        try:
            return decoder(bytes(message.data))
        except Exception as err:  # a damaged payload, whatever the decoder makes of it
            raise DecodeError(self.path, message.topic, describe_exception(err)) from None

    def _decoder_for(self, message: RawMessage) -> Callable[[bytes], Any]:
        channel, schema = self._channels[message.channel]
        for factory in self._factories:
            try:  # the ROS 2 schema parser prints its complaints: they go in the error
                with redirect_stderr(io.StringIO()):
                    decoder = factory.decoder_for(channel.message_encoding, schema)
            except Exception as err:  # a damaged schema record
                problem = f"cannot read its schema: {describe_exception(err)}"
                raise DecodeError(self.path, channel.topic, problem) from None
            if decoder is not None:
                return decoder
        raise LogOpenError(
            self.path,
            f"topic {channel.topic}: no decoder for message encoding {channel.message_encoding!r}",
        )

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
