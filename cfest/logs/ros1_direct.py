"""Read an indexed ROS 1 bag into per-topic buffers with numpy, chunk by chunk.

rosbags reads a bag's index into one Python tuple per message, then yields
the messages one at a time: about a minute for ten minutes of a 1 kHz robot.
The bag's own layout allows the same work per chunk instead. A ROS 1 bag
(v2.0) ends with its index: the connection records, then one chunk info
record per chunk. Each chunk record is followed by one index data record per
connection in it, listing every message's time and offset in the
decompressed chunk, 12 bytes an entry. An offset points at a message data
record: ``header length, header (op, conn, time), data length, data``. So a
chunk's index entries are read as one numpy array, and the messages' lengths
and bytes are gathered at those offsets (`cfest.logs.ros1_kernel`).

`scan_ros1_direct` gives the same `Scan` as `cfest.logs.scan.scan_rosbags`
(the topics and buffers planned by the same `cfest.logs.scan.plan_scan`)
over rosbags' reader (the messages in the same order: by time, ties by
connection then by place in the file), or None when the bag is not laid out
as this expects (another version, no index, a record that does not parse);
the caller then reads it with rosbags, with its errors.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

import numpy as np

from cfest.logs import ros1_kernel
from cfest.logs.copy_kernel import copy_runs
from cfest.logs.records import RawMessages
from cfest.logs.ros1_salvage import (
    MAGIC,
    Damage,
    chunk_data,
    connection_of,
    field_uint32,
    header_fields,
    read_record,
)
from cfest.logs.scan import Scan, attach_types, plan_scan

_BAG_HEADER, _INDEX_DATA, _CHUNK, _CHUNK_INFO, _CONNECTION, _MSGDATA = 3, 4, 5, 6, 7, 2
MIN_PER_CHUNK = 64  # messages per connection and chunk, on average, for this to pay
_ENTRY = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])


@dataclass(slots=True)
class _Topic:
    """One topic's messages as gathered, chunk by chunk, before they are put in order.

    Their bytes go back to back into `data`, sized at the first chunk for the
    topic's message count at that chunk's mean size (exact for messages of a
    fixed size) and grown when more come.
    """

    expected: int  # the topic's messages, by the index
    time: list[np.ndarray] = field(default_factory=list)
    conn: list[np.ndarray] = field(default_factory=list)  # each message's connection id
    sizes: list[np.ndarray] = field(default_factory=list)
    data: bytearray = field(default_factory=bytearray)
    used: int = 0  # bytes of `data` filled

    def room(self, sizes: np.ndarray, most: int) -> np.ndarray:
        """A view of the next `sizes.sum()` bytes of `data`, to fill now (the view must go
        before the next call, which may grow `data`); `sizes` are kept. The guess of
        the bytes to come is held to `most` (what the chunks left could hold)."""
        need = int(sizes.sum())
        if self.used + need > len(self.data):
            done = sum(len(s) for s in self.sizes)
            guess = min(-(-need * (self.expected - done) // max(len(sizes), 1)), most)
            size = max(self.used + guess, 2 * len(self.data), self.used + need)
            if self.data:
                self.data.extend(bytes(size - len(self.data)))
            else:  # one pass over new memory, not a zeroed copy
                self.data = bytearray(size)
        self.sizes.append(sizes)
        self.used += need
        return np.frombuffer(self.data, dtype=np.uint8, count=need, offset=self.used - need)


def scan_ros1_direct(
    path: Path, requested: Sequence[str] | None, *, times_only: bool = False
) -> Scan | None:
    """The scan of an intact, indexed ROS 1 bag, or None when rosbags should read it.

    Raises:
        TopicNotFound: A requested topic is absent.
        DataError: A requested topic has a type cfest does not decode.
    """
    try:
        with path.open("rb") as f:
            return _scan(f, path, requested, times_only)
    except (Damage, struct.error, KeyError, ValueError, IndexError, OSError, EOFError):
        return None


def _scan(
    f: BinaryIO, path: Path, requested: Sequence[str] | None, times_only: bool
) -> Scan | None:
    if f.read(len(MAGIC)) != MAGIC:
        return None
    header, _ = _read(f, _BAG_HEADER)
    if header.get("encryptor"):
        return None
    index_pos = struct.unpack("<Q", header["index_pos"])[0]
    conn_count = field_uint32(header, "conn_count")
    chunk_count = field_uint32(header, "chunk_count")
    if index_pos == 0 or chunk_count == 0:
        return None
    f.seek(index_pos)
    conns = [connection_of(*_read(f, _CONNECTION)) for _ in range(conn_count)]
    chunks, counts, pairs = [], dict.fromkeys([c.id for c in conns], 0), 0
    for _ in range(chunk_count):
        info, data = _read(f, _CHUNK_INFO)
        count = field_uint32(info, "count")
        chunks.append((struct.unpack("<Q", info["chunk_pos"])[0], count))
        pairs += count
        listed = np.frombuffer(data, dtype="<u4", count=2 * count).reshape(count, 2).tolist()
        for conn, messages in listed:
            counts[conn] = counts.get(conn, 0) + messages
    if sum(counts.values()) < MIN_PER_CHUNK * pairs:
        return None  # small chunks: numpy's cost per call outweighs rosbags' per message
    conns = [c._replace(msgcount=counts[c.id]) for c in conns]
    scan, definitions = plan_scan(
        conns, "ros1", requested, encoding="ros1", source=str(path), times_only=times_only
    )
    topic_of = {c.id: c.topic for c in conns if c.topic in scan.raws}
    gathered = _gather(f, chunks, topic_of, counts, times_only)
    rank = {c.id: i for i, c in enumerate(conns)}
    for topic, raw in scan.raws.items():
        _fill(raw, gathered.get(topic, _Topic(0)), rank, times_only)
    if not times_only:
        attach_types(scan.raws.values(), definitions, True, str(path))
    return scan


def _gather(
    f: BinaryIO,
    chunks: list[tuple[int, int]],
    topic_of: dict[int, str],
    counts: dict[int, int],
    times_only: bool,
) -> dict[str, _Topic]:
    """The index entries and messages of the connections in `topic_of`, in file order;
    the index must hold `counts` messages of each connection."""
    gathered: dict[str, _Topic] = {}
    expected = dict.fromkeys(topic_of.values(), 0)
    for conn, topic in topic_of.items():
        expected[topic] += counts[conn]
    indexed = dict.fromkeys(counts, 0)
    layouts: dict[int, tuple[int, int, int]] = {}
    for k, (chunk_pos, conns_in_chunk) in enumerate(chunks):
        f.seek(chunk_pos)
        if times_only:  # only the index after the chunk is needed
            chunk_header, compressed = _skip(f, _CHUNK), b""
        else:
            chunk_header, compressed = _read(f, _CHUNK)
        entries = []
        for _ in range(conns_in_chunk):
            index, blob = _read(f, _INDEX_DATA)
            if index.get("ver") != b"\x01\x00\x00\x00":
                raise Damage("an index data record of another version")
            conn, count = field_uint32(index, "conn"), field_uint32(index, "count")
            if len(blob) != count * _ENTRY.itemsize:
                raise Damage("an index data record of the wrong length")
            if conn not in indexed:
                raise Damage(f"index entries for connection {conn}, which no record defines")
            indexed[conn] += count
            if conn in topic_of:
                entries.append((conn, np.frombuffer(blob, dtype=_ENTRY)))
        if not entries:
            continue
        body = None if times_only else _decompressed(chunk_header, compressed)
        for conn, entry in entries:
            topic = topic_of[conn]
            into = gathered.get(topic)
            if into is None:
                into = gathered[topic] = _Topic(expected[topic])
            into.time.append(entry["sec"].astype(np.int64) * 1_000_000_000 + entry["nsec"])
            into.conn.append(np.full(len(entry), conn, dtype=np.int64))
            if body is not None and len(entry):
                offsets = entry["offset"].astype(np.int64)
                if conn not in layouts:
                    layouts[conn] = _header_layout(body, int(offsets[0]))
                sizes = _sizes(body, offsets, conn, layouts[conn])
                room = into.room(sizes, most=(len(chunks) - k) * len(body))
                data_at = offsets + (4 + layouts[conn][0] + 4)  # past both lengths and the header
                copy_runs(body, data_at, sizes, room)
    if indexed != counts:
        raise Damage("the chunk infos and the index data disagree on message counts")
    return gathered


def _decompressed(header: dict[str, bytes], compressed: bytes) -> np.ndarray:
    body = chunk_data(header, compressed, True).getbuffer()
    data = np.frombuffer(body, dtype=np.uint8)
    if "size" in header and len(data) != field_uint32(header, "size"):
        raise Damage("a chunk decompresses to another size than its header says")
    return data


def _header_layout(body: np.ndarray, first: int) -> tuple[int, int, int]:
    """(length, op offset, conn offset) of the header of a connection's message data
    record at `first` in a chunk; every record of it, this one too, must be laid out
    the same (ROS 1 writes op, conn and time, always) and hold its op and conn there,
    as `_sizes` checks."""
    if first + 4 > len(body):
        raise Damage(_PROBLEMS[ros1_kernel.PAST_END])
    length = int.from_bytes(body[first : first + 4].tobytes(), "little")
    if first + 4 + length > len(body):
        raise Damage(_PROBLEMS[ros1_kernel.HEADER_PAST_END])
    at = _value_offsets(body[first + 4 : first + 4 + length].tobytes())
    if "op" not in at or "conn" not in at:
        raise Damage(_PROBLEMS[ros1_kernel.NOT_A_MESSAGE])
    return length, at["op"], at["conn"]


def _sizes(
    body: np.ndarray, offsets: np.ndarray, conn: int, layout: tuple[int, int, int]
) -> np.ndarray:
    """The data lengths of connection `conn`'s message data records at `offsets` in a
    chunk, whose headers have the `layout` of `_header_layout`."""
    length, op_at, conn_at = layout
    sizes, status, _ = ros1_kernel.message_sizes(
        body, offsets, conn, length, op_at, conn_at, _MSGDATA
    )
    if status != ros1_kernel.OK:
        raise Damage(_PROBLEMS[status])
    return sizes


_PROBLEMS = {
    ros1_kernel.PAST_END: "an index entry points past its chunk",
    ros1_kernel.HEADER_LENGTH: "message headers of one connection differ in length",
    ros1_kernel.NOT_A_MESSAGE: "an index entry does not point at a message of its connection",
    ros1_kernel.HEADER_PAST_END: "a message header runs past its chunk",
    ros1_kernel.DATA_PAST_END: "a message runs past its chunk",
}


def _value_offsets(blob: bytes) -> dict[str, int]:
    """Where each ``length, name=value`` field's value starts in a record header."""
    at, pos = {}, 0
    while pos < len(blob):
        (size,) = struct.unpack_from("<L", blob, pos)
        name = blob[pos + 4 : pos + 4 + size].partition(b"=")[0]
        at[name.decode("latin-1")] = pos + 4 + len(name) + 1
        pos += 4 + size
    return at


def _fill(raw: RawMessages, got: _Topic, rank: dict[int, int], times_only: bool) -> None:
    """`raw` given the topic's messages in rosbags' order: by time, then connection, then file."""
    if not got.time:
        return
    time = np.concatenate(got.time)
    conn = np.concatenate(got.conn)
    order = None
    if len(np.unique(conn)) > 1 or (np.diff(time) < 0).any():
        places = np.vectorize(rank.__getitem__, otypes=[np.int64])(conn)
        order = np.lexsort((np.arange(len(time)), places, time))
        time = time[order]
    raw.log_time.frombytes(time.astype(np.int64).tobytes())
    if times_only:
        return
    sizes = np.concatenate(got.sizes)
    del got.data[got.used :]  # sized by a guess: what it did not fill
    if order is not None:
        starts = np.cumsum(sizes) - sizes
        sizes = sizes[order]
        source = np.frombuffer(bytes(got.data), dtype=np.uint8)  # a copy to reorder from
        copy_runs(source, starts[order], sizes, np.frombuffer(got.data, np.uint8))
    raw.data, got.data = got.data, bytearray()
    raw.sizes.frombytes(sizes.astype(np.int64).tobytes())


def _skip(f: BinaryIO, op: int) -> dict[str, bytes]:
    """The next record's header fields, its data skipped; it must be an `op` record."""
    (length,) = struct.unpack("<L", f.read(4))
    if length > 1 << 20:
        raise Damage("a record header of more than 1 MiB")
    header = header_fields(f.read(length))
    (size,) = struct.unpack("<L", f.read(4))
    if header.get("op") != bytes([op]):
        raise Damage(f"expected a record of op {op}")
    f.seek(size, 1)
    return header


def _read(f: BinaryIO, op: int) -> tuple[dict[str, bytes], bytes]:
    """The next record's header fields and data; it must be an `op` record, whole."""
    record = read_record(f)
    if record is None:
        raise Damage("the file ends where a record was expected")
    header, data, complete = record
    if header["op"] != bytes([op]) or not complete:
        raise Damage(f"expected a whole record of op {op}")
    return header, data
