"""Compiled loops of the ROS 1 numpy reader (`cfest.logs.ros1_direct`).

A message data record in a decompressed chunk is ``header length (uint32),
header, data length (uint32), data``. Given each message's record offset,
`message_sizes` checks its header (length, op, connection) and bounds and
reads its data length in one pass; `cfest.logs.copy_kernel.copy_runs` then
puts the data back to back.
"""

from __future__ import annotations

import numpy as np
from numba import njit

OK, PAST_END, HEADER_LENGTH, NOT_A_MESSAGE, HEADER_PAST_END, DATA_PAST_END = range(6)


@njit(cache=True, nogil=True, inline="always")
def _u32(buf: np.ndarray, p: int) -> np.int64:
    return (
        np.int64(buf[p])
        | (np.int64(buf[p + 1]) << 8)
        | (np.int64(buf[p + 2]) << 16)
        | (np.int64(buf[p + 3]) << 24)
    )


@njit(cache=True, nogil=True)
def message_sizes(body, offsets, conn, header_length, op_at, conn_at, op):  # type: ignore[no-untyped-def]
    """(sizes, status, index): each record's data length, and the first problem
    (a status other than `OK`) with the message it was found at."""
    n, end = len(offsets), len(body)
    sizes = np.empty(n, dtype=np.int64)
    for i in range(n):
        o = offsets[i]
        if o < 0 or o + 4 > end:
            return sizes, PAST_END, i
        if _u32(body, o) != header_length:
            return sizes, HEADER_LENGTH, i
        h = o + 4
        if h + header_length + 4 > end:
            return sizes, HEADER_PAST_END, i
        if body[h + op_at] != op or _u32(body, h + conn_at) != conn:
            return sizes, NOT_A_MESSAGE, i
        size = _u32(body, h + header_length)
        if h + header_length + 4 + size > end:
            return sizes, DATA_PAST_END, i
        sizes[i] = size
    return sizes, OK, 0
