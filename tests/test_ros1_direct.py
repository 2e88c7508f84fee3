"""Tests of cfest.logs.ros1_direct: an indexed ROS 1 bag read with numpy, as rosbags reads it."""

from __future__ import annotations

import struct
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest
from conftest import robot_streams
from rosbags.rosbag1 import Reader, Writer

from cfest.errors import LogFormatError, TopicNotFound
from cfest.logs import read_log, write_log
from cfest.logs.messages import decode_stream
from cfest.logs.ros1_direct import MIN_PER_CHUNK, scan_ros1_direct
from cfest.logs.ros1_salvage import read_record
from cfest.logs.scan import Scan, scan_rosbags


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two seconds of the synthetic robot, written by cfest (uncompressed chunks)."""
    path = tmp_path_factory.mktemp("bags") / "robot.bag"
    write_log(path, robot_streams(duration_s=2.0))
    return path


def rewrite(
    src: Path, dst: Path, compression: str | None = None, split: str = "", chunk: int = 0
) -> Path:
    """`src` written again: compressed, with `split`'s messages alternating between two
    connections of that topic, or in chunks of about `chunk` bytes."""
    with Reader(src) as reader:
        writer = Writer(dst)
        if compression:
            writer.set_compression(getattr(Writer.CompressionFormat, compression))
        if chunk:
            writer.chunk_threshold = chunk
        with writer:
            out, other = {}, {}
            for c in reader.connections:
                out[c.id] = writer.add_connection(
                    c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest
                )
                if c.topic == split:
                    other[c.id] = writer.add_connection(
                        c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest, callerid="/b"
                    )
            for i, (c, stamp, data) in enumerate(reader.messages()):
                second = c.id in other and (i // 3) % 2 == 1
                writer.write(other[c.id] if second else out[c.id], stamp, data)
    return dst


def by_rosbags(path: Path, requested: list[str] | None = None, times_only: bool = False) -> Scan:
    with Reader(path) as reader:
        return scan_rosbags(
            reader, "ros1", requested, encoding="ros1", source=str(path), times_only=times_only
        )


def assert_same_scan(got: Scan | None, want: Scan) -> None:
    assert got is not None
    assert got.format == want.format and got.topics == want.topics
    assert list(got.raws) == list(want.raws)
    for topic, raw in want.raws.items():
        mine = got.raws[topic]
        assert (mine.msgtype, mine.encoding, mine.source) == (raw.msgtype, raw.encoding, raw.source)
        assert mine.data == raw.data, topic
        assert mine.sizes.tolist() == raw.sizes.tolist(), topic
        assert mine.log_time.tolist() == raw.log_time.tolist(), topic
        assert (mine.typestore is None) == (raw.typestore is None)


@pytest.mark.parametrize("variant", ["none", "BZ2", "LZ4", "split"])
def test_same_scan_as_rosbags(bag: Path, tmp_path: Path, variant: str) -> None:
    """Every message's bytes, size and time, in rosbags' order, for each chunk compression and
    for a topic on two connections (ties in time go to the first connection)."""
    if variant == "split":
        path = rewrite(bag, tmp_path / "split.bag", split="/joint_states")
        with Reader(path) as reader:
            assert sum(c.topic == "/joint_states" for c in reader.connections) == 2
    elif variant != "none":
        path = rewrite(bag, tmp_path / f"{variant}.bag", compression=variant)
    else:
        path = bag
    assert_same_scan(scan_ros1_direct(path, None), by_rosbags(path))
    some = ["/imu/data", "/joint_states"]
    assert_same_scan(scan_ros1_direct(path, some), by_rosbags(path, some))
    assert_same_scan(scan_ros1_direct(path, None, times_only=True), by_rosbags(path, None, True))


def test_read_log_decodes_the_same_streams(bag: Path) -> None:
    """read_log takes this path for the bag, and its streams are rosbags' streams."""
    direct = read_log(bag)
    assert scan_ros1_direct(bag, None) is not None
    reference = by_rosbags(bag)
    assert set(direct.streams) == set(reference.raws)
    for topic, raw in reference.raws.items():
        want, got = decode_stream(raw), direct.streams[topic]
        assert got.names == want.names and (got.log_time_ns == want.log_time_ns).all()
        assert set(got.fields) == set(want.fields)
        for name, values in want.fields.items():
            np.testing.assert_array_equal(got.fields[name], values)


def test_missing_topic_is_the_same_error(bag: Path) -> None:
    with pytest.raises(
        TopicNotFound,
        match=r"^topic '/imu/dat' not in log .*robot\.bag; did you mean '/imu/data'\?; topics: ",
    ):
        scan_ros1_direct(bag, ["/imu/dat"])


def test_what_it_leaves_to_rosbags(bag: Path, tmp_path: Path) -> None:
    """Small chunks, a bag without an index, and an index that points elsewhere: None, and
    read_log reads (or refuses) the bag as rosbags does."""
    small = rewrite(bag, tmp_path / "small.bag", chunk=2000)
    with Reader(small) as reader:
        messages = sum(c.msgcount for c in reader.connections)
        pairs = sum(len(info.connection_counts) for info in reader.chunk_infos)
    assert messages < MIN_PER_CHUNK * pairs  # rosbags' own count of the small chunks
    assert scan_ros1_direct(small, None) is None
    assert set(read_log(small).streams) == set(read_log(bag).streams)

    data = bytearray(bag.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    unindexed = tmp_path / "unindexed.bag"
    unindexed.write_bytes(data[:at] + struct.pack("<Q", 0) + data[at + 8 :])
    assert scan_ros1_direct(unindexed, None) is None
    with pytest.raises(LogFormatError, match=r"not a readable ROS 1 bag .*not indexed"):
        read_log(unindexed)

    # The first index entry of the first chunk moved by one byte: not a message record there.
    with Reader(bag) as reader:
        first = min(reader.chunks)
    stream = BytesIO(bytes(data))
    stream.seek(first)
    read_record(stream)  # the chunk; its index data records follow
    record = stream.tell()
    (header_len,) = struct.unpack_from("<L", data, record)
    offset_at = record + 4 + header_len + 4 + 8  # past the data length: sec, nsec, then offset
    (offset,) = struct.unpack_from("<L", data, offset_at)
    moved = bytearray(data)
    struct.pack_into("<L", moved, offset_at, offset + 1)
    bad = tmp_path / "moved.bag"
    bad.write_bytes(moved)
    assert scan_ros1_direct(bad, None) is None
    with pytest.raises(LogFormatError, match=r"moved\.bag: not a readable ROS 1 bag \(ReaderError"):
        read_log(bad)  # rosbags finds no message there either


def test_an_entry_past_its_chunk_is_not_read_from_the_next(bag: Path, tmp_path: Path) -> None:
    """An index entry that points past its chunk is damage (None), also where the next
    chunk has a message of the same connection at that offset past this one's start."""
    split = rewrite(bag, tmp_path / "chunks.bag", chunk=400_000)
    assert scan_ros1_direct(split, None) is not None
    data = bytearray(split.read_bytes())
    with Reader(split) as reader:
        first, second = sorted(reader.chunks)[:2]
    records = []  # (chunk size, {conn: file offset of its first entry's offset field})
    for start in (first, second):
        stream = BytesIO(bytes(data))
        stream.seek(start)
        header, _, _ = read_record(stream)
        entries = {}
        while stream.tell() < len(data):
            at = stream.tell()
            record = read_record(stream)
            if record is None or record[0]["op"] != bytes([4]):
                break
            (header_len,) = struct.unpack_from("<L", data, at)
            conn = struct.unpack("<L", record[0]["conn"])[0]
            entries[conn] = at + 4 + header_len + 4 + 8  # past the data length: sec, nsec
        records.append((struct.unpack("<L", header["size"])[0], entries))
    (size, mine), (_, theirs) = records
    conn = next(c for c in mine if c in theirs)
    (target,) = struct.unpack_from("<L", data, theirs[conn])
    # This chunk's second message (the first is checked apart) to the next one's first.
    struct.pack_into("<L", data, mine[conn] + 12, size + target)
    bad = tmp_path / "past.bag"
    bad.write_bytes(data)
    assert scan_ros1_direct(bad, None) is None
