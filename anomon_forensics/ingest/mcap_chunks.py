"""An indexed MCAP read chunk by chunk, each chunk's CRC checked, a damaged chunk skipped.

The ``mcap`` library's seeking reader stops at the first chunk that fails to decompress and
does not check CRCs unless asked, and then stops at the first mismatch too. A forensic read
wants the opposite: every chunk that is intact, in log-time order, and a warning naming each
one that is not (its byte offset and log-time span), so a single damaged chunk costs only
its own messages. Records are parsed by the library (``Chunk.read``, ``breakup_chunk``);
only the order in which chunks are visited and what happens on damage is ours.
"""

from __future__ import annotations

import heapq
import zlib
from collections.abc import Callable, Collection, Iterator
from typing import IO

from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, ChunkIndex, Footer, Message, MessageIndex, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.summary import Summary

from anomon_forensics.errors import describe_exception

Record = tuple[Schema | None, Channel, Message]
#: Opcode byte and record length that precede a chunk record's body.
RECORD_PREFIX = 1 + 8


#: Footer record (opcode, length, two offsets, CRC) and the closing magic.
FOOTER_SIZE, MAGIC_SIZE = 1 + 8 + 8 + 8 + 4, 8


def summary_crc_ok(stream: IO[bytes], file_size: int) -> bool:
    """Whether the summary section matches the CRC its footer gives (True when the writer
    stored none). The CRC runs over the summary and the footer up to the CRC field."""
    footer_at = file_size - FOOTER_SIZE - MAGIC_SIZE
    stream.seek(footer_at)
    footer = next(StreamReader(stream, skip_magic=True, record_size_limit=file_size).records)
    if not isinstance(footer, Footer) or footer.summary_crc == 0 or footer.summary_start == 0:
        return True
    if not 0 < footer.summary_start <= footer_at:
        return False
    stream.seek(footer.summary_start)
    covered = stream.read(footer_at + FOOTER_SIZE - 4 - footer.summary_start)
    return zlib.crc32(covered) == footer.summary_crc


def indexed_messages(
    stream: IO[bytes],
    summary: Summary,
    topics: Collection[str] | None,
    file_size: int,
    warn: Callable[[str], None],
) -> Iterator[Record]:
    """The messages of ``topics`` (all when None) in log-time order, from every chunk the
    summary indexes that reads back intact; ``warn`` hears of every chunk that does not."""
    wanted = None if topics is None else set(topics)
    chunks = sorted(
        summary.chunk_indexes, key=lambda c: (c.message_start_time, c.chunk_start_offset)
    )
    pending: list[tuple[int, int, int, Record]] = []
    loaded = 0
    while loaded < len(chunks) or pending:
        while loaded < len(chunks) and (
            not pending or chunks[loaded].message_start_time <= pending[0][0]
        ):
            found = _chunk_messages(stream, chunks[loaded], summary, file_size, warn)
            for index, record in enumerate(found):
                _, channel, message = record
                if wanted is None or channel.topic in wanted:
                    key = (message.log_time, chunks[loaded].chunk_start_offset, index, record)
                    heapq.heappush(pending, key)
            loaded += 1
        if pending:
            yield heapq.heappop(pending)[3]


def _chunk_messages(
    stream: IO[bytes],
    index: ChunkIndex,
    summary: Summary,
    file_size: int,
    warn: Callable[[str], None],
) -> list[Record]:
    """The messages of one chunk, or none (with a warning) when it is damaged."""
    where = (
        f"chunk at byte {index.chunk_start_offset} (log time {index.message_start_time}.."
        f"{index.message_end_time} ns)"
    )
    if index.chunk_start_offset + index.chunk_length > file_size:
        warn(f"{where} lies past the end of the file (cut short?); its messages were skipped")
        return []
    try:
        stream.seek(index.chunk_start_offset + RECORD_PREFIX)
        chunk = Chunk.read(ReadDataStream(stream))
        records = breakup_chunk(chunk, validate_crc=True)
    except Exception as err:  # any damage inside a chunk: decompression, CRC, record layout
        warn(f"{where} is damaged ({describe_exception(err)}); its messages were skipped")
        return []
    out: list[Record] = []
    unknown = 0
    for record in records:
        if isinstance(record, Message):
            channel = summary.channels.get(record.channel_id)
            if channel is None:
                unknown += 1
                continue
            out.append((summary.schemas.get(channel.schema_id), channel, record))
    if unknown:
        warn(f"{where}: {unknown} messages of channels the summary does not list were skipped")
    return out


def indexed_topic_spans(
    stream: IO[bytes], summary: Summary, file_size: int
) -> dict[str, tuple[int, int, int]] | None:
    """``topic -> (count, first log time, last log time)`` from the summary's statistics and
    the chunks' message indexes, without reading a chunk; None where the file lacks them."""
    statistics = summary.statistics
    if statistics is None or not summary.chunk_indexes:
        return None
    spans: dict[int, list[int]] = {}
    for index in summary.chunk_indexes:
        for channel_id, offset in index.message_index_offsets.items():
            stream.seek(offset)
            reader = StreamReader(stream, skip_magic=True, record_size_limit=file_size)
            record = next(reader.records)
            if not isinstance(record, MessageIndex):
                return None
            times = [timestamp for timestamp, _ in record.records]
            if times:
                low, high = min(times), max(times)
                span = spans.setdefault(channel_id, [low, high])
                span[0], span[1] = min(span[0], low), max(span[1], high)
    out: dict[str, tuple[int, int, int]] = {}
    for channel_id, channel in summary.channels.items():
        count = statistics.channel_message_counts.get(channel_id, 0)
        if count and channel_id not in spans:
            return None  # counted messages the indexes do not place: scan instead
        if count:
            first, last = spans[channel_id]
            previous = out.get(channel.topic)
            if previous is not None:  # one topic on several channels
                count += previous[0]
                first, last = min(first, previous[1]), max(last, previous[2])
            out[channel.topic] = (count, first, last)
    return out
