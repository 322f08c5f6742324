"""The one interface every log reader offers."""

from __future__ import annotations

from collections.abc import Collection, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol


def normalize_type(msgtype: str) -> str:
    """``sensor_msgs/msg/Image`` and ``sensor_msgs/Image`` both become ``sensor_msgs/Image``."""
    return msgtype.replace("/msg/", "/")


@dataclass(frozen=True)
class RawMessage:
    """One undecoded message as it sits in the log.

    ``log_time_ns`` is the time the recorder wrote it, in integer nanoseconds.
    ``ordinal`` counts the messages of its topic from 0 in log-time order, so a second
    pass over the log can find the same message again. ``channel`` identifies the
    connection (channel) within the log, which fixes how the bytes decode.
    """

    topic: str
    msgtype: str
    log_time_ns: int
    data: bytes | memoryview
    ordinal: int
    channel: int


class LogReader(Protocol):
    """A log container opened for reading.

    ``messages`` yields messages in log-time order and holds at most one chunk of the log
    in memory. A log damaged part-way is read up to the damage; ``warnings`` then says
    where reading stopped.
    """

    path: Path
    format_name: str
    warnings: list[str]

    def topic_types(self) -> dict[str, str]:
        """Topic name -> message type, as the log declares them."""
        ...

    def messages(self, topics: Collection[str] | None = None) -> Iterator[RawMessage]:
        """Messages of the given topics (all when ``None``) in log-time order."""
        ...

    def decode(self, message: RawMessage) -> Any:
        """The message as an object with attribute (or, for JSON, key) access."""
        ...

    def close(self) -> None: ...

    def __enter__(self) -> LogReader: ...

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None: ...
