"""A compiled gather of byte runs, for the readers that cut messages out of a buffer.

numpy's fancy indexing would build an index array of every byte gathered (8
bytes of index per byte); this copies run by run, with none.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, nogil=True)
def copy_runs(source, starts, sizes, out):  # type: ignore[no-untyped-def]
    """``source[starts[i] : starts[i] + sizes[i]]`` for every i, back to back into `out`
    (whose length is ``sizes.sum()``)."""
    at = 0
    for i in range(len(starts)):
        start, size = starts[i], sizes[i]
        out[at : at + size] = source[start : start + size]
        at += size
