"""A ROS 1 bag whose index is missing or damaged, recovered in memory as ``rosbag reindex``
would recover it, without writing to the bag.

A recording that was never closed (the recorder killed, the disk full) has chunks but no
index at its end, and its header says so (``index_pos`` 0, or no chunks). rosbags refuses
such a bag. :class:`RecoveringReader` is rosbags' own ROS 1 reader; when the index cannot
be used it walks the bag's records from the front instead, with rosbags' record parsers,
and builds the same in-memory index (connections, chunks, per-connection message offsets)
the reader would have read from the file. It stops at the first record that does not
parse, so a bag cut short inside its last chunk keeps every chunk before it.
"""

from __future__ import annotations

import os
from collections import defaultdict
from io import BytesIO
from typing import BinaryIO

from rosbags.interfaces import Connection
from rosbags.rosbag1.reader import (
    Chunk,
    ChunkInfo,
    Header,
    IndexData,
    Reader,
    ReaderError,
    RecordType,
    decompressors,
    read_bytes,
    read_uint32,
)


class RecoveringReader(Reader):
    """rosbags' ROS 1 reader that rebuilds a missing or damaged index from the records.

    ``recovered`` says what was rebuilt (None: the bag's own index was used)."""

    recovered: str | None = None

    def open(self) -> None:
        try:
            super().open()
        except ReaderError as err:
            problem = str(err.args[0]) if err.args else "damaged"
            if "index" not in problem.lower() and "Header could not" not in problem:
                raise
            self._recover(f"its index is unusable ({problem.rstrip('.')})")
            return
        if not self.chunk_infos and self._has_records():
            self.close()
            self._recover("its header lists no chunks though it holds records")

    def _has_records(self) -> bool:
        """Whether anything follows the bag header record (a bag with no chunks has none)."""
        assert self.bio is not None
        size = os.fstat(self.bio.fileno()).st_size
        self.bio.seek(0)
        self.bio.readline()
        Header.read(self.bio)
        self.bio.seek(read_uint32(self.bio), os.SEEK_CUR)
        return self.bio.tell() < size

    def _recover(self, why: str) -> None:
        self.bio = self.path.open("rb")
        try:
            messages = self._walk()
        except BaseException:
            self.bio.close()
            self.bio = None
            raise
        self.recovered = (
            f"{why}; recovered in memory from the records, as rosbag reindex would: "
            f"{len(self.chunks)} chunks, {messages} messages"
        )

    def _walk(self) -> int:
        """Read every record from the front; fill the reader's index. Returns messages."""
        bio = self.bio
        assert bio is not None
        size = os.fstat(bio.fileno()).st_size
        bio.readline()  # the magic line, already checked by the reader
        Header.read(bio, RecordType.BAGHEADER)
        bio.seek(read_uint32(bio), os.SEEK_CUR)
        connections: dict[int, Connection] = {}
        indexes: dict[int, list[IndexData]] = defaultdict(list)
        self.chunks, self.chunk_infos = {}, []
        messages = 0
        while bio.tell() < size:
            position = bio.tell()
            try:
                header = Header.read(bio)
                datasize = read_uint32(bio)
                datapos = bio.tell()
                if datapos + datasize > size:
                    break  # cut short inside this record
                if header.get_uint8("op") == RecordType.CHUNK:
                    chunk = self._chunk(header, datasize, datapos)
                    found = self._chunk_records(chunk, position, connections, indexes)
                    messages += found
                elif header.get_uint8("op") == RecordType.CONNECTION:
                    bio.seek(position)
                    connection = self.read_connection()
                    connections.setdefault(connection.id, connection)
            except (ReaderError, KeyError, ValueError):
                break  # a damaged record: keep what came before it
            bio.seek(datapos + datasize)
        self.indexes = {cid: sorted(indexes[cid]) for cid in connections}
        self.connections = [
            Connection(*c[0:5], len(self.indexes[c.id]), *c[6:]) for c in connections.values()
        ]
        return messages

    @staticmethod
    def _chunk(header: Header, datasize: int, datapos: int) -> Chunk:
        compression = header.get_string("compression")
        if compression not in decompressors:
            raise ReaderError(f"Compression {compression!r} is not supported.")
        return Chunk(datasize, datapos, decompressors[compression])

    def _chunk_records(
        self,
        chunk: Chunk,
        position: int,
        connections: dict[int, Connection],
        indexes: dict[int, list[IndexData]],
    ) -> int:
        """Index the connection and message records of one chunk."""
        bio = self.bio
        assert bio is not None
        bio.seek(chunk.datapos)
        data = chunk.decompressor(read_bytes(bio, chunk.datasize))
        self.chunks[position] = chunk
        stream: BinaryIO = BytesIO(data)
        counts: dict[int, int] = defaultdict(int)
        start, end = 2**63 - 1, 0
        while stream.tell() < len(data):
            offset = stream.tell()
            header = Header.read(stream)
            length = read_uint32(stream)
            op = header.get_uint8("op")
            if op == RecordType.CONNECTION:
                stream.seek(offset)
                connection = self._connection_from(stream)
                connections.setdefault(connection.id, connection)
                continue
            if op == RecordType.MSGDATA:
                conn, time = header.get_uint32("conn"), header.get_time("time")
                indexes[conn].append(IndexData(time, position, offset))
                counts[conn] += 1
                start, end = min(start, time), max(end, time + 1)
            stream.seek(length, os.SEEK_CUR)
        self.chunk_infos.append(ChunkInfo(position, start, end, dict(counts)))
        return sum(counts.values())

    def _connection_from(self, stream: BinaryIO) -> Connection:
        """rosbags' connection record parser, pointed at a chunk's data."""
        saved, self.bio = self.bio, stream  # type: ignore[assignment]
        try:
            return self.read_connection()
        finally:
            self.bio = saved
