"""Open any supported log, telling the container by its content rather than its name."""

from __future__ import annotations

from pathlib import Path

from anomon_forensics.errors import LogOpenError

from .base import LogReader
from .mcap_log import McapLog
from .rosbags_log import RosbagsLog

MCAP_MAGIC = b"\x89MCAP0\r\n"
ROSBAG1_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


def sniff_format(path: Path) -> str:
    """``"mcap"``, ``"ros1"`` or ``"ros2"`` from the file's first bytes or the folder's files.

    Raises :class:`LogOpenError` when the path is missing, empty or not a known log.
    """
    if not path.exists():
        raise LogOpenError(path, "no such file or folder")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise LogOpenError(path, "folder has no metadata.yaml, so it is not a ROS 2 bag")
        return "ros2"
    if not path.is_file():  # reading a FIFO or a device would block or never end
        raise LogOpenError(path, "not a regular file (a FIFO, device or socket)")
    try:
        with path.open("rb") as stream:
            head = stream.read(16)
    except OSError as err:
        raise LogOpenError(path, f"cannot read: {err.strerror}") from err
    if not head:
        raise LogOpenError(path, "file is empty")
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(ROSBAG1_MAGIC):
        return "ros1"
    if head.startswith(SQLITE_MAGIC):
        if (path.parent / "metadata.yaml").is_file():
            return "ros2-file"
        raise LogOpenError(path, "an sqlite3 ROS 2 bag file needs its folder with metadata.yaml")
    raise LogOpenError(path, "not an MCAP file, ROS 1 bag or ROS 2 bag folder")


def open_log(path: Path | str) -> LogReader:
    """Open a log for reading: an MCAP file, a ROS 1 bag, or a ROS 2 bag folder.

    An sqlite3 storage file inside a ROS 2 bag folder opens its folder. Close the reader when done
    (it is a context manager).
    """
    path = Path(path)
    kind = sniff_format(path)
    if kind == "mcap":
        try:
            return McapLog(path)
        except Exception as err:
            raise LogOpenError(path, f"cannot read as MCAP: {err}") from err
    if kind == "ros1":
        return RosbagsLog(path, "ros1 bag")
    if kind == "ros2-file":
        return RosbagsLog(path.parent, "ros2 bag")
    return RosbagsLog(path, "ros2 bag")
