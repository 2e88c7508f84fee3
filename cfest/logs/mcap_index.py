"""An indexed MCAP file's chunks, read through its chunk and message indexes.

`read_indexed_mcap` fills the `RawMessages` buffers of the topics to decode
from a seekable MCAP file without a loop per message: each chunk holding a
wanted channel is read with its message index records in one read, threads
decompress it and check its CRC (`chunk_records`), and the messages are cut
out of it with vectorized gathers at the offsets the indexes give
(`index_entries`). `cfest.logs.mcap_direct` shares the chunk and index
parsing to decode the chunks straight into arrays instead.
"""

from __future__ import annotations

import os
import threading
from array import array
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from isal.isal_zlib import crc32  # zlib's CRC-32, about 5x faster

from cfest.logs.copy_kernel import copy_runs
from cfest.logs.records import RawMessages

# MCAP record layout (https://mcap.dev/spec): opcode u8, content length u64, content.
_MCAP_CHUNK, _MCAP_MESSAGE, _MCAP_MESSAGE_INDEX = 0x06, 0x05, 0x07
_MESSAGE_HEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, log and publish time


@dataclass(slots=True)
class IndexedMessages:
    """Messages of an MCAP file gathered through its chunk and message indexes.

    Attributes:
        first_seen: Channel ids in the order of their first message in the file.
        topics: Per topic: the messages back to back (uint8), their sizes and
            log times (int64), in file order (as ``iter_messages(log_time_order=False)``).
    """

    first_seen: list[int]
    topics: dict[str, tuple[bytearray, np.ndarray, np.ndarray]]

    def fill(self, raw: RawMessages, with_data: bool = True) -> None:
        """Put a topic's messages (or only their log times) into its buffer."""
        data, sizes, times = self.topics.pop(raw.topic, (bytearray(), _EMPTY, _EMPTY))
        if with_data:
            raw.data, raw.sizes = data, array("q", sizes.astype(np.int64).tobytes())
        raw.log_time = array("q", times.astype(np.int64).tobytes())


_EMPTY = np.zeros(0, dtype=np.int64)


def wanted_chunks(summary: Any, wanted: set[str]) -> tuple[dict[int, str], list[Any]] | None:
    """The wanted channels (id to topic) and, in file order, the chunks holding any.

    None when the file cannot be read through its indexes (no summary,
    statistics or chunk index, or a chunk without message indexes).
    """
    if summary is None or summary.statistics is None or not summary.chunk_indexes:
        return None
    channels = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in wanted}
    chunks = []
    for chunk in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if chunk.message_index_length == 0:
            return None  # no message index: the chunk may hold wanted messages
        if any(cid in channels for cid in chunk.message_index_offsets):
            chunks.append(chunk)
    return channels, chunks


def read_indexed_mcap(stream: Any, summary: Any, wanted: set[str]) -> IndexedMessages | None:
    """The messages of the wanted topics of a seekable MCAP file, without a loop per message.

    Each chunk holding a wanted channel is read with its message index records
    in one read; threads decompress it, check its CRC and cut the messages of
    the wanted channels out of it with vectorized gathers at the offsets the
    indexes give. None when the file does not allow it (no chunk indexes, no
    statistics, a chunk without message indexes, counts that do not match the
    statistics, an unknown compression, a CRC that does not match, an index
    pointing at something else than a message of its channel): the caller
    then reads record by record, and reports a damaged file as it always does.
    """
    plan = wanted_chunks(summary, wanted)
    if plan is None:
        return None
    channels, chunks = plan
    pieces: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
    first: dict[int, tuple[int, int]] = {}
    found = dict.fromkeys(channels, 0)
    for chunk, got in zip(chunks, _map_chunks(stream, chunks, channels), strict=True):
        if got is None:
            return None
        for topic, (data, sizes, times, seen) in got.items():
            pieces.setdefault(topic, []).append((data, sizes, times))
            for cid, (count, offset) in seen.items():
                found[cid] += count
                first.setdefault(cid, (chunk.chunk_start_offset, offset))
    counts = summary.statistics.channel_message_counts
    if any(found[cid] != counts.get(cid, 0) for cid in channels):
        return None  # messages outside chunks, or indexes that miss some
    topics = {topic: _join(parts) for topic, parts in pieces.items()}
    return IndexedMessages(sorted(first, key=first.__getitem__), topics)


def _map_chunks(stream: Any, chunks: list[Any], channels: dict[int, str]) -> Iterator[Any]:
    """`_cut_chunk` of each chunk, in order: read here, cut in threads, a few chunks ahead."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(worker_count()) as pool:
        pending: list[Any] = []
        for chunk in chunks:
            blob = read_chunk(stream, chunk)
            pending.append(pool.submit(_cut_chunk, blob, chunk, channels))
            if len(pending) >= CHUNKS_AHEAD:
                yield pending.pop(0).result()
        for future in pending:
            yield future.result()


CHUNKS_AHEAD = 8  # chunks read ahead of the one being collected: bounds memory


def worker_count() -> int:
    """Threads to decompress and cut chunks with: the usable cores, at most 4."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return min(cores or 1, 4)


def read_chunk(stream: Any, chunk: Any, into: bytearray | None = None) -> bytes | memoryview:
    """A chunk record and the message index records after it, in one read.

    With `into` (grown as needed), the bytes are read into it and a view of them
    is returned: a buffer used again for every chunk costs no allocation and no
    page faults, about half the time of a read of a megabyte.
    """
    stream.seek(chunk.chunk_start_offset)
    size = chunk.chunk_length + chunk.message_index_length
    if into is None:
        return stream.read(size)
    if len(into) < size:
        into.extend(bytes(size - len(into)))
    view = memoryview(into)[:size]
    got = stream.readinto(view)
    return view if got == size else view[:got]


def _join(
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
) -> tuple[bytearray, np.ndarray, np.ndarray]:
    """Concatenate per-chunk pieces into one buffer (one copy, no zero fill)."""
    sizes = np.concatenate([p[1] for p in parts])
    times = np.concatenate([p[2] for p in parts])
    return bytearray().join([p[0] for p in parts]), sizes, times


def _decompress(
    compression: str, data: bytes | memoryview, size: int, reuse: bool = False
) -> bytes | memoryview | None:
    """The decompressed bytes; with `reuse`, a zstd chunk goes into this thread's scratch
    buffer (valid until the thread's next call) instead of new memory."""
    if compression == "":
        return bytes(data)
    if compression == "zstd" and reuse:
        out = _scratch(size)
        reader = _zstd().stream_reader(data)
        got = 0
        while got < size:
            n = reader.readinto(out[got:])
            if n == 0:
                break
            got += n
        return out[:got] if reader.read(1) == b"" else None  # nothing may follow
    if compression == "zstd":
        return _zstd().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    return None


_local = threading.local()


def _zstd() -> Any:
    """This thread's zstd decompressor (one per thread: they are not shared safely)."""
    decompressor = getattr(_local, "zstd", None)
    if decompressor is None:
        import zstandard

        decompressor = _local.zstd = zstandard.ZstdDecompressor()
    return decompressor


def _scratch(size: int) -> memoryview:
    """This thread's reusable buffer, of at least `size` bytes, as a view of `size` bytes."""
    buf = getattr(_local, "scratch", None)
    if buf is None or len(buf) < size:
        buf = _local.scratch = bytearray(size)
    return memoryview(buf)[:size]


def _windows(buf: np.ndarray, width: int) -> np.ndarray:
    """(len - width + 1, width) read-only view: row i is ``buf[i : i + width]``."""
    return np.ndarray((len(buf) - width + 1, width), np.uint8, buf, 0, (1, 1))


def _u64(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    """(n,) little-endian uint64 read at byte offsets `at` of `buf`, as int64."""
    return _windows(buf, 8)[at].view("<u8")[:, 0].astype(np.int64)


def chunk_records(blob: bytes | memoryview, chunk: Any, reuse: bool = False) -> np.ndarray | None:
    """The decompressed, CRC-checked records of a chunk record, or None.

    With `reuse`, the records may be in this thread's scratch buffer: valid until
    its next `chunk_records` call.
    """
    at = 1 + 8 + 8 + 8 + 8  # opcode, length, start and end time, uncompressed size
    crc = int.from_bytes(blob[at : at + 4], "little")
    name_length = int.from_bytes(blob[at + 4 : at + 8], "little")
    compression = bytes(blob[at + 8 : at + 8 + name_length]).decode(errors="replace")
    start = at + 8 + name_length + 8
    length = int.from_bytes(blob[start - 8 : start], "little")
    if blob[:1] != bytes([_MCAP_CHUNK]) or compression != chunk.compression:
        return None
    if start + length > len(blob):
        return None
    records = _decompress(
        compression, memoryview(blob)[start : start + length], chunk.uncompressed_size, reuse
    )
    if records is None or len(records) != chunk.uncompressed_size:
        return None
    if crc != 0 and crc32(records) != crc:
        return None
    return np.frombuffer(records, dtype=np.uint8)


def index_entries(blob: bytes, chunk: Any, where: int) -> tuple[int, int] | None:
    """Where the entries of the message index record at file offset `where` start
    in `blob` (`read_chunk`), and how many (log time, offset) pairs it holds;
    None if no such record is there."""
    o = where - chunk.chunk_start_offset
    if o < 0 or o + 15 > len(blob) or blob[o] != _MCAP_MESSAGE_INDEX:
        return None
    n = int.from_bytes(blob[o + 11 : o + 15], "little") // 16
    if o + 15 + 16 * n > len(blob):
        return None
    return o + 15, n


def _cut_chunk(blob: bytes, chunk: Any, channels: dict[int, str]) -> Any:
    """Per wanted topic in a chunk: (data, sizes, log times, {channel: (count, first offset)})."""
    buf = chunk_records(blob, chunk)
    if buf is None:
        return None
    by_topic: dict[str, list[tuple[int, np.ndarray]]] = {}
    for cid, where in chunk.message_index_offsets.items():
        if cid not in channels:
            continue
        at = index_entries(blob, chunk, where)
        if at is None:
            return None
        entries = np.frombuffer(blob, dtype="<u8", count=2 * at[1], offset=at[0])
        by_topic.setdefault(channels[cid], []).append(
            (cid, np.sort(entries[1::2].astype(np.int64)))
        )
    out = {}
    for topic, lists in by_topic.items():
        offsets = np.concatenate([x[1] for x in lists])
        cids = np.concatenate([np.full(len(x[1]), x[0]) for x in lists])
        if len(lists) > 1:  # channels sharing a topic: file order
            order = np.argsort(offsets, kind="stable")
            offsets, cids = offsets[order], cids[order]
        got = _cut_messages(buf, offsets, cids)
        if got is None:
            return None
        seen = {cid: (len(x), int(x[0])) for cid, x in lists if len(x)}
        out[topic] = (*got, seen)
    return out


def _cut_messages(buf: np.ndarray, offsets: np.ndarray, cids: np.ndarray) -> Any:
    """(data, sizes, log times) of the message records at `offsets`, or None if they are not."""
    if len(offsets) == 0:
        return np.zeros(0, np.uint8), _EMPTY, _EMPTY
    if offsets.min() < 0 or offsets.max() + _MESSAGE_HEAD > len(buf):
        return None
    lengths = _u64(buf, offsets + 1)
    ends = offsets + 9 + lengths
    channel = buf[offsets + 9].astype(np.int64) | (buf[offsets + 10].astype(np.int64) << 8)
    if (buf[offsets] != _MCAP_MESSAGE).any() or (channel != cids).any():
        return None
    if (lengths < _MESSAGE_HEAD - 9).any() or ends.max() > len(buf):
        return None
    times = _u64(buf, offsets + 15)
    sizes = lengths - (_MESSAGE_HEAD - 9)
    starts = offsets + _MESSAGE_HEAD
    if (sizes == sizes[0]).all():  # one size: one strided gather
        if sizes[0] == 0:
            return np.zeros(0, np.uint8), sizes, times
        rows = _windows(buf, int(sizes[0]))[starts]
        return rows.reshape(-1), sizes, times
    data = np.empty(int(sizes.sum()), dtype=np.uint8)
    copy_runs(buf, starts, sizes, data)  # no index of every byte, as numpy would build
    return data, sizes, times
