"""What a reader gathers in one pass over a file, and the choice of topics to decode.

Each binary reader (MCAP, ROS 1, ROS 2) lists the file's topics, picks the
ones to decode with `select_topics`, and fills one `RawMessages` buffer per
picked topic in a single loop over the raw records. `scan_rosbags` is that
loop for the rosbags readers, which share one API for ROS 1 and ROS 2 bags;
`cfest.logs.mcap_index` fills the same buffers from an indexed MCAP file.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cfest.errors import TOPIC_CUTOFF, DataError, LogFormatError, TopicNotFound, closest_each
from cfest.logs.messages import SPECS
from cfest.logs.records import RawMessages, TopicInfo, normalize_msgtype, optional_topics
from cfest.logs.typestores import typestore_from_definitions


@dataclass(slots=True)
class Scan:
    """One pass over a file.

    Attributes:
        format: The `RawLog.format` label.
        topics: Every topic in the file.
        raws: The buffers of the topics read.
        salvaged: What a salvage read recovered, if one was needed.
    """

    format: str
    topics: dict[str, TopicInfo]
    raws: dict[str, RawMessages] = field(default_factory=dict)
    salvaged: str | None = None


def _noop(_: Any) -> None:
    return None


def times_only_sink(raw: RawMessages) -> tuple[Any, Any, Any]:
    """A sink that keeps only log times (for inspecting rates and gaps)."""
    return _noop, _noop, raw.log_time.append


def select_topics(
    available: dict[str, TopicInfo], requested: Sequence[str] | None, source: str
) -> set[str]:
    """The topics to decode: every supported one, or the requested ones.

    Raises:
        TopicNotFound: A requested topic is not in the file.
        DataError: A requested topic has a type cfest does not decode.
    """
    if requested is None:
        return {t for t, info in available.items() if info.msgtype in SPECS}
    optional = optional_topics(requested)
    requested = [t for t in requested if t in available or t not in optional]
    missing = [t for t in requested if t not in available]
    if missing:
        names = ", ".join(f"'{t}'" for t in missing)
        noun = "topic" if len(missing) == 1 else "topics"
        others = [t for t in available if t not in requested]  # a requested one is no alternative
        raise TopicNotFound(
            f"{noun} {names} not in log {source}{closest_each(missing, others, TOPIC_CUTOFF)}; "
            f"topics: {', '.join(sorted(available)) or 'none'}"
        )
    for topic in requested:
        if not available[topic].msgtype:
            raise DataError(
                f"topic '{topic}' in {source} has no message type (its channel has no schema); "
                "cfest needs the type, and its definition, to decode a topic"
            )
        if available[topic].msgtype not in SPECS:
            raise DataError(
                f"topic '{topic}' in {source} has type {available[topic].msgtype or 'unknown'}, "
                f"which cfest does not decode; decoded types: {', '.join(SPECS)}"
            )
    return set(requested)


def scan_rosbags(
    reader: Any,
    fmt: str,
    requested: Sequence[str] | None,
    *,
    encoding: str,
    source: str,
    times_only: bool = False,
) -> Scan:
    """Read an open rosbags reader (ROS 1 or ROS 2) into buffers.

    Args:
        reader: An open ``rosbags.rosbag1.Reader`` or ``rosbags.rosbag2.Reader``.
        fmt: The format label.
        requested: Topics to decode, or None for every supported one.
        encoding: ``ros1`` or ``cdr``.
        source: The file, for error messages.
        times_only: Keep only the log times of every topic.
    """
    conns = list(reader.connections)
    scan, definitions = plan_scan(
        conns, fmt, requested, encoding=encoding, source=source, times_only=times_only
    )
    wanted = set(scan.raws)
    sinks = {
        c.id: (times_only_sink if times_only else RawMessages.sink)(scan.raws[c.topic])
        for c in conns
        if c.topic in wanted
    }
    for conn, stamp, data in reader.messages(connections=[c for c in conns if c.topic in wanted]):
        extend, size, time = sinks[conn.id]
        extend(data)
        size(len(data))
        time(stamp)
    if not times_only:
        attach_types(scan.raws.values(), definitions, encoding == "ros1", source)
    return scan


def plan_scan(
    conns: Sequence[Any],
    fmt: str,
    requested: Sequence[str] | None,
    *,
    encoding: str,
    source: str,
    times_only: bool = False,
) -> tuple[Scan, list[tuple[str, str, str]]]:
    """The scan a file's connections call for, before any message is read.

    Args:
        conns: rosbags ``Connection`` records, with their message counts.

    Returns:
        The scan (every topic, and an empty buffer for each topic to read) and
        the type definitions of those topics, for `attach_types`.

    Raises:
        TopicNotFound: A requested topic is absent.
        DataError: A requested topic has a type cfest does not decode.
    """
    topics: dict[str, TopicInfo] = {}
    for conn in conns:
        old = topics.get(conn.topic)
        count = conn.msgcount + (old.count if old else 0)
        topics[conn.topic] = TopicInfo(conn.topic, normalize_msgtype(conn.msgtype), count)
    wanted = set(topics) if times_only else select_topics(topics, requested, source)
    scan = Scan(fmt, topics)
    definitions = []
    for conn in conns:
        if conn.topic in wanted and conn.topic not in scan.raws:
            msgtype = topics[conn.topic].msgtype
            scan.raws[conn.topic] = RawMessages(conn.topic, msgtype, encoding, None, source)
            fmt_name = "idl" if conn.msgdef.format.name == "IDL" else "msg"
            definitions.append((msgtype, fmt_name, conn.msgdef.data or ""))
    return scan, definitions


def attach_types(
    raws: Iterable[RawMessages],
    definitions: list[tuple[str, str, str]],
    ros1: bool,
    source: str,
) -> None:
    store = typestore_from_definitions(definitions, ros1=ros1, source=source)
    for raw in raws:
        raw.typestore = store


def check_recovered(count: int, source: str, stopped: str) -> None:
    """Fail a salvage read that recovered no message at all.

    Raises:
        LogFormatError: `count` is 0.
    """
    if count == 0:
        raise LogFormatError(
            f"{source}: --salvage recovered no messages; reading stopped at {stopped}"
        )


@dataclass(slots=True)
class PrefixReader:
    """A rosbags-like reader over the readable prefix of a damaged bag, for `scan_rosbags`.

    Attributes:
        connections: One rosbags ``Connection`` per connection found (``msgcount`` set).
        walk: Given the ids of the connections wanted, yields (connection id, log
            time [ns], serialized message) in recording order; may yield others too.
    """

    connections: list[Any]
    walk: Callable[[set[int]], Iterator[tuple[int, int, bytes]]]

    def messages(self, connections: Iterable[Any] = ()) -> Iterator[tuple[Any, int, bytes]]:
        """The messages of the given connections, as rosbags' ``Reader.messages`` yields them."""
        by_id = {c.id: c for c in connections}
        for cid, stamp, data in self.walk(set(by_id)):
            conn = by_id.get(cid)
            if conn is not None:
                yield conn, stamp, data


def salvage_summary(scan: Scan, source: str, stopped: str) -> str:
    """What a salvage read recovered, for `RawLog.salvaged` (and the pipeline's note).

    Args:
        scan: The scan of the readable prefix.
        source: The file, for the error message.
        stopped: Where and why reading stopped (``byte 1234 of 5678 (...)``).

    Raises:
        LogFormatError: No message of the topics read was recovered.
    """
    check_recovered(sum(len(r.log_time) for r in scan.raws.values()), source, stopped)
    times = [np.frombuffer(r.log_time, dtype=np.int64) for r in scan.raws.values()]
    times = [t for t in times if len(t)]
    first = min(int(t.min()) for t in times)
    last = max(int(t.max()) for t in times)
    return (
        f"read {sum(len(t) for t in times)} messages on {len(times)} topics spanning "
        f"{(last - first) * 1e-9:.3f} s (log time {first * 1e-9:.3f} to {last * 1e-9:.3f} s); "
        f"reading stopped at {stopped}"
    )


def merge_scans(
    scans: Sequence[Scan], fmt: str, requested: Sequence[str] | None, source: str, times_only: bool
) -> Scan:
    """One scan of several files read one after the other (each read with every topic).

    Raises:
        TopicNotFound: A requested topic is in none of the files.
        DataError: A requested topic has a type cfest does not decode.
    """
    topics: dict[str, TopicInfo] = {}
    raws: dict[str, RawMessages] = {}
    for scan in scans:
        for topic, info in scan.topics.items():
            old = topics.get(topic)
            count = info.count + (old.count if old else 0)
            topics[topic] = TopicInfo(topic, old.msgtype if old else info.msgtype, count)
        for topic, raw in scan.raws.items():
            into = raws.setdefault(topic, raw)
            if into is not raw:
                into.data.extend(raw.data)
                into.sizes.extend(raw.sizes)
                into.log_time.extend(raw.log_time)
    wanted = set(topics) if times_only else select_topics(topics, requested, source)
    empty = {t: RawMessages(t, topics[t].msgtype, "cdr", None, source) for t in wanted}
    return Scan(fmt, topics, {t: raws.get(t) or empty[t] for t in sorted(wanted)})
