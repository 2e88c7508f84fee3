"""Streams to wide CSV columns and back (names in `cfest.logs.csv_schema`)."""

from __future__ import annotations

import re

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from cfest.errors import DataError, LogFormatError, TopicNotFound
from cfest.logs import csv_kernel
from cfest.logs import csv_schema as schema
from cfest.signals import HEADERLESS_TYPES, IMU, JOINT_STATE, Stream

_DECIMAL = re.compile(r"\s*([+-]?)(\d*)(?:\.(\d*))?\s*")
# A topic's parsed columns: fields, joint names, the columns that mark its rows.
Parsed = tuple[dict[str, np.ndarray], tuple[str, ...], list[str]]
TEXT_COLUMN = re.compile(r"(.*/)?((joint_)?names?\[\d+\]|header/stamp|header/frame_id)|__time")


def format_ns(ns: np.ndarray) -> list[str]:
    """Exact decimal seconds (``-0.000000001``, ``1700000000.500000000``)."""
    ns = np.asarray(ns, dtype=np.int64)
    sec, frac = np.divmod(np.abs(ns), 1_000_000_000)
    signs = np.where(ns < 0, "-", "").tolist()
    return [f"{s}{a}.{b:09d}" for s, a, b in zip(signs, sec.tolist(), frac.tolist(), strict=True)]


def parse_ns(texts: list[str], source: str) -> np.ndarray:
    """Seconds as text to int64 nanoseconds: decimals exactly, other floats rounded."""
    out = np.empty(len(texts), dtype=np.int64)
    for i, text in enumerate(texts):
        match = _DECIMAL.fullmatch(text)
        if match and (match.group(2) or match.group(3)):
            frac = match.group(3) or ""
            ns = int(match.group(2) or 0) * 1_000_000_000 + int(frac[:9].ljust(9, "0"))
            ns += 1 if len(frac) > 9 and frac[9] >= "5" else 0
            if ns > _MAX_NS:
                raise LogFormatError(
                    f"{source}: time '{text}' (row {i + 1}) is out of range; expected seconds "
                    f"within ±{_MAX_NS // 1_000_000_000} s of the epoch"
                )
            out[i] = -ns if match.group(1) == "-" else ns
            continue
        try:
            out[i] = round(float(text) * 1e9)
        except (ValueError, OverflowError) as err:
            raise LogFormatError(
                f"{source}: time '{text}' (row {i + 1}) is not a number of seconds"
            ) from err
    return out


_MAX_NS = 2**63 - 1  # int64 nanoseconds


def parse_ns_array(texts: pa.Array | pa.ChunkedArray, source: str) -> np.ndarray:
    """`parse_ns` of a column of texts (no nulls), in one compiled pass over Arrow's bytes.

    The usual column, decimals within int64 nanoseconds, is parsed without a
    Python object per row (`csv_kernel.decimal_ns`); any other (scientific
    notation, non-ASCII digits or spaces, a text that is not a number, a time
    out of range) goes through `parse_ns`, for its exact rounding and its error
    naming the row.
    """
    chunks = texts.chunks if isinstance(texts, pa.ChunkedArray) else [texts]
    out = np.empty(len(texts), dtype=np.int64)
    at = 0
    for chunk in chunks:
        if not _decimals(chunk, out[at : at + len(chunk)]):
            return parse_ns(texts.to_pylist(), source)
        at += len(chunk)
    return out


def _decimals(texts: pa.Array, out: np.ndarray) -> bool:
    """`out` given a string array's decimals; False if one is of another form."""
    if len(texts) == 0:
        return True
    if texts.null_count or texts.type not in (pa.string(), pa.large_string()):
        return False
    _, offsets, data = texts.buffers()
    kind = np.int32 if texts.type == pa.string() else np.int64
    offsets = np.frombuffer(offsets, dtype=kind)[texts.offset : texts.offset + len(texts) + 1]
    data = np.zeros(0, np.uint8) if data is None else np.frombuffer(data, dtype=np.uint8)
    return csv_kernel.decimal_ns(data, offsets.astype(np.int64), out) < 0


def _flags(values: pa.Array | pa.ChunkedArray) -> np.ndarray:
    return np.asarray(values.to_numpy(zero_copy_only=False), dtype=bool)


def stream_columns(stream: Stream) -> dict[str, np.ndarray | list[str]]:
    """Column name to the stream's (N,) values (floats, or strings for names and stamps)."""
    t, n = stream.topic.rstrip("/"), len(stream)
    out: dict[str, np.ndarray | list[str]] = {}
    if stream.msgtype not in HEADERLESS_TYPES:
        stamps = (
            stream.header_stamp_ns if stream.header_stamp_ns is not None else stream.log_time_ns
        )
        out[f"{t}/{schema.STAMP}"] = format_ns(stamps)
        if stream.frame_id:
            out[f"{t}/{schema.FRAME}"] = [stream.frame_id] * n
    fields = {k: np.asarray(v, dtype=np.float64) for k, v in stream.fields.items()}
    if stream.msgtype == JOINT_STATE:
        for f in schema.JOINT_FIELDS:
            for j in range(fields[f].shape[1] if f in fields else 0):
                name = f"{stream.names[j]}/{f}" if stream.names else f"{f}[{j}]"
                out[f"{t}/{name}"] = fields[f][:, j]
        if not stream.names:
            return out
    elif stream.msgtype in schema.FIXED:
        for field, columns in schema.FIXED[stream.msgtype].items():
            if field in fields:
                values = fields[field].reshape(n, -1)
                out.update({f"{t}/{c}": values[:, j] for j, c in enumerate(columns)})
    elif stream.msgtype in schema.INDEXED:
        for field, prefix in schema.INDEXED[stream.msgtype].items():
            if field in fields:
                out.update({f"{t}/{prefix}[{j}]": col for j, col in enumerate(fields[field].T)})
        names = schema.NAMES.get(stream.msgtype)
        for j, name in enumerate(stream.names if names else ()):
            out[f"{t}/{names}[{j}]"] = [name] * n
    else:
        raise DataError(f"topic '{stream.topic}': cannot write type {stream.msgtype} to CSV")
    return out


def present_rows(table: pa.Table, columns: list[str]) -> np.ndarray:
    """(R,) rows where any of the columns has a value."""
    rows = np.zeros(table.num_rows, dtype=bool)
    for column in columns:
        rows |= ~table.column(column).is_null().to_numpy(zero_copy_only=False)
    return rows


def _numbers(table: pa.Table, column: str, source: str) -> np.ndarray:
    try:
        values = pc.cast(table.column(column), pa.float64())
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        raise DataError(
            f"{source}: column '{column}' is not numeric: {_not_a_number(table, column)}"
        ) from None
    return np.asarray(values.to_numpy(zero_copy_only=False), dtype=np.float64)


def _not_a_number(table: pa.Table, column: str) -> str:
    """Where a column that does not cast to numbers holds its first non-number."""
    for row, value in enumerate(table.column(column).to_pylist()):
        try:
            float(value if value is not None else "nan")
        except (TypeError, ValueError):
            return f"line {row + 2} holds {str(value)[:40]!r}; expected a number or an empty cell"
    return "expected numbers"


def _first_text(table: pa.Table, column: str | None, rows: np.ndarray) -> str:
    """The column's first non-empty text in the given rows, else ""."""
    if column is None:
        return ""
    values = table.column(column).take(np.flatnonzero(rows)).drop_null()
    values = values.filter(pc.greater(pc.utf8_length(values), 0))
    return str(values[0].as_py()) if len(values) else ""


def topic_stream(
    table: pa.Table,
    log_time: np.ndarray,
    topic: str,
    suffixes: dict[str, str],
    source: str,
    columns: list[str],
) -> Stream:
    """The stream of one topic from its columns (suffix after ``<topic>/`` to column).

    Raises:
        TopicNotFound: No column belongs to the topic.
        DataError: Its type cannot be told, or some of its columns are missing.
    """
    data = {s: c for s, c in suffixes.items() if not s.startswith("header/")}
    if not data:
        shown = ", ".join(columns[:15]) + (", ..." if len(columns) > 15 else "")
        found = ", ".join(schema.discover_topics(columns)) or "none"
        raise TopicNotFound(
            f"topic '{topic}' not in CSV {source}: no column starts with '{topic.rstrip('/')}/'; "
            f"topics found: {found}; columns: {shown}"
        )
    msgtype = schema.infer_type(set(data))
    if msgtype is None:
        raise DataError(
            f"{source}: cannot tell the message type of topic '{topic}' from its columns "
            f"({', '.join(data.values())}); "
            f"expected columns like '{schema.expected_example(None, topic)}'"
        )
    parse = (
        _joint_state if msgtype == JOINT_STATE else _fixed if msgtype in schema.FIXED else _indexed
    )
    fields, names, used = parse(table, msgtype, topic, data, source)
    rows = present_rows(table, used)
    fields = {k: v[rows] for k, v in fields.items()}
    header = None
    if msgtype not in HEADERLESS_TYPES:
        header = _header_stamps(table, suffixes, rows, log_time[rows], source)
    frame = _first_text(table, suffixes.get(schema.FRAME), rows) if header is not None else ""
    return Stream(topic, msgtype, log_time[rows], header, fields, names, frame)


def _header_stamps(
    table: pa.Table, suffixes: dict[str, str], rows: np.ndarray, log_time: np.ndarray, source: str
) -> np.ndarray:
    header = log_time.copy()
    if schema.STAMP in suffixes:
        texts = table.column(suffixes[schema.STAMP]).take(np.flatnonzero(rows))
        given = ~_flags(pc.is_null(texts))
        header[given] = parse_ns_array(texts.filter(pa.array(given)), source)
    elif f"{schema.STAMP}/sec" in suffixes and f"{schema.STAMP}/nanosec" in suffixes:
        sec = _numbers(table, suffixes[f"{schema.STAMP}/sec"], source)[rows]
        nsec = _numbers(table, suffixes[f"{schema.STAMP}/nanosec"], source)[rows]
        given = np.isfinite(sec) & np.isfinite(nsec)
        header[given] = sec[given].astype(np.int64) * 1_000_000_000 + nsec[given].astype(np.int64)
    return header


def _missing(topic: str, source: str, wanted: list[str], data: dict[str, str]) -> DataError:
    t = topic.rstrip("/")
    return DataError(
        f"{source}: topic '{topic}' lacks column(s) {', '.join(f'{t}/{w}' for w in wanted)}; "
        f"its columns: {', '.join(data.values())}"
    )


def _fixed(table: pa.Table, msgtype: str, topic: str, data: dict[str, str], source: str) -> Parsed:
    fields: dict[str, np.ndarray] = {}
    used: list[str] = []
    for field, wanted in schema.FIXED[msgtype].items():
        missing = [w for w in wanted if w not in data]
        if len(missing) == len(wanted) and (msgtype, field) in schema.OPTIONAL:
            continue
        if missing:
            raise _missing(topic, source, missing, data)
        used += [data[w] for w in wanted]
        values = np.stack([_numbers(table, data[w], source) for w in wanted], axis=1)
        fields[field] = values[:, 0] if len(wanted) == 1 else values
    flag = next((data[f] for f in schema.IMU_FLAGS if f in data), None)
    if msgtype == IMU and flag is not None and "orientation" in fields:
        absent = _numbers(table, flag, source) == -1.0
        fields["orientation"][absent] = np.nan
        if absent[present_rows(table, used)].all():
            del fields["orientation"]
    return fields, (), used


def _indexed(
    table: pa.Table, msgtype: str, topic: str, data: dict[str, str], source: str
) -> Parsed:
    fields: dict[str, np.ndarray] = {}
    used: list[str] = []
    width = 0
    for field, prefix in schema.INDEXED[msgtype].items():
        index = sorted(
            int(m.group("index"))
            for s in data
            if (m := schema.INDEX.fullmatch(s)) and m.group("prefix") == prefix
        )
        if not index:
            continue
        if index != list(range(len(index))):
            gaps = [f"{prefix}[{i}]" for i in range(max(index) + 1) if i not in index]
            raise _missing(topic, source, gaps, data)
        columns = [data[f"{prefix}[{i}]"] for i in index]
        used += columns
        fields[field] = np.stack([_numbers(table, c, source) for c in columns], axis=1)
        width = len(index)
    names = schema.NAMES.get(msgtype)
    rows = present_rows(table, used)
    labels = tuple(
        _first_text(table, data.get(f"{names}[{j}]"), rows) or str(j) for j in range(width)
    )
    return fields, labels if names else (), used


def _joint_state(
    table: pa.Table, msgtype: str, topic: str, data: dict[str, str], source: str
) -> Parsed:
    del msgtype
    by_field: dict[str, dict[str, str]] = {}
    joints: dict[str, None] = {}
    indexed: dict[str, str] = {}
    for suffix, column in data.items():
        for pattern in schema.JOINT_PATTERNS:
            match = pattern.fullmatch(suffix)
            if match:
                groups = match.groupdict()
                joint = groups.get("joint") or f"[{groups['index']}]"
                if groups.get("index") is not None:
                    indexed[joint] = suffix
                joints[joint] = None
                by_field.setdefault(match.group("field"), {})[joint] = column
                break
    fields: dict[str, np.ndarray] = {}
    used: list[str] = []
    for field in schema.JOINT_FIELDS:
        columns = by_field.get(field)
        if not columns:
            continue
        missing = [j for j in joints if j not in columns]
        if missing:
            raise _missing(topic, source, [f"{j}/{field}" for j in missing], data)
        used += [columns[j] for j in joints]
        fields[field] = np.stack([_numbers(table, columns[j], source) for j in joints], axis=1)
    rows = present_rows(table, used)
    names = tuple(
        _first_text(table, data.get(f"name{j}"), rows) or j if j in indexed else j for j in joints
    )
    return fields, names, used
