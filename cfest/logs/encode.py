"""Encode a `Stream` into serialized messages (ROS 2 CDR or ROS 1), vectorized.

All messages of a stream share one layout (same joint names, same fields,
same frame_id), so the first message is built with rosbags and serialized,
its layout read (`cfest.logs.layout`), and the bytes tiled once per message;
then each field's (N, K) array is written at its offsets in one numpy
assignment. The result is an (N, L) uint8 array, one serialized message a row.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cfest.errors import OutputError
from cfest.logs.layout import Layout, message_layout
from cfest.logs.messages import (
    FRAME_PATH,
    NSEC_PATH,
    SEC_PATH,
    SEQ_PATH,
    SPECS,
    FieldSpec,
    TypeSpec,
)
from cfest.logs.typestores import Path, build_message, builtin_typestore
from cfest.signals import Stream


def encode_stream(stream: Stream, encoding: str) -> np.ndarray:
    """Serialize every message of a stream.

    Args:
        stream: A stream of a type in `cfest.logs.messages.SPECS`.
        encoding: ``cdr`` (ROS 2) or ``ros1``.

    Returns:
        (N, L) uint8 array, row i the serialized message i.

    Raises:
        OutputError: The stream's type cannot be written.
    """
    spec = SPECS.get(stream.msgtype)
    if spec is None:
        raise OutputError(
            f"topic '{stream.topic}': cannot write type {stream.msgtype}; "
            f"writable types: {', '.join(SPECS)}"
        )
    store = builtin_typestore(encoding == "ros1")
    template = build_message(store, stream.msgtype, _template_values(stream, spec))
    serialize = store.serialize_ros1 if encoding == "ros1" else store.serialize_cdr
    raw = bytes(serialize(template, stream.msgtype))
    layout = message_layout(raw, stream.msgtype, store.fielddefs, encoding)
    rows = np.tile(np.frombuffer(raw, dtype=np.uint8), (len(stream), 1))
    for fspec in spec.fields:
        _fill_field(rows, layout, fspec, stream.fields.get(fspec.name))
    if spec.header:
        stamps = (
            stream.header_stamp_ns if stream.header_stamp_ns is not None else stream.log_time_ns
        )
        sec, nsec = np.divmod(np.asarray(stamps, dtype=np.int64), 1_000_000_000)
        _write(rows, layout, SEC_PATH, sec)
        _write(rows, layout, NSEC_PATH, nsec)
        if SEQ_PATH in layout.leaves:
            _write(rows, layout, SEQ_PATH, np.arange(len(stream)))
    return rows


def _template_values(stream: Stream, spec: TypeSpec) -> dict[Path, Any]:
    """Field values of the first message: sets every sequence length and string."""
    values: dict[Path, Any] = dict(spec.counts)
    if spec.header:
        values[FRAME_PATH] = stream.frame_id
    if spec.names:
        values[spec.names] = list(stream.names)
    for fspec in spec.fields:
        array = stream.fields.get(fspec.name)
        if array is not None and len(fspec.paths) == 1 and not fspec.scalar:
            values[fspec.paths[0]] = np.zeros(np.shape(array)[1])
    return values


def _write(rows: np.ndarray, layout: Layout, path: Path, values: np.ndarray) -> None:
    leaf = layout.leaves[path]
    stop = leaf.offset + leaf.count * leaf.dtype.itemsize
    view = rows[:, leaf.offset : stop].view(leaf.dtype)
    view[...] = np.asarray(values).reshape(len(rows), leaf.count).astype(leaf.dtype)


def _fill_field(
    rows: np.ndarray, layout: Layout, fspec: FieldSpec, array: np.ndarray | None
) -> None:
    if array is not None:
        array = np.asarray(array, dtype=np.float64)
        if fspec.scalar:
            _write(rows, layout, fspec.paths[0], array != 0.0)
        elif len(fspec.paths) == 1:
            _write(rows, layout, fspec.paths[0], array)
        else:
            for j, path in enumerate(fspec.paths):
                _write(rows, layout, path, array[:, j])
    if fspec.absent_flag is not None:
        leaf = layout.leaves[fspec.absent_flag]
        flag = rows[:, leaf.offset : leaf.offset + leaf.dtype.itemsize].view(leaf.dtype)
        absent = np.ones(len(rows), bool) if array is None else np.isnan(array).all(axis=1)
        flag[:, 0] = np.where(absent, -1.0, 0.0)


def message_order(streams: Sequence[Stream]) -> list[tuple[int, int]]:
    """(stream index, message index) of every message, by log time (stable)."""
    if not streams:
        return []
    which = np.concatenate([np.full(len(s), k) for k, s in enumerate(streams)])
    index = np.concatenate([np.arange(len(s)) for s in streams])
    times = np.concatenate([np.asarray(s.log_time_ns, dtype=np.int64) for s in streams])
    order = np.argsort(times, kind="stable")
    return list(zip(which[order].tolist(), index[order].tolist(), strict=True))


def write_in_order(
    writer: Any, streams: Sequence[Stream], encoded: list[np.ndarray], store: Any
) -> None:
    """Add every stream to an open rosbags writer (ROS 1 or ROS 2), messages in log-time order.

    Args:
        writer: An open ``rosbags.rosbag1.Writer`` or ``rosbags.rosbag2.Writer``.
        streams: The streams; streams of one topic (the joint sets of several
            publishers, `Stream.parts`) share its connection.
        encoded: Their serialized messages (`encode_stream`), in the writer's encoding.
        store: The typestore the types come from.
    """
    by_topic: dict[tuple[str, str], Any] = {}
    for s in streams:
        if (s.topic, s.msgtype) not in by_topic:
            by_topic[s.topic, s.msgtype] = writer.add_connection(
                s.topic, s.msgtype, typestore=store
            )
    conns = [by_topic[s.topic, s.msgtype] for s in streams]
    for k, i in message_order(streams):
        writer.write(conns[k], int(streams[k].log_time_ns[i]), encoded[k][i].tobytes())
