"""The readable prefix of a ROS 1 bag whose index is missing or damaged.

A ROS 1 bag (v2.0) is a magic line then records, each ``header length,
header fields (name=value), data length, data``. The index at the end (which
rosbags needs) is the last thing written, so a recording that was cut short
has none. `salvage_ros1` walks the records from the start instead: connection
records (inside chunks or not) give the topics and their definitions, message
records the data; chunks are decompressed (none, bz2, lz4; a chunk cut short
is decompressed as far as it goes). The walk stops at the first record that
cannot be read, and everything before it is kept.
"""

from __future__ import annotations

import bz2
import struct
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import BinaryIO

from lz4.frame import LZ4FrameDecompressor
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag1,
    MessageDefinition,
    MessageDefinitionFormat,
)

from cfest.errors import LogFormatError
from cfest.logs.records import normalize_msgtype
from cfest.logs.scan import PrefixReader, Scan, check_recovered, salvage_summary, scan_rosbags

MAGIC = b"#ROSBAG V2.0\n"
_MSGDATA, _CHUNK, _CONNECTION = 2, 5, 7
_MAX_HEADER = 1 << 20  # a record header this long is damage, not data [bytes]


class Damage(Exception):
    """A record that cannot be read."""


@dataclass(slots=True)
class _Walk:
    """Where a walk over a bag's records stopped, and the connections it met."""

    size: int
    stopped: str = ""
    connections: dict[int, Connection] = field(default_factory=dict)
    counts: Counter[int] = field(default_factory=Counter)


def salvage_ros1(path: Path, requested: Sequence[str] | None, *, times_only: bool = False) -> Scan:
    """Read the messages before the damage of a ROS 1 bag (see the module docstring).

    Raises:
        LogFormatError: The file is not a ROS 1 bag v2.0, or nothing is readable.
        TopicNotFound: A requested topic has no connection before the damage.
    """
    probe = _Walk(path.stat().st_size)
    for cid, _, _ in _messages(path, probe):
        probe.counts[cid] += 1
    check_recovered(sum(probe.counts.values()), str(path), probe.stopped)
    connections = [c._replace(msgcount=probe.counts[c.id]) for c in probe.connections.values()]
    reader = PrefixReader(connections, lambda ids: _messages(path, _Walk(probe.size)))
    scan = scan_rosbags(
        reader, "ros1", requested, encoding="ros1", source=str(path), times_only=times_only
    )
    scan.salvaged = salvage_summary(scan, str(path), probe.stopped)
    return scan


def check_magic(path: Path) -> None:
    """Fail early on a file that is not a ROS 1 bag v2.0.

    Raises:
        LogFormatError: The file does not start with ``#ROSBAG V2.0``.
    """
    with path.open("rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        raise LogFormatError(
            f"{path}: not a readable ROS 1 bag: it starts with {head[:16]!r}, expected the "
            f"magic line {MAGIC!r} of a ROS 1 bag v2.0"
        )


def _messages(path: Path, walk: _Walk) -> Iterator[tuple[int, int, bytes]]:
    """(connection id, log time, data) of every readable message; fills `walk`."""
    with path.open("rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise LogFormatError(f"{path}: not a ROS 1 bag v2.0 (no {MAGIC!r} magic line)")
        while True:
            start = f.tell()
            try:
                record = read_record(f)
                if record is None:
                    walk.stopped = f"the end of the file, byte {walk.size} (no readable index)"
                    return
                header, data, complete = record
                if header["op"] == bytes([_CHUNK]):
                    yield from _inner(chunk_data(header, data, complete), walk)
                elif complete:
                    yield from _handle(header, data, walk)
                if not complete:
                    raise Damage("the record is cut short")
            except Damage as err:
                walk.stopped = f"byte {start} of {walk.size} ({err})"
                return


def _inner(buf: BinaryIO, walk: _Walk) -> Iterator[tuple[int, int, bytes]]:
    """The messages of a chunk's records."""
    while (record := read_record(buf)) is not None:
        header, data, complete = record
        if not complete:
            raise Damage("a record inside a chunk is cut short")
        yield from _handle(header, data, walk)


def _handle(header: dict[str, bytes], data: bytes, walk: _Walk) -> Iterator[tuple[int, int, bytes]]:
    """A message record's message; a connection record goes to `walk`; others are skipped."""
    op = header["op"]
    if op == bytes([_CONNECTION]):
        conn = connection_of(header, data)
        walk.connections.setdefault(conn.id, conn)
    elif op == bytes([_MSGDATA]):
        cid, stamp = field_uint32(header, "conn"), _time(header)
        if cid not in walk.connections:
            raise Damage(f"a message on connection {cid}, which no record defines")
        yield cid, stamp, data


def read_record(f: BinaryIO) -> tuple[dict[str, bytes], bytes, bool] | None:
    """(header fields, data, data complete) of the next record, or None at a clean end."""
    head = f.read(4)
    if not head:
        return None
    if len(head) < 4:
        raise Damage("a record header length is cut short")
    (length,) = struct.unpack("<L", head)
    if length > _MAX_HEADER:
        raise Damage(f"a record header claims {length} bytes")
    blob = f.read(length)
    size = f.read(4)
    if len(blob) < length or len(size) < 4:
        raise Damage("a record header is cut short")
    header = header_fields(blob)
    if len(header.get("op", b"")) != 1:
        raise Damage("a record header has no op code")
    (data_length,) = struct.unpack("<L", size)
    data = f.read(data_length)
    return header, data, len(data) == data_length


def header_fields(blob: bytes, what: str = "header") -> dict[str, bytes]:
    """``length, name=value`` fields (a record header, or a connection record's data)."""
    fields: dict[str, bytes] = {}
    pos = 0
    while pos < len(blob):
        if pos + 4 > len(blob):
            raise Damage(f"a {what} field length is cut short")
        (size,) = struct.unpack_from("<L", blob, pos)
        pos += 4
        name, sep, value = blob[pos : pos + size].partition(b"=")
        if pos + size > len(blob) or not sep:
            raise Damage(f"a {what} field is malformed")
        fields[name.decode("latin-1")] = value
        pos += size
    return fields


def chunk_data(header: dict[str, bytes], data: bytes, complete: bool) -> BinaryIO:
    compression = header.get("compression", b"none").decode("latin-1")
    try:
        if compression == "none":
            return BytesIO(data)
        if compression == "bz2":
            return BytesIO(bz2.BZ2Decompressor().decompress(data))
        if compression == "lz4":
            return BytesIO(LZ4FrameDecompressor().decompress(data))
    except (OSError, RuntimeError, EOFError, ValueError) as err:
        if complete:
            raise Damage(f"a {compression} chunk does not decompress: {err}") from err
        return BytesIO()
    raise Damage(f"a chunk uses compression '{compression}'; expected none, bz2 or lz4")


def connection_of(header: dict[str, bytes], data: bytes) -> Connection:
    fields = header_fields(data, "connection")
    text = {k: v.decode("utf-8", "replace") for k, v in fields.items()}
    if "type" not in text:
        raise Damage("a connection record names no message type")
    return Connection(
        field_uint32(header, "conn"),
        _topic(header.get("topic", fields.get("topic", b"")).decode("utf-8", "replace")),
        normalize_msgtype(text["type"]),
        MessageDefinition(MessageDefinitionFormat.MSG, text.get("message_definition", "")),
        text.get("md5sum", ""),
        0,
        ConnectionExtRosbag1(text.get("callerid"), None),
        None,
    )


def _topic(name: str) -> str:
    """rosbags' topic normalization: one leading slash kept, empty parts dropped."""
    return f"{'/' * name.startswith('/')}{'/'.join(x for x in name.split('/') if x)}"


def field_uint32(header: dict[str, bytes], name: str) -> int:
    value = header.get(name, b"")
    if len(value) != 4:
        raise Damage(f"a record's '{name}' field is not 4 bytes")
    return int(struct.unpack("<L", value)[0])


def _time(header: dict[str, bytes]) -> int:
    value = header.get("time", b"")
    if len(value) != 8:
        raise Damage("a message record's 'time' field is not 8 bytes")
    sec, nsec = struct.unpack("<LL", value)
    return int(sec) * 1_000_000_000 + int(nsec)
