"""CSV logs in the wide schema of PlotJuggler's CSV export.

Schema: one time column ``__time`` (seconds, as a decimal) and one column per
signal, named ``<topic>/<field path>`` (see `cfest.logs.csv_schema` for every
type). A row holds the messages received at that time; a topic's cell is
empty in rows where it has no message (``nan`` is a logged NaN, not a gap).
Stamped types also have ``<topic>/header/stamp`` (seconds) and
``<topic>/header/frame_id``. A CSV stores no message types: the reader infers
each topic's type from its set of columns.

Times are written as exact decimals (``1700000000.123456789``), floats in
shortest round-trip form, so a write then read gives back the same numbers.
Any decimal, or a float such as ``1.7e9``, is read for a time. Rows are
written in time order; messages with equal times keep their order.
"""

from __future__ import annotations

import csv
import itertools
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from cfest.errors import LogFormatError, OutputError
from cfest.logs import csv_schema as schema
from cfest.logs.atomic import atomic_output
from cfest.logs.csv_columns import (
    TEXT_COLUMN,
    format_ns,
    parse_ns_array,
    present_rows,
    stream_columns,
    topic_stream,
)
from cfest.logs.records import RawLog, TopicInfo, optional_topics
from cfest.signals import Stream


def read_csv_log(path: Path, requested: Sequence[str] | None) -> RawLog:
    """Read a wide CSV log.

    Args:
        path: The ``.csv`` file.
        requested: Topics to decode, or None for every topic the columns reveal.

    Raises:
        LogFormatError: Empty, truncated or malformed file, or no ``__time`` column.
        TopicNotFound: A requested topic has no columns.
        DataError: A topic's columns are incomplete or not numeric.
    """
    columns = _header(path)
    table = _read_table(path, columns)
    times = table.column(schema.TIME)
    if times.null_count:
        row = int(np.argmax(times.is_null().to_numpy(zero_copy_only=False))) + 2
        raise LogFormatError(f"{path}: line {row} has no {schema.TIME} value")
    log_time = parse_ns_array(times, str(path))
    discovered = schema.discover_topics(columns)
    topics = list(requested) if requested is not None else discovered
    groups = _group_columns(columns, topics, discovered)
    optional = optional_topics(requested)
    topics = [t for t in topics if t not in optional or groups.get(t)]
    streams = {
        t: topic_stream(table, log_time, t, groups.get(t, {}), str(path), columns) for t in topics
    }
    infos: dict[str, TopicInfo] = {}
    for topic in dict.fromkeys([*topics, *discovered]):
        if topic in streams:
            infos[topic] = TopicInfo(topic, streams[topic].msgtype, len(streams[topic]))
            continue
        msgtype = schema.infer_type(set(groups.get(topic, {})))
        if msgtype is not None:
            count = int(present_rows(table, list(groups[topic].values())).sum())
            infos[topic] = TopicInfo(topic, msgtype, count)
    return RawLog(path, "csv", infos, streams)


def _header(path: Path) -> list[str]:
    try:  # utf-8-sig: spreadsheet programs start their CSV with a byte-order mark
        with path.open("r", newline="", encoding="utf-8-sig") as f:
            header = next(csv.reader(f), None)
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise LogFormatError(f"{path}: cannot read as CSV: {err}") from err
    if not header:
        raise LogFormatError(
            f"{path}: empty file; expected a CSV log with a header row and a '{schema.TIME}' column"
        )
    if len(header) == 1:
        separator = next((s for s in (";", "\t", "|") if s in header[0]), None)
        if separator is not None:
            raise LogFormatError(
                f"{path}: the header is one column separated by {separator!r}; cfest reads "
                f"comma-separated CSV (PlotJuggler's export), with a '{schema.TIME}' column"
            )
    if schema.TIME not in header:
        shown = ", ".join(_short(c) for c in header[:12]) + (", ..." if len(header) > 12 else "")
        raise LogFormatError(
            f"{path}: no '{schema.TIME}' column (time in seconds); columns: {shown}"
        )
    twice = next((c for c, n in Counter(header).items() if n > 1), None)
    if twice is not None:
        raise LogFormatError(
            f"{path}: column '{_short(twice)}' appears {header.count(twice)} times in the header; "
            "expected one column per signal"
        )
    return header


def _short(column: str, width: int = 60) -> str:
    return column if len(column) <= width else column[: width - 3] + "..."


def _read_table(path: Path, columns: list[str]) -> pa.Table:
    text_columns = {c: pa.string() for c in columns if TEXT_COLUMN.fullmatch(c)}
    options = pacsv.ConvertOptions(
        column_types=text_columns, null_values=[""], strings_can_be_null=True
    )
    try:
        return pacsv.read_csv(path, convert_options=options)
    except (pa.ArrowInvalid, OSError) as err:
        raise LogFormatError(
            f"{path}: truncated or malformed CSV ({err}); expected every row to have "
            f"{len(columns)} fields like the header"
        ) from err


def _group_columns(
    columns: list[str], requested: list[str], discovered: list[str]
) -> dict[str, dict[str, str]]:
    """Topic -> {suffix: column}.

    A column goes to the longest requested topic it starts with, else to the
    longest discovered one (so a joint name holding ``/`` stays with its topic).
    """
    ranked = [sorted(requested, key=len, reverse=True), sorted(discovered, key=len, reverse=True)]
    groups: dict[str, dict[str, str]] = {}
    for column in columns:
        for topics in ranked:
            owner = next((t for t in topics if column.startswith(t.rstrip("/") + "/")), None)
            if owner is not None:
                groups.setdefault(owner, {})[column[len(owner.rstrip("/")) + 1 :]] = column
                break
    return groups


def write_csv_log(path: Path, streams: Sequence[Stream], *, overwrite: bool = False) -> None:
    """Write streams as one wide CSV (schema in the module docstring).

    Raises:
        OutputError: The path exists (without `overwrite`), a stream cannot be
            written, or the file cannot be written.
    """
    rows, inverse = _rows(streams)
    data: dict[str, pa.Array] = {schema.TIME: pa.array(format_ns(rows[:, 0]))}
    for stream, where in zip(streams, inverse, strict=True):
        for name, values in stream_columns(stream).items():
            if name in data:
                raise OutputError(f"two streams write the CSV column '{name}'")
            data[name] = _scatter(values, where, len(rows))
    table = pa.table(data)
    with atomic_output(path, overwrite=overwrite) as tmp:
        try:
            with tmp.open("w", newline="", encoding="utf-8") as f:
                csv.writer(f, lineterminator="\n").writerow(table.column_names)
            with tmp.open("ab") as f:
                _write_rows(table, f)
        except OSError as err:
            raise OutputError(f"cannot write '{path}': {err}") from err


def _write_rows(table: pa.Table, f: BinaryIO) -> None:
    """Rows without quotes, unless a string needs them."""
    options = pacsv.WriteOptions(include_header=False, quoting_style="none")
    try:
        pacsv.write_csv(table, f, options)
    except pa.ArrowInvalid:
        f.seek(0, 2)
        pacsv.write_csv(table, f, pacsv.WriteOptions(include_header=False, quoting_style="needed"))


def _rows(streams: Sequence[Stream]) -> tuple[np.ndarray, list[np.ndarray]]:
    """Rows (time, repeat) of the CSV, and each stream's message -> row index."""
    keys = []
    for stream in streams:
        t = np.asarray(stream.log_time_ns, dtype=np.int64)
        order = np.argsort(t, kind="stable")
        sorted_t = t[order]
        repeat = np.empty(len(t), dtype=np.int64)
        repeat[order] = np.arange(len(t)) - np.searchsorted(sorted_t, sorted_t, side="left")
        keys.append(np.stack([t, repeat], axis=1))
    if not keys:
        raise OutputError("no streams to write")
    rows, inverse = np.unique(np.concatenate(keys), axis=0, return_inverse=True)
    bounds = np.cumsum([0] + [len(k) for k in keys])
    inverse = inverse.ravel()
    return rows, [inverse[a:b] for a, b in itertools.pairwise(bounds)]


def _scatter(values: np.ndarray | list[str], where: np.ndarray, n: int) -> pa.Array:
    """A column of n rows holding `values` at rows `where`, empty elsewhere."""
    mask = np.ones(n, dtype=bool)
    mask[where] = False
    if isinstance(values, np.ndarray) and values.dtype.kind == "f":
        out = np.zeros(n)
        out[where] = values
        return pa.array(out, mask=mask)
    out_text = np.full(n, None, dtype=object)
    out_text[where] = values
    return pa.array(out_text.tolist(), type=pa.string())
