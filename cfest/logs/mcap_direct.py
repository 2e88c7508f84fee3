"""Read an indexed MCAP file straight into arrays, chunk by chunk, on every core.

The usual case of a long log: every message of a topic has its first
message's layout (`cfest.logs.layout`), and the file has its summary, chunk
and message indexes. Then each topic's arrays are allocated once (the
statistics give the message counts), the first message of each topic gives
its decode tables (`cfest.logs.fixed_plan`), and threads decompress each
chunk, check its CRC and decode its messages into the arrays at their rows
(`cfest.logs.chunk_kernel`). No serialized message is kept: memory is the
arrays and the few chunks in flight.

`read_mcap_direct` gives the same `Scan` and streams as scanning with
`cfest.logs.mcap_log.scan_mcap` then `cfest.logs.messages.decode_stream`, or
None when the file needs that path (no usable index, a bad CRC, an index
pointing elsewhere, a channel encoding or schema that does not decode):
that path then reads the file as it always did, with its errors. A topic
whose messages change layout, or that the tables cannot describe, is read
again after the pass through the indexes and decoded message by message.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from cfest.errors import CfestError
from cfest.logs.chunk_kernel import decode_chunk
from cfest.logs.fixed_plan import Outputs, TopicPlan, kernel_tables, plan_topic
from cfest.logs.layout import message_layout
from cfest.logs.mcap_index import (
    CHUNKS_AHEAD,
    chunk_records,
    index_entries,
    read_chunk,
    read_indexed_mcap,
    wanted_chunks,
    worker_count,
)
from cfest.logs.mcap_log import McapScan, scan_mcap
from cfest.logs.mcap_salvage import check_magic
from cfest.logs.messages import SPECS, decode_stream
from cfest.logs.records import RawMessages
from cfest.logs.scan import Scan
from cfest.signals import Stream

_MESSAGE = 0x05
_HEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, log and publish time


def read_mcap_direct(
    path: Path, requested: Sequence[str] | None
) -> tuple[Scan, dict[str, Stream]] | None:
    """The scan and decoded streams of an intact, indexed MCAP file, or None.

    Raises:
        TopicNotFound: A requested topic is absent.
        DataError: A requested topic has a type cfest does not decode.
        LogFormatError, DataError: A topic read message by message does not decode.
    """
    try:
        with path.open("rb") as f:
            return _read(f, path, requested)
    except CfestError:
        raise
    except Exception:  # the record-by-record read reports a damaged file, as before
        return None


def _read(
    f: Any, path: Path, requested: Sequence[str] | None
) -> tuple[Scan, dict[str, Stream]] | None:
    summary = make_reader(f, validate_crcs=True).get_summary()
    if summary is None or summary.statistics is None:
        return None
    scan = McapScan(path, requested, False)
    scan.plan(summary)
    where = wanted_chunks(summary, scan.wanted)
    if where is None:
        return None
    channels, chunks = where
    firsts = _first_messages(f, chunks, channels)
    if firsts is None:
        return None
    for cid in sorted(firsts, key=lambda c: firsts[c][0]):
        channel = summary.channels[cid]
        scan.setup(summary.schemas.get(channel.schema_id), channel)
    try:
        result = scan.result()
    except CfestError:
        return None  # reported by the record-by-record read, as before
    counts = summary.statistics.channel_message_counts
    reader = _ChunkReader(result.raws, channels, counts, firsts)
    if not reader.run(f, chunks):
        return None
    streams = reader.streams(f, summary)
    return (result, streams) if streams is not None else None


def read_mcap(
    path: Path, requested: Sequence[str] | None, *, salvage: bool = False
) -> tuple[Scan, dict[str, Stream]]:
    """Read an MCAP file's topics and decode the requested ones (see `read_mcap_direct`).

    Raises:
        LogFormatError: The file is not MCAP, or is truncated or corrupt (and
            `salvage` is off, or nothing before the damage is readable), or a
            topic does not decode.
        TopicNotFound: A requested topic is absent.
        DataError: A requested topic cannot be decoded.
    """
    check_magic(path)
    direct = read_mcap_direct(path, requested)
    if direct is not None:
        return direct
    scan = scan_mcap(path, requested, salvage=salvage)
    return scan, {topic: decode_stream(raw) for topic, raw in scan.raws.items()}


def _first_messages(
    f: Any, chunks: list[Any], channels: dict[int, str]
) -> dict[int, tuple[tuple[int, int], bytes]] | None:
    """Per wanted channel with messages: (position in the file, its first message), or None
    if an index points at something else than a message of its channel."""
    pending = set(channels)
    firsts: dict[int, tuple[tuple[int, int], bytes]] = {}
    for chunk in chunks:
        listed = [cid for cid in chunk.message_index_offsets if cid in pending]
        if not listed:
            continue
        blob = read_chunk(f, chunk)
        buf = _records(blob, chunk)
        if buf is None:
            return None
        for cid in listed:
            at = index_entries(blob, chunk, chunk.message_index_offsets[cid])
            if at is None:
                return None
            if at[1] == 0:
                continue
            entries = np.frombuffer(blob, dtype="<u8", count=2 * at[1], offset=at[0])
            o = int(entries[1::2].astype(np.int64).min())
            data = _message(buf, o, cid)
            if data is None:
                return None
            firsts[cid] = ((chunk.chunk_start_offset, o), data)
            pending.discard(cid)
        if not pending:
            break
    return firsts


def _records(blob: bytes | memoryview, chunk: Any, reuse: bool = False) -> np.ndarray | None:
    """`chunk_records`, or None where it raises (the record-by-record read then reports
    the damage, as before)."""
    try:
        return chunk_records(blob, chunk, reuse)
    except Exception:  # zstd and lz4 raise their own kinds on corrupt data
        return None


def _message(buf: np.ndarray, o: int, cid: int) -> bytes | None:
    """The data of the message record of channel `cid` at offset `o` of `buf`, or None."""
    if o < 0 or o + _HEAD > len(buf) or buf[o] != _MESSAGE:
        return None
    length = int(buf[o + 1 : o + 9].view("<u8")[0])
    if int(buf[o + 9]) | int(buf[o + 10]) << 8 != cid or length < _HEAD - 9:
        return None
    if o + 9 + length > len(buf):
        return None
    return bytes(buf[o + _HEAD : o + 9 + length])


def _plan(raw: RawMessages, first: bytes) -> TopicPlan | None:
    """The decode tables of a topic, or None where the fixed-layout decode would not apply
    (or would fail: the message-by-message path then says why)."""
    if raw.typestore is None or len(first) == 0:
        return None
    try:
        layout = message_layout(first, raw.msgtype, raw.typestore.fielddefs, raw.encoding)
        return plan_topic(first, layout, SPECS[raw.msgtype])
    except Exception:  # LayoutError, or a definition without the fields of its type
        return None


class _ChunkReader:
    """One pass over the chunks, decoding the planned topics into `Outputs`."""

    def __init__(
        self,
        raws: dict[str, RawMessages],
        channels: dict[int, str],
        counts: dict[int, int],
        firsts: dict[int, tuple[tuple[int, int], bytes]],
    ) -> None:
        self.raws = raws
        self.topics = list(raws)
        self.index = {topic: t for t, topic in enumerate(self.topics)}
        self.channels = {cid: topic for cid, topic in channels.items() if topic in self.index}
        self.counts = {cid: counts.get(cid, 0) for cid in self.channels}
        self.n = dict.fromkeys(self.topics, 0)
        for cid, topic in self.channels.items():
            self.n[topic] += self.counts[cid]
        self.plans: dict[str, TopicPlan] = {}
        for topic in self.topics:
            found = [firsts[c] for c, tp in self.channels.items() if tp == topic and c in firsts]
            plan = _plan(raws[topic], min(found)[1]) if found and self.n[topic] else None
            if plan is not None:
                self.plans[topic] = plan
        self.outputs = Outputs.allocate({t: (p, self.n[t]) for t, p in self.plans.items()})
        self.tables, self.flags = kernel_tables(self.topics, self.plans, self.outputs)
        self.broken = np.zeros(len(self.topics), dtype=np.uint8)
        self.absent = np.zeros(len(self.flags), dtype=np.int64)
        self.found = dict.fromkeys(self.channels, 0)

    def run(self, f: Any, chunks: list[Any]) -> bool:
        """Decode every chunk; False if the file must be read record by record.

        Chunks are read here and decoded in threads, a few chunks ahead.
        """
        from concurrent.futures import ThreadPoolExecutor

        rows = np.zeros(len(self.topics), dtype=np.int64)
        ok = True
        # A chunk is read into the buffer of the chunk CHUNKS_AHEAD + 1 before it, whose
        # decode has been collected by then: no allocation per chunk.
        buffers = [bytearray() for _ in range(CHUNKS_AHEAD + 1)]
        with ThreadPoolExecutor(worker_count()) as pool:
            pending: list[Any] = []
            for k, chunk in enumerate(chunks):
                blob = read_chunk(f, chunk, into=buffers[k % len(buffers)])
                records = self._records(blob, chunk, rows)
                if records is None:
                    ok = False
                    break
                pending.append(pool.submit(self._decode, blob, chunk, *records))
                if len(pending) >= CHUNKS_AHEAD:
                    ok = self._collect(pending.pop(0).result())
                    if not ok:
                        break
            for future in pending:
                ok = self._collect(future.result()) and ok
        return ok and all(self.found[cid] == self.counts[cid] for cid in self.channels)

    def _collect(self, absent: np.ndarray | None) -> bool:
        if absent is None:
            return False
        self.absent += absent
        return True

    def _records(self, blob: bytes, chunk: Any, rows: np.ndarray) -> Any:
        """The chunk's index records of each topic, and the topic's first row in it."""
        per_topic: list[list[tuple[int, int, int]]] = [[] for _ in self.topics]
        for cid, where in chunk.message_index_offsets.items():
            topic = self.channels.get(cid)
            if topic is None:
                continue
            at = index_entries(blob, chunk, where)
            if at is None:
                return None
            self.found[cid] += at[1]
            per_topic[self.index[topic]].append((at[0], at[1], cid))
        base = rows.copy()
        for t, topic in enumerate(self.topics):
            rows[t] += sum(r[1] for r in per_topic[t])
            if rows[t] > self.n[topic]:
                return None  # more messages than the statistics count
        flat = [r for records in per_topic for r in records]
        start = np.cumsum([0, *(len(r) for r in per_topic)]).astype(np.int64)
        return np.array(flat, dtype=np.int64).reshape(-1, 3), start, base

    def _decode(
        self, blob: memoryview, chunk: Any, records: np.ndarray, start: np.ndarray, base: np.ndarray
    ) -> np.ndarray | None:
        buf = _records(blob, chunk, reuse=True)  # in this thread's scratch buffer
        if buf is None:
            return None
        absent = np.zeros(len(self.flags), dtype=np.int64)
        out = self.outputs
        status = decode_chunk(
            np.frombuffer(blob, dtype=np.uint8), buf, records, start, base,
            self.tables, out.floats, out.ints, self.broken, absent,
        )  # fmt: skip
        return absent if status == 0 else None

    def streams(self, f: Any, summary: Any) -> dict[str, Stream] | None:
        """Every topic's stream (topics left out of the tables read again), or None."""
        again = {t for t in self.topics if self.n[t] and self._left_out(t)}
        if again:
            indexed = read_indexed_mcap(f, summary, again)
            if indexed is None:
                return None
            for topic in sorted(again):
                indexed.fill(self.raws[topic])
        streams = {}
        for topic in self.topics:
            raw = self.raws[topic]
            plan = self.plans.get(topic)
            if plan is None or self._left_out(topic):
                streams[topic] = decode_stream(raw)
                continue
            times, header, fields = self.outputs.arrays(topic, plan, self.n[topic])
            for q, (flagged, name) in enumerate(self.flags):
                if flagged == topic and self.absent[q] == self.n[topic]:
                    del fields[name]  # no message carries it (REP 145)
            names, frame = plan.names, plan.frame_id
            streams[topic] = Stream(topic, raw.msgtype, times, header, fields, names, frame)
        return streams

    def _left_out(self, topic: str) -> bool:
        return topic not in self.plans or bool(self.broken[self.index[topic]])
