"""The compiled parse of a CSV's time columns (`cfest.logs.csv_columns.parse_ns_array`)."""

from __future__ import annotations

import numpy as np
from numba import njit

_MAX_SECONDS = (2**63 - 1) // 1_000_000_000  # whole seconds that surely fit int64 nanoseconds
_DOT, _PLUS, _MINUS, _ZERO, _NINE = ord("."), ord("+"), ord("-"), ord("0"), ord("9")


@njit(cache=True, nogil=True, inline="always")
def _space(c: np.uint8) -> bool:
    return c == 32 or 9 <= c <= 13  # ASCII space, \t \n \v \f \r


@njit(cache=True, nogil=True)
def decimal_ns(data, offsets, out):  # type: ignore[no-untyped-def]
    """Each text ``data[offsets[i]:offsets[i + 1]]``, a decimal number of seconds
    (``[ws][+-](digits[.digits] | .digits)[ws]``, ASCII, at most 10 whole digits),
    as int64 nanoseconds into `out`: exact to 9 decimals, the 10th rounding half
    up in magnitude. Returns the first row of another form, or -1.
    """
    for i in range(len(offsets) - 1):
        p, end = offsets[i], offsets[i + 1]
        while p < end and _space(data[p]):
            p += 1
        while end > p and _space(data[end - 1]):
            end -= 1
        negative = False
        if p < end and (data[p] == _PLUS or data[p] == _MINUS):
            negative = data[p] == _MINUS
            p += 1
        whole, whole_digits = 0, 0
        while p < end and _ZERO <= data[p] <= _NINE and whole_digits <= 10:
            whole = whole * 10 + (data[p] - _ZERO)
            whole_digits += 1
            p += 1
        frac, frac_digits, up = 0, 0, 0
        if p < end and data[p] == _DOT:
            p += 1
            while p < end and _ZERO <= data[p] <= _NINE:
                if frac_digits < 9:
                    frac = frac * 10 + (data[p] - _ZERO)
                elif frac_digits == 9 and data[p] - _ZERO >= 5:
                    up = 1
                frac_digits += 1
                p += 1
        if p != end or whole_digits + frac_digits == 0 or whole_digits > 10:
            return i
        if whole >= _MAX_SECONDS:
            return i
        for _ in range(frac_digits, 9):
            frac *= 10
        ns = whole * 1_000_000_000 + frac + up
        out[i] = -ns if negative else ns
    return -1
