"""Per-type decode of serialized messages into arrays, and encode back.

Each supported type has a `TypeSpec`: which message fields (paths) fill which
`Stream` field. Decoding takes one of two paths:

* **Fixed layout** (vectorized): when every message of a topic has the same
  byte length and the same layout bytes as the first (CDR header, sequence
  counts, strings such as joint names and frame_id), every number sits at the
  same offset in every message. The layout is read once from the first message
  (`cfest.logs.layout`), checked over the whole buffer with numpy, and each
  field is read as a strided view of the concatenated buffer.
* **Per message** (fallback): rosbags deserializes each message and the values
  go into preallocated arrays. Used when layouts differ (joint count changes,
  variable strings); gives the same arrays.

Encoding builds the first message with rosbags, takes its layout, tiles it N
times and writes every row's numbers at their offsets.
"""

from __future__ import annotations

from array import array
from collections.abc import Hashable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from cfest.errors import DataError, LogFormatError
from cfest.logs.layout import Layout, LayoutError, Path, message_layout
from cfest.logs.records import RawMessages
from cfest.signals import (
    ACCEL_STAMPED,
    BOOL,
    FLOAT64_MULTI_ARRAY,
    IMU,
    JOINT_STATE,
    JOINT_TRAJECTORY,
    POSE_STAMPED,
    TWIST_STAMPED,
    WRENCH_STAMPED,
    Stream,
)

SEC_PATH: Path = ("header", "stamp", "sec")
NSEC_PATH: Path = ("header", "stamp", "nanosec")
FRAME_PATH: Path = ("header", "frame_id")
SEQ_PATH: Path = ("header", "seq")


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """How one `Stream` field comes from message fields.

    Attributes:
        name: The `Stream` field.
        paths: One path to a numeric sequence or array, or one scalar path per column.
        scalar: The field is (N,) rather than (N, K).
        absent_flag: A float array whose first element is -1 in a message that
            does not carry this field (REP 145 covariance convention).
    """

    name: str
    paths: tuple[Path, ...]
    scalar: bool = False
    absent_flag: Path | None = None


@dataclass(frozen=True, slots=True)
class TypeSpec:
    """How a message type maps onto a `Stream`.

    Attributes:
        fields: The `Stream` fields.
        names: Path of the joint-name list, if any.
        header: Whether the type has a std_msgs/Header.
        counts: Lengths of message sequences to build when encoding.
    """

    fields: tuple[FieldSpec, ...]
    names: Path | None = None
    header: bool = True
    counts: tuple[tuple[Path, int], ...] = ()


def _axes(*prefix: str, axes: str = "xyz") -> tuple[Path, ...]:
    return tuple((*prefix, a) for a in axes)


def _pair(first: str, second: str, outer: str, a: str, b: str) -> tuple[FieldSpec, ...]:
    return (FieldSpec(first, _axes(outer, a)), FieldSpec(second, _axes(outer, b)))


SPECS: dict[str, TypeSpec] = {
    JOINT_STATE: TypeSpec(
        fields=tuple(FieldSpec(f, ((f,),)) for f in ("position", "velocity", "effort")),
        names=("name",),
    ),
    IMU: TypeSpec(
        fields=(
            FieldSpec(
                "orientation",
                _axes("orientation", axes="xyzw"),
                absent_flag=("orientation_covariance",),
            ),
            FieldSpec("angular_velocity", _axes("angular_velocity")),
            FieldSpec("linear_acceleration", _axes("linear_acceleration")),
        )
    ),
    JOINT_TRAJECTORY: TypeSpec(
        fields=tuple(
            FieldSpec(name, (("points", 0, part),))
            for name, part in (
                ("position", "positions"),
                ("velocity", "velocities"),
                ("acceleration", "accelerations"),
            )
        ),
        names=("joint_names",),
        counts=((("points",), 1),),
    ),
    FLOAT64_MULTI_ARRAY: TypeSpec(fields=(FieldSpec("data", (("data",),)),), header=False),
    WRENCH_STAMPED: TypeSpec(fields=_pair("force", "torque", "wrench", "force", "torque")),
    BOOL: TypeSpec(fields=(FieldSpec("data", (("data",),), scalar=True),), header=False),
    POSE_STAMPED: TypeSpec(
        fields=(
            FieldSpec("position", _axes("pose", "position")),
            FieldSpec("orientation", _axes("pose", "orientation", axes="xyzw")),
        )
    ),
    TWIST_STAMPED: TypeSpec(fields=_pair("linear", "angular", "twist", "linear", "angular")),
    ACCEL_STAMPED: TypeSpec(fields=_pair("linear", "angular", "accel", "linear", "angular")),
}


def decode_stream(raw: RawMessages, *, vectorized: bool = True) -> Stream:
    """Decode one topic's messages into a `Stream`.

    Args:
        raw: The topic's serialized messages (type in `SPECS`).
        vectorized: Try the fixed-layout path first (False forces the fallback).

    Raises:
        LogFormatError: A message does not decode as its type.
        DataError: Messages of the topic disagree (joint names, array lengths).
    """
    spec = SPECS[raw.msgtype]
    if len(raw) == 0:
        empty = np.zeros(0, dtype=np.int64)
        return Stream(raw.topic, raw.msgtype, empty, empty.copy() if spec.header else None, {})
    try:
        if vectorized:
            stream = _decode_fixed(raw, spec)
            if stream is None:
                stream = _decode_by_layout(raw, spec)
            if stream is not None:
                return stream
        return _decode_each(raw, spec)
    except (LogFormatError, DataError):
        raise
    except Exception as err:  # a definition in the file that lacks the fields of its type
        raise LogFormatError(
            f"{raw.source}: topic '{raw.topic}' does not decode as {raw.msgtype} with the "
            f"definition in the file ({type(err).__name__}: {err}); expected the standard "
            f"{raw.msgtype} fields"
        ) from err


def _decode_fixed(raw: RawMessages, spec: TypeSpec) -> Stream | None:
    n = len(raw)
    sizes = np.frombuffer(raw.sizes, dtype=np.int64)
    size = int(sizes[0])
    if size == 0 or np.any(sizes != size) or raw.typestore is None:
        return None
    try:
        layout = message_layout(
            memoryview(raw.data)[:size], raw.msgtype, raw.typestore.fielddefs, raw.encoding
        )
    except LayoutError:
        return None
    rows = np.frombuffer(raw.data, dtype=np.uint8).reshape(n, size)
    for start, stop in layout.fixed:
        if not (rows[1:, start:stop] == rows[0, start:stop]).all():
            return None
    fields: dict[str, np.ndarray] = {}
    for fspec in spec.fields:
        values = _fixed_field(rows, layout, fspec)
        if values is not None:
            fields[fspec.name] = values
    header = None
    if spec.header:
        header = _column(rows, layout, SEC_PATH, np.int64)[:, 0] * 1_000_000_000
        header += _column(rows, layout, NSEC_PATH, np.int64)[:, 0]
    names = tuple(layout.strings[spec.names]) if spec.names else ()
    frame = str(layout.strings.get(FRAME_PATH, "")) if spec.header else ""
    return Stream(raw.topic, raw.msgtype, raw.log_time_ns(), header, fields, names, frame)


def _column(rows: np.ndarray, layout: Layout, path: Path, dtype: Any = np.float64) -> np.ndarray:
    """(N, count) values of one numeric field, as `dtype`."""
    leaf = layout.leaves[path]
    stop = leaf.offset + leaf.count * leaf.dtype.itemsize
    return rows[:, leaf.offset : stop].view(leaf.dtype).astype(dtype)


def _fixed_field(rows: np.ndarray, layout: Layout, fspec: FieldSpec) -> np.ndarray | None:
    leaves = [layout.leaves.get(p) for p in fspec.paths]
    if any(leaf is None or leaf.count == 0 for leaf in leaves):
        return None
    if len(fspec.paths) == 1:
        values = _column(rows, layout, fspec.paths[0])
        if fspec.scalar:
            values = values[:, 0]
    else:
        values = np.empty((len(rows), len(fspec.paths)))
        for j, path in enumerate(fspec.paths):
            values[:, j] = _column(rows, layout, path)[:, 0]
    if fspec.absent_flag is not None:
        absent = _column(rows, layout, fspec.absent_flag)[:, 0] == -1.0
        if absent.all():
            return None
        values[absent] = np.nan
    return values


def _get(msg: Any, path: Path) -> Any:
    for part in path:
        msg = msg[part] if isinstance(part, int) else getattr(msg, part)
    return msg


def _message_values(msg: Any, fspec: FieldSpec) -> np.ndarray:
    """The field's values in one message: (K,), or (0,) when the message lacks it."""
    try:
        if len(fspec.paths) == 1:
            values = np.atleast_1d(np.asarray(_get(msg, fspec.paths[0]), dtype=np.float64))
        else:
            values = np.array([float(_get(msg, p)) for p in fspec.paths])
        if fspec.absent_flag is not None and float(_get(msg, fspec.absent_flag)[0]) == -1.0:
            return np.zeros(0)
    except IndexError:  # a JointTrajectory without points
        return np.zeros(0)
    return values


def _decode_each(raw: RawMessages, spec: TypeSpec) -> Stream:
    store = raw.typestore
    if store is None:
        raise LogFormatError(
            f"{raw.source}: no definition of {raw.msgtype} for topic '{raw.topic}'"
        )
    deserialize = store.deserialize_ros1 if raw.encoding == "ros1" else store.deserialize_cdr
    n, offsets, data = len(raw), raw.offsets(), memoryview(raw.data)
    sets = _JointSets(n)
    header = np.zeros(n, dtype=np.int64) if spec.header else None
    frames: list[str] = []  # the frame_id of each joint set's first message
    for i in range(n):
        try:
            msg: Any = deserialize(data[offsets[i] : offsets[i + 1]], raw.msgtype)
        except Exception as err:  # rosbags SerdeError and the errors under it
            raise LogFormatError(
                f"{raw.source}: message {i} on '{raw.topic}' is not a valid {raw.msgtype}: {err}"
            ) from err
        g, order = sets.of(i, tuple(_get(msg, spec.names)) if spec.names else ())
        if header is not None:
            header[i] = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            if g == len(frames):
                frames.append(str(msg.header.frame_id))
        for fspec in spec.fields:
            values = _message_values(msg, fspec)
            if order is not None and len(values) == len(order):
                values = values[order]
            _store(raw, sets.columns[g], fspec, i, values)
    return _with_parts([
        Stream(
            raw.topic,
            raw.msgtype,
            raw.log_time_ns()[rows],
            None if header is None else header[rows],
            {k: (v[rows, 0] if _scalar(spec, k) else v[rows]) for k, v in columns.items()},
            names,
            frames[g] if frames else "",
        )
        for g, (names, rows, columns) in enumerate(sets.groups())
    ])  # fmt: skip


def _with_parts(streams: list[Stream]) -> Stream:
    """One stream per joint set (in the order of their first messages) as one: the set
    with the most messages, the others as its `Stream.parts`."""
    main = max(range(len(streams)), key=lambda g: len(streams[g]))
    return replace(streams[main], parts=tuple(s for g, s in enumerate(streams) if g != main))


MAX_LAYOUTS = 16  # message layouts `_decode_by_layout` takes on; more go message by message


def _decode_by_layout(raw: RawMessages, spec: TypeSpec) -> Stream | None:
    """The messages of each layout decoded as one fixed layout, then joined by joint set.

    A topic with several publishers (one joint set each, perhaps in different
    orders), or whose messages change a string (frame_id) or leave out a
    field, has a few layouts. None when it has more than `MAX_LAYOUTS`, or
    when one is not fixed (`_decode_each` then decodes message by message).
    """
    from cfest.logs.copy_kernel import copy_runs  # numba: only for topics of several layouts

    if raw.typestore is None:
        return None
    sizes = np.frombuffer(raw.sizes, dtype=np.int64)
    starts, buf = raw.offsets()[:-1], np.frombuffer(raw.data, dtype=np.uint8)
    log = np.frombuffer(raw.log_time, dtype=np.int64)
    pieces: dict[Hashable, list[tuple[np.ndarray, Stream]]] = {}
    count = 0
    for size in np.unique(sizes).tolist():
        left = np.flatnonzero(sizes == size)
        messages = np.empty((len(left), size), dtype=np.uint8)  # these messages, a row each
        copy_runs(buf, starts[left], sizes[left], messages.reshape(-1))
        while len(left):
            count += 1
            if count > MAX_LAYOUTS or size == 0:
                return None
            same = _same_layout(raw, messages)
            if same is None:
                return None
            rows, data = left[same], messages[same]
            one = RawMessages(
                raw.topic, raw.msgtype, raw.encoding, raw.typestore, raw.source,
                bytearray(data.tobytes()), array("q", sizes[rows].tobytes()),
                array("q", log[rows].tobytes()),
            )  # fmt: skip
            stream = _decode_fixed(one, spec)
            if stream is None:
                return None
            pieces.setdefault(_set_of(stream.names), []).append((rows, stream))
            left, messages = left[~same], messages[~same]
    sets = sorted(pieces.values(), key=lambda ps: min(int(rows[0]) for rows, _ in ps))
    return _with_parts([_join_pieces(raw, ps) for ps in sets])


def _same_layout(raw: RawMessages, messages: np.ndarray) -> np.ndarray | None:
    """(n,) whether each of `messages` (n, size) has the first one's layout bytes;
    None if that has no fixed layout."""
    try:
        layout = message_layout(
            messages[0].tobytes(), raw.msgtype, raw.typestore.fielddefs, raw.encoding
        )
    except LayoutError:
        return None
    same = np.ones(len(messages), dtype=bool)
    for start, stop in layout.fixed:
        same &= (messages[:, start:stop] == messages[0, start:stop]).all(axis=1)
    return same


def _join_pieces(raw: RawMessages, pieces: list[tuple[np.ndarray, Stream]]) -> Stream:
    """The messages of one joint set, decoded in pieces (the rows of each), as one stream."""
    if len(pieces) == 1:
        return pieces[0][1]
    pieces = sorted(pieces, key=lambda p: int(p[0][0]))
    first = pieces[0][1]
    rows = np.concatenate([r for r, _ in pieces])
    order = np.argsort(rows, kind="stable")
    at = np.empty(len(rows), dtype=np.int64)
    at[order] = np.arange(len(rows))  # where each piece's message goes
    fields: dict[str, np.ndarray] = {}
    header = None if first.header_stamp_ns is None else np.empty(len(rows), dtype=np.int64)
    start = 0
    for r, stream in pieces:
        where = at[start : start + len(r)]
        start += len(r)
        perm = [stream.names.index(n) for n in first.names] if stream.names != first.names else None
        if header is not None:
            header[where] = stream.header_stamp_ns
        for name, values in stream.fields.items():
            if name not in fields:
                fields[name] = np.full((len(rows), *values.shape[1:]), np.nan)
            width, want = values.shape[1:], fields[name].shape[1:]
            if width != want:
                raise DataError(
                    f"{raw.source}: topic '{raw.topic}' field '{name}' has {sum(width) or 1} "
                    f"values in some messages, {sum(want) or 1} in others"
                )
            if perm is not None and width == (len(perm),):
                values = values[:, perm]
            fields[name][where] = values
    log_time = np.frombuffer(raw.log_time, dtype=np.int64)[np.sort(rows)]
    return Stream(raw.topic, raw.msgtype, log_time, header, fields, first.names, first.frame_id)


def _set_of(names: tuple[str, ...]) -> Hashable:
    """The joint set messages naming `names` belong to: the same joints in any order
    (joints named twice: only in this order; `joint_order` tells of the repeat)."""
    return frozenset(names) if len(set(names)) == len(names) else names


class _JointSets:
    """The joint sets of a topic's messages, for `_decode_each`.

    Messages naming the same joints, in any order, are one set, in the order of
    its first message. A topic that several nodes publish to (legs and arm,
    one driver per leg) has one set per publisher.
    """

    def __init__(self, count: int) -> None:
        self.names: list[tuple[str, ...]] = []
        self.keys: dict[Hashable, int] = {}
        self.member = np.zeros(count, dtype=np.int64)  # each message's set
        self.columns: list[dict[str, np.ndarray]] = []

    def of(self, i: int, names: tuple[str, ...]) -> tuple[int, np.ndarray | None]:
        """Message `i`'s set, and the permutation of its values into the set's order
        (None: already in it)."""
        key = _set_of(names)
        g = self.keys.get(key)
        if g is None:
            g = self.keys[key] = len(self.names)
            self.names.append(names)
            self.columns.append({})
        self.member[i] = g
        first = self.names[g]
        if names == first:
            return g, None
        where = {name: k for k, name in enumerate(names)}
        return g, np.array([where[name] for name in first], dtype=np.int64)

    def groups(self) -> list[tuple[tuple[str, ...], np.ndarray, dict[str, np.ndarray]]]:
        """Per set: its names, the indices of its messages, its columns (one row per message)."""
        return [
            (names, np.flatnonzero(self.member == g), self.columns[g])
            for g, names in enumerate(self.names)
        ]


def _scalar(spec: TypeSpec, name: str) -> bool:
    return any(f.scalar for f in spec.fields if f.name == name)


def _store(
    raw: RawMessages, columns: dict[str, np.ndarray], fspec: FieldSpec, i: int, values: np.ndarray
) -> None:
    if len(values) == 0:
        return
    out = columns.get(fspec.name)
    if out is None:
        out = columns[fspec.name] = np.full((len(raw), len(values)), np.nan)
    if out.shape[1] != len(values):
        raise DataError(
            f"{raw.source}: topic '{raw.topic}' field '{fspec.name}' has {len(values)} values "
            f"in message {i}, {out.shape[1]} in an earlier one"
        )
    out[i] = values
