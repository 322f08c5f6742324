"""Write drive logs in every supported container, through the real writer libraries.

Messages are given as nested dicts with ROS 2 field names (``header.stamp.sec`` /
``nanosec``); fields left out take their type's zero value. Used by the simulator and by
the test fixtures.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, Literal

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as McapRos2Writer
from rosbags.interfaces import Connection, Nodetype
from rosbags.rosbag1 import Writer as Bag1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Bag2Writer
from rosbags.typesys.store import Typestore

from .msgtypes import typestore_for

LogFormat = Literal["mcap", "mcap-ros1", "ros1", "ros2", "ros2-mcap"]
FORMATS: tuple[str, ...] = ("mcap", "mcap-ros1", "ros1", "ros2", "ros2-mcap")

_BASE_ZERO: dict[str, Any] = {"string": "", "bool": False, "float32": 0.0, "float64": 0.0}
_NUMPY_TYPES = {
    "uint8": np.uint8,
    "int8": np.int8,
    "uint16": np.uint16,
    "int16": np.int16,
    "uint32": np.uint32,
    "int32": np.int32,
    "uint64": np.uint64,
    "int64": np.int64,
    "float32": np.float32,
    "float64": np.float64,
    "byte": np.uint8,
    "char": np.uint8,
}


def build_message(store: Typestore, msgtype: str, values: Mapping[str, Any]) -> Any:
    """A rosbags message object of ``msgtype`` from a (partial) nested dict."""
    fields: Any = store.fielddefs[msgtype][1]
    kwargs: dict[str, Any] = {}
    for name, (nodetype, desc) in fields:
        given = values.get(name)
        if name == "stamp" and msgtype.endswith("Header") and given is None:
            given = {}
        if nodetype == Nodetype.NAME:
            kwargs[name] = build_message(store, desc, given or {})
        elif nodetype == Nodetype.BASE:
            base = desc[0]
            kwargs[name] = given if given is not None else _BASE_ZERO.get(base, 0)
        else:  # arrays and sequences
            (sub_type, sub_desc), _length = desc
            if sub_type == Nodetype.BASE and sub_desc[0] in _NUMPY_TYPES:
                dtype = _NUMPY_TYPES[sub_desc[0]]
                if isinstance(given, (bytes, bytearray, memoryview)):
                    kwargs[name] = np.frombuffer(given, dtype=dtype)
                else:
                    kwargs[name] = np.asarray(given if given is not None else [], dtype=dtype)
            elif sub_type == Nodetype.NAME:
                kwargs[name] = [build_message(store, sub_desc, v) for v in (given or [])]
            else:
                kwargs[name] = list(given or [])
    return store.types[msgtype](**kwargs)


class LogWriter:
    """Writes one log. ``fmt``:

    - ``mcap``: MCAP with ROS 2 CDR messages (mcap-ros2-support's writer);
    - ``mcap-ros1``: MCAP with ROS 1 messages (mcap's writer, ros1msg schemas);
    - ``ros1``: a ROS 1 ``.bag`` (rosbags);
    - ``ros2`` / ``ros2-mcap``: a ROS 2 bag folder with sqlite3 / mcap storage (rosbags).

    ``chunk_size`` (bytes) applies to the MCAP formats and to ROS 1 bags.
    """

    def __init__(
        self, path: Path | str, fmt: LogFormat = "mcap", *, chunk_size: int = 1024 * 1024
    ) -> None:
        if fmt not in FORMATS:
            raise ValueError(f"unknown log format {fmt!r}; expected one of {', '.join(FORMATS)}")
        self.path = Path(path)
        self.fmt = fmt
        self.store = typestore_for(1 if fmt in ("ros1", "mcap-ros1") else 2)
        self._topics: dict[str, tuple[str, Any]] = {}
        self._stream: Any = None
        if fmt == "mcap":
            self._stream = self.path.open("wb")
            self._ros2 = McapRos2Writer(
                self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD
            )
        elif fmt == "mcap-ros1":
            self._stream = self.path.open("wb")
            self._mcap = McapWriter(
                self._stream, chunk_size=chunk_size, compression=CompressionType.LZ4
            )
            self._mcap.start(profile="ros1", library="anomon-forensics")
        elif fmt == "ros1":
            self._bag1 = Bag1Writer(self.path)
            self._bag1.chunk_threshold = chunk_size
            self._bag1.open()
        else:
            plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
            self._bag2 = Bag2Writer(self.path, version=9, storage_plugin=plugin)
            self._bag2.open()

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Declare a topic; ``msgtype`` as ``pkg/msg/Name``."""
        if self.fmt == "mcap":
            msgdef, _ = self.store.generate_msgdef(msgtype, ros_version=2)
            handle: Any = self._ros2.register_msgdef(msgtype.replace("/msg/", "/"), msgdef)
        elif self.fmt == "mcap-ros1":
            msgdef, _ = self.store.generate_msgdef(msgtype)
            schema = self._mcap.register_schema(
                msgtype.replace("/msg/", "/"), "ros1msg", msgdef.encode()
            )
            handle = self._mcap.register_channel(topic, "ros1", schema)
        elif self.fmt == "ros1":
            handle = self._bag1.add_connection(topic, msgtype, typestore=self.store)
        else:
            handle = self._bag2.add_connection(topic, msgtype, typestore=self.store)
        self._topics[topic] = (msgtype, handle)

    def write(self, topic: str, log_time_ns: int, message: Mapping[str, Any]) -> None:
        msgtype, handle = self._topics[topic]
        if self.fmt == "mcap":
            self._ros2.write_message(topic, handle, dict(message), log_time=log_time_ns)
            return
        built = build_message(self.store, msgtype, message)
        if self.fmt == "mcap-ros1":
            data = self.store.serialize_ros1(built, msgtype)
            self._mcap.add_message(handle, log_time_ns, bytes(data), log_time_ns)
        elif self.fmt == "ros1":
            self._bag1.write(handle, log_time_ns, self.store.serialize_ros1(built, msgtype))
        else:
            assert isinstance(handle, Connection)
            self._bag2.write(handle, log_time_ns, self.store.serialize_cdr(built, msgtype))

    def close(self) -> None:
        if self.fmt == "mcap":
            self._ros2.finish()  # type: ignore[no-untyped-call]
        elif self.fmt == "mcap-ros1":
            self._mcap.finish()  # type: ignore[no-untyped-call]
        elif self.fmt == "ros1":
            self._bag1.close()
        else:
            self._bag2.close()
        if self._stream is not None:
            self._stream.close()

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def stamp(ns: int) -> dict[str, int]:
    """A ROS time dict from integer nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
