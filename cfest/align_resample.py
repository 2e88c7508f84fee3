"""Values of cleaned streams at the timeline's samples: `Resampler` (rules 6, 8, 9 of
`cfest.align`).

A stream is located on the timeline once (a merge of the two sorted stamp
lists, the same as ``np.searchsorted(src, t, side="right")``), then each of
its fields is interpolated in one compiled pass that reads the two
neighbouring samples and writes the result in place, columns already in the
order asked for. The arithmetic is numpy's, term for term, so the values are
bit for bit those of the array expressions in the docstrings:

* weight: ``w = clip((t - src[i]) / (src[i + 1] - src[i]), 0, 1)``, ``i`` the
  sample at or before ``t`` (clipped to ``0..n-2``);
* linear: ``v0`` where ``w == 0``, ``v1`` where ``w == 1``, else ``v0 + w (v1 - v0)``;
* quaternion: ``v1`` negated where ``sum(v0 * v1) < 0``, and the rows with
  ``0 < w < 1`` divided by their norm, ``sqrt(((x^2 + y^2) + z^2) + w^2)``.
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit

from cfest.align_clean import CleanStream
from cfest.errors import DataError


@njit(cache=True, nogil=True)
def _locate(src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(T,) number of `src` stamps at or before each of the increasing stamps `t`."""
    pos = np.empty(len(t), dtype=np.int64)
    j, n = 0, len(src)
    for r in range(len(t)):
        while j < n and src[j] <= t[r]:
            j += 1
        pos[r] = j
    return pos


@njit(cache=True, nogil=True)
def _weights(src: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) left sample ``i`` (``0..n-2``) and weight ``w`` (in [0, 1]) of each of the
    increasing stamps `t`."""
    n = len(src)
    i = np.zeros(len(t), dtype=np.int64)
    w = np.zeros(len(t))
    if n == 1:
        return i, w
    j = 0
    for r in range(len(t)):
        while j < n and src[j] <= t[r]:
            j += 1
        a = min(max(j - 1, 0), n - 2)
        x = (t[r] - src[a]) / (src[a + 1] - src[a])
        x = x if x > 0.0 else 0.0
        i[r], w[r] = a, (x if x < 1.0 else 1.0)
    return i, w


@njit(cache=True, nogil=True)
def _gaps(
    src: np.ndarray, t: np.ndarray, pos: np.ndarray, max_gap: int, inside: np.ndarray
) -> None:
    """Mark in `inside` the stamps strictly within a gap of `src` longer than `max_gap` [ns]."""
    n = len(src)
    if n < 2:
        return
    for r in range(len(t)):
        a = min(max(pos[r] - 1, 0), n - 2)
        if src[a + 1] - src[a] > max_gap and t[r] > src[a] and t[r] < src[a + 1]:
            inside[r] = True


@njit(cache=True, nogil=True)
def _lerp(values, cols, i, w, quaternion, sign, out):  # type: ignore[no-untyped-def]
    """``out[r, c]`` = the interpolation of ``values[:, cols[c]]`` at (``i[r]``, ``w[r]``),
    times `sign` unless it is 1 (module docstring)."""
    n, k = values.shape[0], len(cols)
    v1 = np.empty(k)
    for r in range(len(i)):
        a, ww = i[r], w[r]
        b = min(a + 1, n - 1)
        for c in range(k):
            v1[c] = values[b, cols[c]]
        if quaternion:
            dot = values[a, cols[0]] * v1[0]
            for c in range(1, k):
                dot += values[a, cols[c]] * v1[c]
            if dot < 0:
                for c in range(k):
                    v1[c] = -v1[c]
        for c in range(k):
            v0 = values[a, cols[c]]
            if ww == 0.0:
                out[r, c] = v0
            elif ww == 1.0:
                out[r, c] = v1[c]
            else:
                out[r, c] = v0 + ww * (v1[c] - v0)
        if quaternion and 0.0 < ww < 1.0:
            square = out[r, 0] * out[r, 0]
            for c in range(1, k):
                square += out[r, c] * out[r, c]
            norm = np.sqrt(square)
            for c in range(k):
                out[r, c] /= norm
        if sign != 1.0:
            for c in range(k):
                out[r, c] = sign * out[r, c]


@njit(cache=True, nogil=True)
def _gather(values, rows, cols, out):  # type: ignore[no-untyped-def]
    """``out[r, c] = values[rows[r], cols[c]]``."""
    for r in range(len(rows)):
        for c in range(len(cols)):
            out[r, c] = values[rows[r], cols[c]]


def _check_columns(values: np.ndarray, cols: np.ndarray) -> None:
    """Raise numpy's IndexError for a column `values` does not have."""
    if len(cols) and int(cols.max()) >= values.shape[1]:
        values[:0, cols]


def gather(values: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``values[rows][:, cols]`` of a 2-D array, in one pass."""
    _check_columns(values, cols)
    out = np.empty((len(rows), len(cols)))
    _gather(values, rows.astype(np.int64, copy=False), cols.astype(np.int64, copy=False), out)
    return out


def gap_mask(src: np.ndarray, t: np.ndarray, max_gap_ns: int) -> np.ndarray:
    """(T,) timeline samples strictly inside a gap of `src` longer than max_gap_ns."""
    inside = np.zeros(len(t), dtype=bool)
    _gaps(src, t, _locate(src, t), max_gap_ns, inside)
    return inside


class Resampler:
    """Values of cleaned streams at the timeline's samples `t` (increasing); safe to use
    from several threads."""

    def __init__(self, t: np.ndarray, period: float | None = None) -> None:
        """`period`: ``np.median(np.diff(t))`` when known [ns]."""
        self.t = t
        if period is None:
            period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
        self.period = period
        self._last = threading.local()  # per thread: the last stream's (clean, i, w)

    def _index(self, clean: CleanStream) -> tuple[np.ndarray, np.ndarray]:
        """(i, w) of the stream at each sample (the last stream's are kept).

        Raises:
            DataError: The stream does not cover the timeline (rule 9).
        """
        last = getattr(self._last, "value", None)
        if last is not None and last[0] is clean:
            return last[1], last[2]
        src, t = clean.t, self.t
        tolerance = 2.0 * max(clean.median_step, self.period)
        if t[0] < src[0] - tolerance or t[-1] > src[-1] + tolerance:
            t0 = t[0]
            non_finite = getattr(clean.report, "non_finite", 0)
            dropped = f"; {non_finite} of its messages hold NaN/Inf and were dropped"
            apart = src[-1] < t[0] or src[0] > t[-1]
            clocks = (
                "; the two do not overlap at all: are they stamped by different clocks? "
                'time_source = "log" in robot.toml stamps every topic by the recorder\'s clock'
            )
            raise DataError(
                f"topic '{clean.stream.topic}' spans {(src[0] - t0) * 1e-9:.3f} to "
                f"{(src[-1] - t0) * 1e-9:.3f} s but the joint-state timeline spans 0.000 to "
                f"{(t[-1] - t0) * 1e-9:.3f} s; values are held at most 2 sample periods "
                f"({tolerance * 1e-9:.3f} s) past a stream's ends{dropped if non_finite else ''}"
                f"{clocks if apart else ''}"
            )
        i, w = _weights(src, t)
        self._last.value = (clean, i, w)
        return i, w

    def linear(
        self,
        clean: CleanStream,
        name: str,
        quaternion: bool = False,
        cols: np.ndarray | None = None,
        out: np.ndarray | None = None,
        sign: float = 1.0,
    ) -> np.ndarray:
        """Linear interpolation (normalized and sign-aligned for xyzw quaternions).

        Args:
            clean: The stream.
            name: Its field.
            quaternion: The field is an xyzw quaternion.
            cols: The field's columns to give, in order (None: all).
            out: Where to write the (T, len(cols)) values (None: a new array).
            sign: A factor the values are multiplied by.
        """
        i, w = self._index(clean)
        values = clean.values(name)
        values = values.reshape(len(values), -1)
        cols = np.arange(values.shape[1]) if cols is None else np.asarray(cols)
        _check_columns(values, cols)
        if out is None:
            out = np.empty((len(self.t), len(cols)))
        _lerp(values, cols.astype(np.int64, copy=False), i, w, quaternion, float(sign), out)
        return out

    def forget(self) -> None:
        """Drop this thread's kept (i, w)."""
        self._last.value = None

    def hold(self, clean: CleanStream, name: str) -> np.ndarray:
        """Zero-order hold: the latest value at or before each sample."""
        self._index(clean)
        i = np.clip(_locate(clean.t, self.t) - 1, 0, len(clean.t) - 1)
        return np.take(clean.values(name), i, axis=0)
