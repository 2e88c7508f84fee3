"""The compiled loop that decodes one decompressed MCAP chunk into output arrays.

`decode_chunk` takes a chunk's records, the message index entries of the
topics read, and the decode tables of `cfest.logs.fixed_plan.kernel_tables`,
and for each topic: gathers its message offsets, checks that each one points
at a message record of its channel inside the chunk, checks every message
has the first message's length and layout bytes, then writes its log time,
header stamp and field values at the topic's rows of the output arrays. One
call per chunk, without the GIL, so chunks decode on every core while others
decompress.

Numbers are converted as numpy's ``view(dtype).astype(float64 or int64)``
does (IEEE float widening, two's-complement integers, C integer-to-float
rounding), so the arrays are bit for bit those of the numpy decode.
Little-endian float64 values, most of a ROS message, are copied as 8-byte words.

Byte positions are unsigned (``np.uint64``) in the inner loops: numba then
skips its negative-index handling, and the byte loops compile to plain
copies (over ten times faster here).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from cfest.logs.fixed_plan import FLOAT, SIGNED

_MESSAGE = 0x05
_HEAD = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel, sequence, log and publish time
_OK, _INVALID = 0, 1
_8 = np.uint64(8)


@njit(cache=True, nogil=True, inline="always")
def _le(buf: np.ndarray, p: np.uint64, size: int) -> np.uint64:
    """The little-endian unsigned integer of `size` (1, 2, 4 or 8) bytes at `p`."""
    v = np.uint64(0)
    for k in range(size - 1, -1, -1):
        v = (v << _8) | np.uint64(buf[p + np.uint64(k)])
    return v


@njit(cache=True, nogil=True, inline="always")
def _u64le(buf: np.ndarray, p: int) -> np.int64:
    """The little-endian 8 bytes at `p` as int64."""
    return np.int64(_le(buf, np.uint64(p), 8))


@njit(cache=True, nogil=True)
def _bits(buf: np.ndarray, p: int, size: int, big: bool) -> np.uint64:
    """The `size` bytes at `p` as an unsigned integer, in the given byte order."""
    if not big:
        return _le(buf, np.uint64(p), size)
    v = np.uint64(0)
    for k in range(size):
        v = (v << _8) | np.uint64(buf[np.uint64(p + k)])
    return v


@njit(cache=True, nogil=True, inline="always")
def _signed(v: np.uint64, size: int) -> np.int64:
    if size == 8:
        return np.int64(v)
    x = np.int64(v)
    half = np.int64(1) << np.int64(8 * size - 1)
    return x - 2 * half if x >= half else x


@njit(cache=True, nogil=True)
def _float(buf, p, kind, size, big, scratch):  # type: ignore[no-untyped-def]
    """The number at `p` as float64 (`scratch`: 8 bytes to reinterpret floats in)."""
    v = _bits(buf, p, size, big)
    if kind == FLOAT:
        if size == 8:
            scratch.view(np.uint64)[0] = v
            return scratch.view(np.float64)[0]
        scratch[:4].view(np.uint32)[0] = np.uint32(v)
        return np.float64(scratch[:4].view(np.float32)[0])
    if kind == SIGNED:
        return np.float64(_signed(v, size))
    return np.float64(v)


@njit(cache=True, nogil=True)
def _int(buf, p, kind, size, big, scratch):  # type: ignore[no-untyped-def]
    """The number at `p` as int64."""
    if kind == FLOAT:
        return np.int64(_float(buf, p, kind, size, big, scratch))
    v = _bits(buf, p, size, big)
    return _signed(v, size) if kind == SIGNED else np.int64(v)


@njit(cache=True, nogil=True)
def _offsets(blob, records, first, last):  # type: ignore[no-untyped-def]
    """A topic's message offsets in a chunk, in file order, and the channel of each."""
    n = 0
    for r in range(first, last):
        n += records[r, 1]
    offsets = np.empty(n, dtype=np.int64)
    cids = np.empty(n, dtype=np.int64)
    k = 0
    for r in range(first, last):
        for j in range(records[r, 1]):
            offsets[k] = _u64le(blob, records[r, 0] + 16 * j + 8)
            cids[k] = records[r, 2]
            k += 1
    if last - first > 1:
        order = np.argsort(offsets, kind="mergesort")
        return offsets[order], cids[order]
    for k in range(1, n):
        if offsets[k] < offsets[k - 1]:
            return np.sort(offsets), cids
    return offsets, cids


@njit(cache=True, nogil=True)
def _valid(buf, offsets, cids, sizes):  # type: ignore[no-untyped-def]
    """Whether every offset holds a message record of its channel inside `buf`; fills `sizes`."""
    end = len(buf)
    for k in range(len(offsets)):
        o = offsets[k]
        if o < 0 or o + _HEAD > end:
            return False
        at = np.uint64(o)
        channel = np.int64(_le(buf, at + np.uint64(9), 2))
        length = _u64le(buf, o + 1)
        if buf[at] != _MESSAGE or channel != cids[k]:
            return False
        if length < _HEAD - 9 or length > end or o + 9 + length > end:
            return False
        sizes[k] = length - (_HEAD - 9)
    return True


@njit(cache=True, nogil=True)
def _same_layout(buf, data, sizes, size, fixed, reference):  # type: ignore[no-untyped-def]
    """Whether every message is `size` bytes long and has the `reference` bytes at the
    (start, stop) ranges `fixed` of its data (starting at `data`)."""
    for k in range(len(data)):
        if sizes[k] != size:
            return False
        differ = np.uint8(0)
        at = np.uint64(0)
        for r in range(len(fixed)):
            a = np.uint64(data[k] + fixed[r, 0])
            for j in range(np.uint64(fixed[r, 1] - fixed[r, 0])):
                differ |= buf[a + j] ^ reference[at + j]
            at += np.uint64(fixed[r, 1] - fixed[r, 0])
        if differ:
            return False
    return True


@njit(cache=True, nogil=True)
def _copy(buf, starts, row0, runs, out):  # type: ignore[no-untyped-def]
    """Copy runs of 8-byte little-endian words of each message to rows ``row0...`` of
    `out` (uint64 view of an output): run (source offset [bytes], first destination
    element, words, row stride [elements])."""
    for q in range(len(runs)):
        src, dst, n, stride = runs[q, 0], runs[q, 1], runs[q, 2], runs[q, 3]
        for k in range(len(starts)):
            p = np.uint64(starts[k] + src)
            d = np.uint64(dst + (row0 + k) * stride)
            for j in range(np.uint64(n)):
                out[d + j] = _le(buf, p + _8 * j, 8)


@njit(cache=True, nogil=True)
def _convert(buf, data, row0, ops, floats):  # type: ignore[no-untyped-def]
    """Numbers other than little-endian float64, converted: op (source offset, kind,
    size, big-endian, destination, row width)."""
    scratch = np.zeros(8, dtype=np.uint8)
    for q in range(len(ops)):
        src, kind, size, big = ops[q, 0], ops[q, 1], ops[q, 2], ops[q, 3]
        dst, width = ops[q, 4], ops[q, 5]
        if kind != FLOAT and size == 1:  # bool, byte, uint8, int8
            for k in range(len(data)):
                v = np.int64(buf[np.uint64(data[k] + src)])
                v = v - 256 if kind == SIGNED and v >= 128 else v
                floats[np.uint64(dst + (row0 + k) * width)] = np.float64(v)
            continue
        for k in range(len(data)):
            value = _float(buf, data[k] + src, kind, size, big, scratch)
            floats[np.uint64(dst + (row0 + k) * width)] = value


@njit(cache=True, nogil=True)
def _stamps(buf, data, row0, head, ints):  # type: ignore[no-untyped-def]
    """Header stamps [ns]: head (sec offset, kind, size, big, nanosec ..., destination)."""
    scratch = np.zeros(8, dtype=np.uint8)
    sec_at, nsec_at, dst = head[0], head[4], head[8]
    common = head[1] == SIGNED and head[2] == 4 and head[5] != FLOAT and head[6] == 4
    if common and not head[3] and not head[7]:  # int32 sec, uint32 nanosec, little-endian
        for k in range(len(data)):
            sec = _signed(_le(buf, np.uint64(data[k] + sec_at), 4), 4)
            nsec = np.int64(_le(buf, np.uint64(data[k] + nsec_at), 4))
            if head[5] == SIGNED:
                nsec = _signed(np.uint64(nsec), 4)
            ints[np.uint64(dst + row0 + k)] = sec * 1_000_000_000 + nsec
        return
    for k in range(len(data)):
        sec = _int(buf, data[k] + sec_at, head[1], head[2], head[3], scratch)
        nsec = _int(buf, data[k] + nsec_at, head[5], head[6], head[7], scratch)
        ints[np.uint64(dst + row0 + k)] = sec * 1_000_000_000 + nsec


@njit(cache=True, nogil=True)
def _flags(buf, data, row0, flags, floats, absent):  # type: ignore[no-untyped-def]
    """NaN rows where a flag is -1: flag (source offset, kind, size, big, first
    destination, row width); `absent` counts them per flag."""
    scratch = np.zeros(8, dtype=np.uint8)
    for q in range(len(flags)):
        src, kind, size, big = flags[q, 0], flags[q, 1], flags[q, 2], flags[q, 3]
        dst, width = flags[q, 4], flags[q, 5]
        for k in range(len(data)):
            if _float(buf, data[k] + src, kind, size, big, scratch) == -1.0:
                absent[q] += 1
                row = dst + (row0 + k) * width
                floats[row : row + width] = np.nan


@njit(cache=True, nogil=True)
def decode_chunk(  # type: ignore[no-untyped-def]
    blob, buf, records, rec_start, base, tables, floats, ints, broken, absent
):
    """Check and decode one chunk's messages of every topic read.

    Args:
        blob: The chunk record and its message index records, as read (uint8).
        buf: The chunk's decompressed records (uint8).
        records: (R, 3) int64 per message index record read: where its
            entries start in `blob`, how many, and the channel.
        rec_start: (T + 1,) the records of topic t are ``rec_start[t]:rec_start[t + 1]``.
        base: (T,) output row of each topic's first message in this chunk.
        tables: `cfest.logs.fixed_plan.kernel_tables`.
        floats, ints: The output allocations (`cfest.logs.fixed_plan.Outputs`).
        broken: (T,) uint8, set to 1 for a topic whose messages leave its layout.
        absent: (A,) int64 out: rows each absent flag marked absent here.

    Returns:
        0, or 1 when an index entry does not point at a message of its channel.
    """
    size, head, fixed_at, fixed, ref_at, reference, float_at, float_runs = tables[:8]
    int_at, int_runs, op_at, ops, flag_at, flags = tables[8:]
    float_words = floats.view(np.uint64)
    int_words = ints.view(np.uint64)
    for t in range(len(base)):
        offsets, cids = _offsets(blob, records, rec_start[t], rec_start[t + 1])
        sizes = np.empty(len(offsets), dtype=np.int64)
        if not _valid(buf, offsets, cids, sizes):
            return _INVALID
        if size[t] < 0 or broken[t]:
            continue
        data = offsets + _HEAD
        ranges, ref = fixed[fixed_at[t] : fixed_at[t + 1]], reference[ref_at[t] : ref_at[t + 1]]
        if not _same_layout(buf, data, sizes, size[t], ranges, ref):
            broken[t] = 1
            continue
        row0 = base[t]
        _copy(buf, offsets, row0, int_runs[int_at[t] : int_at[t + 1]], int_words)
        _copy(buf, data, row0, float_runs[float_at[t] : float_at[t + 1]], float_words)
        _convert(buf, data, row0, ops[op_at[t] : op_at[t + 1]], floats)
        if head[t, 8] >= 0:
            _stamps(buf, data, row0, head[t], ints)
        a, b = flag_at[t], flag_at[t + 1]
        _flags(buf, data, row0, flags[a:b], floats, absent[a:b])
    return _OK
