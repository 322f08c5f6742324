"""ROS 1 ``.bag`` files and ROS 2 bag folders (sqlite3 or mcap storage), through ``rosbags``."""

from __future__ import annotations

import heapq
import tempfile
from collections.abc import Collection, Iterator
from pathlib import Path
from types import TracebackType
from typing import Any

from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection
from rosbags.typesys import Stores, get_typestore

from anomon_forensics.errors import DecodeError, LogOpenError, describe_exception

from .base import RawMessage
from .ros1_recover import RecoveringReader


class RosbagsLog:
    """A ROS 1 bag or a ROS 2 bag folder.

    Message types come from the definitions stored in the bag; a ROS 2 bag written without
    them falls back to the standard ROS 2 types.
    """

    def __init__(self, path: Path, format_name: str) -> None:
        self.path = path
        self.format_name = format_name
        self.warnings: list[str] = []
        self._alias_dir: tempfile.TemporaryDirectory[str] | None = None
        source = path
        if format_name == "ros1 bag" and path.suffix != ".bag":
            # rosbags tells ROS 1 from ROS 2 by the ".bag" suffix; a bag renamed to anything
            # else is read through a link that has the suffix.
            self._alias_dir = tempfile.TemporaryDirectory(prefix="anomon-")
            source = Path(self._alias_dir.name) / "log.bag"
            source.symlink_to(path.resolve())
        self._open_warnings: list[str] = []
        try:
            self._reader = AnyReader([source], default_typestore=get_typestore(Stores.LATEST))
            if not self._reader.is2:  # a bag with a missing or damaged index is recovered
                self._reader.readers = [RecoveringReader(source)]
            self._reader.open()
        except Exception as err:  # rosbags raises several unrelated types for damaged bags
            raise LogOpenError(
                path, f"cannot read as a {format_name}: {describe_exception(err)}"
            ) from err
        for bag in self._reader.readers:
            if isinstance(bag, RecoveringReader) and bag.recovered:
                self._open_warnings.append(f"{path}: {bag.recovered}")
        self.warnings = list(self._open_warnings)
        self._connections: dict[int, Connection] = dict(enumerate(self._reader.connections))
        self._index_of = {id(c): i for i, c in self._connections.items()}

    def indexed_spans(self) -> dict[str, tuple[int, int, int]] | None:
        """``topic -> (count, first, last log time)`` from a ROS 1 bag's index (read when the
        bag was opened, or rebuilt in memory); None for ROS 2 bags, whose metadata gives
        counts but not each topic's span."""
        if self._reader.is2:
            return None
        out: dict[str, tuple[int, int, int]] = {}
        for bag in self._reader.readers:
            for connection in bag.connections:
                entries = getattr(bag, "indexes", {}).get(connection.id)
                if not entries:
                    continue
                count, first, last = len(entries), entries[0].time, entries[-1].time
                previous = out.get(connection.topic)
                if previous is not None:
                    count += previous[0]
                    first, last = min(first, previous[1]), max(last, previous[2])
                out[connection.topic] = (count, first, last)
        return out

    def topic_types(self) -> dict[str, str]:
        return {c.topic: c.msgtype for c in self._connections.values()}

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        self.warnings[:] = self._open_warnings
        wanted = [c for c in self._connections.values() if topics is None or c.topic in topics]
        if not wanted:
            return
        ordinals: dict[str, int] = {}
        count = 0
        last_time: int | None = None
        try:
            for connection, timestamp, rawdata in self._raw_messages(wanted):
                ordinal = ordinals.get(connection.topic, 0)
                ordinals[connection.topic] = ordinal + 1
                count += 1
                last_time = timestamp
                yield RawMessage(
                    topic=connection.topic,
                    msgtype=connection.msgtype,
                    log_time_ns=int(timestamp),
                    data=rawdata,
                    ordinal=ordinal,
                    channel=self._index_of[id(connection)],
                )
        except Exception as err:  # damage part-way: keep what was read
            where = f"after {count} messages" + (
                f" (log time {last_time} ns)" if last_time is not None else ""
            )
            self.warnings.append(f"{self.path}: reading stopped {where}: {describe_exception(err)}")

    def _raw_messages(self, wanted: list[Connection]) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, log time, bytes) in log-time order.

        For ROS 2 folders each storage file is read with its own connection list: rosbags
        matches the folder's topics to a storage's by their QoS text as well, and bags whose
        metadata.yaml QoS differs from the storage's (older rosbag2 releases) would yield
        nothing.
        """
        if not self._reader.is2:
            yield from self._reader.messages(connections=wanted)
            return
        topics = {c.topic for c in wanted}
        streams = []
        for bag in self._reader.readers:
            for storage in getattr(getattr(bag, "storage", None), "storages", []):
                own = [c for c in storage.connections if c.topic in topics]
                if own:
                    streams.append(storage.messages(own))
        if not streams:  # a storage layout this code does not know: use the public path
            yield from self._reader.messages(connections=wanted)
            return
        for connection, timestamp, rawdata in heapq.merge(*streams, key=lambda m: m[1]):
            self._register(connection)
            yield connection, timestamp, rawdata

    def _register(self, connection: Connection) -> None:
        if id(connection) not in self._index_of:
            index = len(self._connections)
            self._connections[index] = connection
            self._index_of[id(connection)] = index

    def decode(self, message: RawMessage) -> Any:
        connection = self._connections[message.channel]
        try:
            return self._reader.deserialize(bytes(message.data), connection.msgtype)
        except Exception as err:  # a damaged payload, whatever the deserializer makes of it
            raise DecodeError(self.path, message.topic, describe_exception(err)) from None

    def close(self) -> None:
        self._reader.close()
        if self._alias_dir is not None:
            self._alias_dir.cleanup()

    def __enter__(self) -> RosbagsLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
