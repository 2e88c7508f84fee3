"""Where a topic's `Stream` numbers sit in its fixed-layout messages, as tables of copies.

`plan_topic` turns the layout of a topic's first message (`cfest.logs.layout`)
and its `TypeSpec` into a `TopicPlan`: the bytes every message must share
with the first (encapsulation header, sequence counts, strings), and one
`Copy` per number to convert, from its offset in a message to its place in
an output array. It reads the same leaves, in the same way, as the
fixed-layout decode of `cfest.logs.messages`, so the arrays come out
identical; where that decode would give up or fail (no layout, a field it
cannot read), `plan_topic` raises and the caller decodes the topic as before.

`Outputs` holds the arrays of every planned topic of one read in two
allocations (float64 fields; int64 stamps; a stream kept alone keeps both
alive, as a `RawLog` is used and let go whole), so a compiled loop
(`cfest.logs.chunk_kernel`) can write any of them by offset; `kernel_tables`
flattens the plans into the integer tables that loop reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from cfest.logs.layout import Layout, Leaf
from cfest.logs.messages import FRAME_PATH, NSEC_PATH, SEC_PATH, TypeSpec

# Element kinds of a `Copy`.
FLOAT, SIGNED, UNSIGNED = 0, 1, 2


@dataclass(frozen=True, slots=True)
class Copy:
    """One number of a message: its offset [bytes], kind, size [bytes] and byte order."""

    src: int
    kind: int
    size: int
    big: bool

    @staticmethod
    def of(leaf: Leaf, element: int = 0) -> Copy:
        """Element `element` of a leaf."""
        kind = {"f": FLOAT, "i": SIGNED}.get(leaf.dtype.kind, UNSIGNED)
        size = leaf.dtype.itemsize
        big = leaf.dtype.str.startswith(">")  # explicit order, whatever the host's
        return Copy(leaf.offset + element * size, kind, size, big)


@dataclass(frozen=True, slots=True)
class FieldPlan:
    """One `Stream` field: (N, width) float64, or (N,) when `scalar`.

    Attributes:
        name: The field.
        columns: The number that fills each column.
        scalar: The field is (N,).
        absent_flag: The float whose value -1 marks a row absent (NaN), if any.
    """

    name: str
    columns: tuple[Copy, ...]
    scalar: bool
    absent_flag: Copy | None


@dataclass(frozen=True, slots=True)
class TopicPlan:
    """How to decode every message of a topic that has its first message's layout.

    Attributes:
        size: Message length [bytes].
        fixed_ranges: (start, stop) byte ranges every message shares with the first.
        reference: The first message's bytes in those ranges, back to back.
        fields: The fields the messages carry, in `TypeSpec` order.
        header: (sec, nanosec) of the header stamp, if the type has a header.
        names: Joint names.
        frame_id: The header's frame_id.
    """

    size: int
    fixed_ranges: tuple[tuple[int, int], ...]
    reference: np.ndarray  # (F,) uint8
    fields: tuple[FieldPlan, ...]
    header: tuple[Copy, Copy] | None
    names: tuple[str, ...]
    frame_id: str


def plan_topic(first: bytes, layout: Layout, spec: TypeSpec) -> TopicPlan:
    """The plan of a topic whose first message is `first`, with layout `layout`.

    Raises:
        KeyError, IndexError: A leaf the fixed-layout decode reads is missing
            (that decode then fails the same way, with its own message).
    """
    fields = []
    for fspec in spec.fields:
        leaves = [layout.leaves.get(p) for p in fspec.paths]
        if any(leaf is None or leaf.count == 0 for leaf in leaves):
            continue  # a field the messages do not carry
        found = [leaf for leaf in leaves if leaf is not None]
        if len(found) == 1:
            count = 1 if fspec.scalar else found[0].count
            columns = tuple(Copy.of(found[0], j) for j in range(count))
        else:
            columns = tuple(Copy.of(leaf) for leaf in found)
        flag = None
        if fspec.absent_flag is not None:
            leaf = layout.leaves[fspec.absent_flag]
            if leaf.count == 0:
                raise IndexError(f"{fspec.absent_flag}: empty")
            flag = Copy.of(leaf)
        fields.append(FieldPlan(fspec.name, columns, fspec.scalar, flag))
    header = None
    if spec.header:
        header = (Copy.of(layout.leaves[SEC_PATH]), Copy.of(layout.leaves[NSEC_PATH]))
    names = tuple(layout.strings[spec.names]) if spec.names else ()
    frame = str(layout.strings.get(FRAME_PATH, "")) if spec.header else ""
    reference = np.frombuffer(b"".join(first[a:b] for a, b in layout.fixed), dtype=np.uint8)
    return TopicPlan(layout.size, layout.fixed, reference, tuple(fields), header, names, frame)


@dataclass(slots=True)
class Outputs:
    """The arrays of the planned topics of one read, in two allocations.

    Attributes:
        floats: Every field of every topic, back to back.
        ints: Every topic's log times and header stamps, back to back.
        places: Per topic: the offsets of its log times and header stamps in
            `ints` (-1: no header) and of each field in `floats`.
    """

    floats: np.ndarray
    ints: np.ndarray
    places: dict[str, tuple[int, int, tuple[int, ...]]]

    @staticmethod
    def allocate(plans: dict[str, tuple[TopicPlan, int]]) -> Outputs:
        """Room for each topic's (plan, message count)."""
        places = {}
        n_floats = n_ints = 0
        for topic, (plan, n) in plans.items():
            header = n_ints + n if plan.header is not None else -1
            starts = []
            for field in plan.fields:
                starts.append(n_floats)
                n_floats += n * len(field.columns)
            places[topic] = (n_ints, header, tuple(starts))
            n_ints += 2 * n if plan.header is not None else n
        return Outputs(np.empty(n_floats), np.empty(n_ints, dtype=np.int64), places)

    def arrays(
        self, topic: str, plan: TopicPlan, n: int
    ) -> tuple[np.ndarray, np.ndarray | None, dict[str, np.ndarray]]:
        """A topic's log times, header stamps and fields (views into the allocations)."""
        times, header, starts = self.places[topic]
        stamps = self.ints[header : header + n] if header >= 0 else None
        fields = {}
        for field, start in zip(plan.fields, starts, strict=True):
            values = self.floats[start : start + n * len(field.columns)]
            fields[field.name] = values if field.scalar else values.reshape(n, -1)
        return self.ints[times : times + n], stamps, fields


def kernel_tables(
    topics: list[str], plans: dict[str, TopicPlan], outputs: Outputs
) -> tuple[tuple[np.ndarray, ...], list[tuple[str, str]]]:
    """The plans of `topics` as the integer tables `decode_chunk` reads, and the
    (topic, field) of each absent flag.

    Per topic t: its message size (-1: not decoded) and header row; and the
    rows ``at[t]:at[t + 1]`` of each table: fixed byte ranges (and their
    reference bytes), byte runs copied as they are (little-endian float64
    columns side by side; the log time), numbers converted one by one, flags.
    """
    size, head, named = [], [], []
    rows: dict[str, list[Any]] = {k: [] for k in _TABLES}
    at: dict[str, list[int]] = {k: [0] for k in rows}
    for topic in topics:
        plan = plans.get(topic)
        header = [0, 0, 0, 0, 0, 0, 0, 0, -1]
        if plan is not None:
            header = _topic_rows(topic, plan, outputs.places[topic], rows, named)
        size.append(plan.size if plan is not None else -1)
        head.append(header)
        for key, table in rows.items():
            at[key].append(len(table))
    tables = [np.array(size, dtype=np.int64), np.array(head, dtype=np.int64).reshape(-1, 9)]
    for key, width in _TABLES.items():
        tables.append(np.array(at[key], dtype=np.int64))
        if width:
            tables.append(np.array(rows[key], dtype=np.int64).reshape(-1, width))
        else:
            tables.append(np.array(rows[key], dtype=np.uint8))
    return tuple(tables), named


# The tables after size and header, in `decode_chunk`'s order, and their row widths
# (0: a uint8 array of bytes).
_TABLES = {"fixed": 2, "ref": 0, "floats": 4, "ints": 4, "ops": 6, "flags": 6}


def _topic_rows(
    topic: str,
    plan: TopicPlan,
    places: tuple[int, int, tuple[int, ...]],
    rows: dict[str, list[Any]],
    named: list[tuple[str, str]],
) -> list[int]:
    """Append a topic's rows to the tables; its header row."""
    at_times, at_header, starts = places
    rows["fixed"] += plan.fixed_ranges
    rows["ref"] += plan.reference.tolist()
    rows["ints"].append((15, at_times, 1, 1))  # the record's log time
    for field, start in zip(plan.fields, starts, strict=True):
        _field_rows(field, start, rows)
        if field.absent_flag is not None:
            c = field.absent_flag
            rows["flags"].append((c.src, c.kind, c.size, int(c.big), start, len(field.columns)))
            named.append((topic, field.name))
    if plan.header is None:
        return [0, 0, 0, 0, 0, 0, 0, 0, -1]
    sec, nsec = plan.header
    return [
        sec.src,
        sec.kind,
        sec.size,
        int(sec.big),
        nsec.src,
        nsec.kind,
        nsec.size,
        int(nsec.big),
        at_header,
    ]


def _field_rows(field: FieldPlan, start: int, rows: dict[str, list[Any]]) -> None:
    """A field's columns as byte runs (adjacent little-endian float64) or conversions."""
    width = len(field.columns)
    j = 0
    while j < width:
        c = field.columns[j]
        if c.kind != FLOAT or c.size != 8 or c.big:
            rows["ops"].append((c.src, c.kind, c.size, int(c.big), start + j, width))
            j += 1
            continue
        n = 1
        while j + n < width and field.columns[j + n] == Copy(c.src + 8 * n, FLOAT, 8, False):
            n += 1
        rows["floats"].append((c.src, start + j, n, width))
        j += n
