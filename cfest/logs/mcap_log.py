"""Standalone MCAP files: read any ROS 1 or ROS 2 channels, write ROS 2 CDR.

Reading uses the ``mcap`` library's record iterator and the schemas embedded
in the file (``ros2msg``, ``ros2idl``, ``ros1msg``) to build the message
types, so a file decodes with the definitions it was written with. Channels
with other encodings (JSON, protobuf, ...) are listed but not decoded.

Writing (`McapRos2Writer`, `write_mcap`) produces the ``ros2`` profile: CDR
messages, ``ros2msg`` schemas embedded, zstd-compressed chunks, a summary with
statistics and indexes. Output is atomic (`cfest.logs.atomic`).
"""

from __future__ import annotations

from collections.abc import Sequence
from contextlib import ExitStack
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer
from rosbags.typesys.store import Typestore

from cfest.errors import CfestError, LogFormatError, OutputError
from cfest.logs.atomic import atomic_output
from cfest.logs.encode import encode_stream, message_order
from cfest.logs.mcap_index import read_indexed_mcap
from cfest.logs.mcap_salvage import check_magic, prefix_stream, why
from cfest.logs.messages import SPECS
from cfest.logs.records import RawMessages, TopicInfo, normalize_msgtype
from cfest.logs.scan import (
    Scan,
    attach_types,
    check_recovered,
    salvage_summary,
    select_topics,
    times_only_sink,
)
from cfest.logs.typestores import builtin_typestore
from cfest.signals import Stream

ENCODINGS = ("cdr", "ros1")  # the message encodings cfest decodes
_SCHEMA_FORMATS = {"ros2msg": "msg", "ros2idl": "idl", "ros1msg": "msg"}


def scan_mcap(
    path: Path, requested: Sequence[str] | None, *, salvage: bool = False, times_only: bool = False
) -> Scan:
    """Read an MCAP file's topics and the raw messages of the ones to decode.

    Chunk CRCs are checked, so a damaged chunk is an error rather than wrong numbers.

    Raises:
        LogFormatError: The file is not MCAP, or is truncated or corrupt (and
            `salvage` is off, or nothing before the damage is readable).
        TopicNotFound: A requested topic is absent.
    """
    check_magic(path)
    try:
        with path.open("rb") as f:
            return McapScan(path, requested, times_only).run(make_reader(f, validate_crcs=True), f)
    except CfestError:
        raise
    except Exception as err:  # the mcap library raises many kinds on a bad file
        if not salvage:
            raise LogFormatError(
                f"{path}: truncated or corrupt MCAP file ({why(err)}); "
                "expected a complete MCAP file with its summary; --salvage reads the intact prefix"
            ) from err
        return salvage_mcap(path, requested, times_only, err)


def salvage_mcap(
    path: Path, requested: Sequence[str] | None, times_only: bool, cause: Exception
) -> Scan:
    """Read the messages before the damage of an MCAP file whose summary cannot be read.

    Args:
        path: The file.
        requested: Topics to decode, or None for every supported one.
        times_only: Keep only log times.
        cause: Why the regular read failed (reported when the file reads to its end).

    Raises:
        LogFormatError: Nothing is readable.
        TopicNotFound: A requested topic has no message before the damage.
    """
    scan, stopped = read_mcap_prefix(path, requested, times_only, cause)
    if scan is None:
        check_recovered(0, str(path), stopped)
    assert scan is not None
    scan.salvaged = salvage_summary(scan, str(path), stopped)
    return scan


def read_mcap_prefix(
    path: Path, requested: Sequence[str] | None, times_only: bool, cause: Exception
) -> tuple[Scan | None, str]:
    """The scan of an MCAP file's records up to its damage (None if no message is
    readable), and where reading stopped (`cfest.logs.mcap_salvage`).

    Raises:
        TopicNotFound: A requested topic has no message before the damage.
    """
    scan = McapScan(path, requested, times_only)
    stream, cut = prefix_stream(path)
    stopped = cut or f"the end of the file, byte {path.stat().st_size} ({why(cause)})"
    try:
        scan.run(NonSeekingReader(stream, validate_crcs=True))
    except CfestError:
        raise
    except Exception as err:  # the damaged tail: keep what was read before it
        if cut is None or not stream.in_tail:  # damage before the cut
            stopped = f"byte {stream.position} of {path.stat().st_size} ({why(err)})"
    finally:
        stream.close()
    if not any(len(r.log_time) for r in scan.raws.values()):
        return None, stopped
    return scan.result(), stopped


def decodable(raw: RawMessages) -> bool:
    """Whether cfest decodes a topic's messages (else only their log times are kept)."""
    return raw.encoding in ENCODINGS and raw.msgtype in SPECS


class McapScan:
    """One pass over MCAP records; a channel is set up when its first message comes.

    With a summary (the usual case) the topics and counts are known before
    reading, and only the chunks of the topics to decode are read. Without one
    (or for `times_only`), every channel is read and counted on the way.
    """

    def __init__(self, path: Path, requested: Sequence[str] | None, times_only: bool) -> None:
        self.path, self.requested, self.times_only = path, requested, times_only
        self.topics: dict[str, TopicInfo] = {}
        self.wanted: set[str] = set()
        self.planned = False
        self.raws: dict[str, RawMessages] = {}
        self.definitions: list[tuple[str, str, str, str]] = []

    def run(self, reader: Any, stream: Any = None) -> Scan:
        summary = None if isinstance(reader, NonSeekingReader) else reader.get_summary()
        if summary is not None and summary.statistics is not None and not self.times_only:
            self.plan(summary)
        indexed = (
            read_indexed_mcap(stream, summary, self.wanted) if self.planned and stream else None
        )
        if indexed is not None:
            for cid in indexed.first_seen:
                channel = summary.channels[cid]
                self.setup(summary.schemas.get(channel.schema_id), channel)
            for raw in self.raws.values():
                indexed.fill(raw, decodable(raw))
            return self.result()
        topics = sorted(self.wanted) if self.planned else None
        sinks: dict[int, tuple[Any, ...]] = {}
        for schema, channel, message in reader.iter_messages(topics=topics, log_time_order=False):
            sink = sinks.get(channel.id)
            if sink is None:
                sink = sinks[channel.id] = self.setup(schema, channel)
            if not sink:
                continue
            data = message.data
            sink[0](data)
            sink[1](len(data))
            sink[2](message.log_time)
        return self.result()

    def plan(self, summary: Any) -> None:
        """List every topic from the summary and pick the ones to decode.

        Raises:
            TopicNotFound: A requested topic is absent.
            DataError: A requested topic has a type cfest does not decode.
        """
        counts = summary.statistics.channel_message_counts
        for cid, channel in summary.channels.items():
            self._add_topic(summary.schemas.get(channel.schema_id), channel, counts.get(cid, 0))
        self.wanted = select_topics(self.topics, self.requested, str(self.path))
        self.planned = True

    def _add_topic(self, schema: Any, channel: Any, count: int) -> None:
        msgtype = normalize_msgtype(schema.name) if schema is not None else ""
        old = self.topics.get(channel.topic)
        self.topics[channel.topic] = TopicInfo(
            channel.topic, old.msgtype if old else msgtype, count + (old.count if old else 0)
        )

    def setup(self, schema: Any, channel: Any) -> tuple[Any, ...]:
        """Start a channel's buffer (and keep its schema) at its first message; the
        sink its messages go to (empty for a topic not read)."""
        if not self.planned:
            self._add_topic(schema, channel, 0)
        elif channel.topic not in self.wanted:
            return ()
        msgtype = self.topics[channel.topic].msgtype
        raw = self.raws.get(channel.topic)
        if raw is None:
            encoding = channel.message_encoding
            raw = self.raws[channel.topic] = RawMessages(
                channel.topic, msgtype, encoding, None, str(self.path)
            )
            if schema is not None and encoding in ENCODINGS:
                fmt = _SCHEMA_FORMATS.get(schema.encoding, "msg")
                self.definitions.append((encoding, msgtype, fmt, schema.data.decode()))
        return raw.sink() if decodable(raw) and not self.times_only else times_only_sink(raw)

    def result(self) -> Scan:
        """The scan: the buffers of the topics to decode, with their typestores.

        Raises:
            TopicNotFound, DataError: As `plan`, for a file read without a summary.
            LogFormatError: A schema does not parse.
        """
        if not self.planned:
            self.topics = {
                t: TopicInfo(t, i.msgtype, len(self.raws[t].log_time))
                for t, i in self.topics.items()
            }
            if self.times_only:
                return Scan("mcap", self.topics, self.raws)
            self.wanted = select_topics(self.topics, self.requested, str(self.path))
        raws = {}
        for topic in sorted(self.wanted):
            info = self.topics[topic]
            raw = self.raws.get(topic)
            if raw is not None and raw.encoding not in ENCODINGS:  # before it is taken for CDR
                raise LogFormatError(
                    f"{self.path}: topic '{topic}' uses message encoding '{raw.encoding}'; "
                    f"cfest decodes {', '.join(ENCODINGS)}"
                )
            if raw is None or not decodable(raw):  # only log times were kept, if anything
                raw = RawMessages(topic, info.msgtype, "cdr", None, str(self.path))
            raws[topic] = raw
        for encoding in ENCODINGS:
            group = [r for r in raws.values() if r.encoding == encoding]
            defs = [d[1:] for d in self.definitions if d[0] == encoding]
            if group:
                attach_types(group, defs, encoding == "ros1", str(self.path))
        return Scan("mcap", self.topics, raws)


class McapRos2Writer:
    """Write a ROS 2 MCAP file (CDR, ``ros2msg`` schemas, zstd chunks), atomically.

    Use as a context manager; the file appears at `path` only when the block
    ends without an exception::

        with McapRos2Writer("out/markers.mcap") as writer:
            MarkerArray = writer.typestore.types["visualization_msgs/msg/MarkerArray"]
            writer.add_message("/markers", "visualization_msgs/msg/MarkerArray", t, t, msg)

    Args:
        path: The ``.mcap`` file to create.
        overwrite: Replace an existing file.
        typestore: Types to serialize with (default: rosbags' ROS 2 Humble types).
    """

    def __init__(
        self, path: str | Path, *, overwrite: bool = False, typestore: Typestore | None = None
    ) -> None:
        self.path = Path(path)
        self.overwrite = overwrite
        self.typestore = typestore if typestore is not None else builtin_typestore(False)
        self._stack = ExitStack()
        self._writer: Writer | None = None
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._sequence: dict[int, int] = {}

    def __enter__(self) -> McapRos2Writer:
        tmp = self._stack.enter_context(atomic_output(self.path, overwrite=self.overwrite))
        try:
            stream = self._stack.enter_context(tmp.open("wb"))
            self._writer = Writer(stream, compression=CompressionType.ZSTD)
            self._writer.start(profile="ros2", library="cfest")
        except Exception as err:
            self._stack.__exit__(type(err), err, err.__traceback__)
            raise OutputError(f"cannot start MCAP file '{self.path}': {err}") from err
        return self

    def __exit__(
        self, kind: type[BaseException] | None, err: BaseException | None, tb: TracebackType | None
    ) -> None:
        try:
            if err is None and self._writer is not None:
                self._writer.finish()
        except Exception as finish_err:
            self._stack.__exit__(type(finish_err), finish_err, finish_err.__traceback__)
            raise OutputError(
                f"cannot finish MCAP file '{self.path}': {finish_err}"
            ) from finish_err
        self._writer = None
        self._stack.__exit__(kind, err, tb)

    def add_message(
        self, topic: str, msgtype: str, log_time_ns: int, publish_time_ns: int, msg: Any
    ) -> None:
        """Serialize a rosbags message object (of `self.typestore`) and add it.

        Raises:
            OutputError: The type is unknown to the typestore, or the topic was
                first written with another type.
        """
        try:
            data = self.typestore.serialize_cdr(msg, msgtype)
        except Exception as err:  # rosbags raises KeyError, AttributeError, struct.error...
            raise OutputError(f"cannot serialize a {msgtype} for '{topic}': {err}") from err
        self.add_serialized(topic, msgtype, log_time_ns, publish_time_ns, data)

    def add_serialized(
        self,
        topic: str,
        msgtype: str,
        log_time_ns: int,
        publish_time_ns: int,
        data: bytes | memoryview,
    ) -> None:
        """Add one CDR-serialized message."""
        if self._writer is None:
            raise OutputError(f"MCAP writer for '{self.path}' is not open; use it in a with block")
        channel = self._channel(topic, msgtype)
        seq = self._sequence[channel] = self._sequence[channel] + 1
        self._writer.add_message(channel, int(log_time_ns), bytes(data), int(publish_time_ns), seq)

    def _channel(self, topic: str, msgtype: str) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != msgtype:
                raise OutputError(f"topic '{topic}' was written as {known[1]}, not {msgtype}")
            return known[0]
        assert self._writer is not None
        schema = self._schemas.get(msgtype)
        if schema is None:
            try:
                text, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            except Exception as err:  # an unknown type
                raise OutputError(f"type {msgtype} is not in the typestore: {err}") from err
            schema = self._writer.register_schema(msgtype, "ros2msg", text.encode())
            self._schemas[msgtype] = schema
        channel = self._writer.register_channel(topic, "cdr", schema)
        self._channels[topic] = (channel, msgtype)
        self._sequence[channel] = 0
        return channel


def write_mcap(path: Path, streams: Sequence[Stream], *, overwrite: bool = False) -> None:
    """Write streams as a ROS 2 MCAP file, messages in log-time order.

    Raises:
        OutputError: The path exists (without `overwrite`) or cannot be written.
    """
    encoded = [encode_stream(s, "cdr") for s in streams]
    with McapRos2Writer(path, overwrite=overwrite) as writer:
        for k, i in message_order(streams):
            stream = streams[k]
            t = int(stream.log_time_ns[i])
            writer.add_serialized(stream.topic, stream.msgtype, t, t, encoded[k][i].tobytes())
