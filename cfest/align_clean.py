"""A stream's stamps made usable for alignment, and what that found: `clean_stream`.

Rules 1-4 and 7 of `cfest.align`: pick the stamps, sort them, drop repeated
stamps and messages holding NaN or Inf, put jittery stamps on their regular
clock (`dejitter`), and report the rate, jitter and largest gap.

The usual stream (stamps strictly increasing, every value finite) takes no
copy: its rows are the messages themselves (`CleanStream.rows` is None).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from cfest.align_merge import MergedSets
from cfest.errors import DataError
from cfest.signals import Stream, StreamReport

MIN_DEJITTER_RUN = 20
_EXACT_LINE_SPAN = 2**46  # [ns]: a line fitted over less is exact to well under 0.25 ns


@dataclass(frozen=True, slots=True)
class TimelineReport(StreamReport):
    """A stream's report as aligned, with the messages dropped for NaN/Inf values.

    Attributes:
        non_finite: Messages dropped for a NaN or Inf (rule 4), those of
            `zero_orientation` included.
        isolated: Lone joint-state samples dropped (rule 6; joint-state stream only).
        zero_orientation: IMU messages whose orientation is (0, 0, 0, 0) (rule 4):
            all of them (`count`) when the IMU has no orientation.
        clock_shift_s: How far the stream's log times were moved onto the header
            clock (rule 1, `onto_header_clock`) [s]; 0 when they were not.
        joint_sets: The joint sets of several publishers made one stream
            (`cfest.align_merge`); None when the topic has one.
    """

    non_finite: int = 0
    isolated: int = 0
    zero_orientation: int = 0
    clock_shift_s: float = 0.0
    joint_sets: MergedSets | None = None


@dataclass(frozen=True, slots=True)
class CleanStream:
    """A stream's sorted, de-duplicated stamps and the message row of each.

    Attributes:
        stream: The stream.
        t: (n,) int64 stamps, strictly increasing [ns].
        rows: (n,) message index of each stamp, or None when it is 0..n-1.
        report: What cleaning found.
        median_step: ``np.median(np.diff(t))`` [ns] (0 for fewer than 2 stamps).
    """

    stream: Stream
    t: np.ndarray
    rows: np.ndarray | None
    report: StreamReport
    median_step: float

    def values(self, name: str) -> np.ndarray:
        """(n, ...) float64 values of a field at the kept messages (may be the field itself)."""
        values = np.asarray(self.stream.fields[name], dtype=np.float64)
        return values if self.rows is None else np.take(values, self.rows, axis=0)

    def message_rows(self, keep: np.ndarray) -> np.ndarray:
        """(k,) message index of the stamps `keep` indexes."""
        return keep if self.rows is None else self.rows[keep]


def medians(steps: np.ndarray) -> tuple[float, float]:
    """``np.median(steps)`` and ``np.median(steps * 1e-9)`` of int64 `steps`, from one partition.

    Scaling by 1e-9 keeps the order, so both medians come from the same middle
    elements, averaged as `np.median` averages them.
    """
    n = len(steps)
    half = n // 2
    if n % 2:
        middle = np.partition(steps, half)[half : half + 1]
    else:
        middle = np.partition(steps, [half - 1, half])[half - 1 : half + 1]
    scaled = middle * 1e-9
    return float(np.mean(middle)), float(np.mean(scaled))


def dejitter(t: np.ndarray) -> tuple[np.ndarray, bool]:
    """Stamps on a straight line per regular run, where the line fits within a quarter period.

    Args:
        t: (n,) strictly increasing stamps [ns].

    Returns:
        The regularized stamps (strictly increasing) and whether any run changed.
    """
    if len(t) < MIN_DEJITTER_RUN:
        return t, False
    steps = np.diff(t)
    return _dejitter(t, steps, float(np.median(steps)))


def _dejitter(t: np.ndarray, steps: np.ndarray, median: float) -> tuple[np.ndarray, bool]:
    """`dejitter` given ``np.diff(t)`` and its median."""
    if len(t) < MIN_DEJITTER_RUN:
        return t, False
    breaks = np.flatnonzero((steps > 1.5 * median) | (steps < 0.5 * median)) + 1
    out, changed = t, False
    for start, stop in zip(np.r_[0, breaks], np.r_[breaks, len(t)], strict=True):
        if stop - start < MIN_DEJITTER_RUN:
            continue
        run = steps[start : stop - 1]
        if t[stop - 1] - t[start] < _EXACT_LINE_SPAN and (run == run[0]).all():
            continue  # already on its line: the fit gives back the same stamps
        fitted = _fit(t[start:stop], median)
        if fitted is not None:
            if not np.array_equal(fitted, t[start:stop]):
                out = t.copy() if out is t else out
                out[start:stop] = fitted
                changed = True
    if not changed or np.any(np.diff(out) <= 0):
        return t, False
    return out, True


def _fit(run: np.ndarray, median: float) -> np.ndarray | None:
    """The stamps of a run on their least-squares line, or None if a stamp is a quarter
    `median` or more off it: ``t0 + round(offset + slope * i)``."""
    fitted = np.empty_like(run)
    return fitted if _fit_line(run, 0.25 * median, fitted) else None


@njit(cache=True, nogil=True)
def _fit_line(run: np.ndarray, tolerance: float, out: np.ndarray) -> bool:
    """`_fit` into `out`; False (out unspecified) if a stamp is `tolerance` or more off.

    The least-squares line of ``run`` against the index ``i`` is fitted to what
    is left after an integer step ``s`` is taken out, ``r_i = run[i] - run[0] -
    i s`` (exact in int64 and small), in closed form with both centred:
    ``slope = S_ir / S_ii``, ``S_ii = n (n^2 - 1) / 12``. Fitting the small
    remainder keeps the line exact to far below a nanosecond.
    """
    n = len(run)
    step = (run[n - 1] - run[0]) // (n - 1)
    mean_i = 0.5 * (n - 1)
    total = 0.0
    for k in range(n):
        total += float(run[k] - run[0] - k * step)
    mean_r = total / n
    s_ir = 0.0
    for k in range(n):
        s_ir += (k - mean_i) * (float(run[k] - run[0] - k * step) - mean_r)
    slope = s_ir / (n * (n * n - 1.0) / 12.0)
    offset = mean_r - slope * mean_i
    for k in range(n):
        line = offset + slope * k
        if not abs(line - float(run[k] - run[0] - k * step)) < tolerance:
            return False
        out[k] = run[0] + k * step + round(line)  # half to even, as np.round
    return True


def onto_header_clock(
    streams: dict[str, Stream], timeline_topic: str, tolerance_s: float
) -> tuple[dict[str, Stream], dict[str, int]]:
    """Streams stamped by their log times moved onto the header clock, when it is another.

    Under ``time_source = "header"`` a stream without header stamps (std_msgs/Bool,
    Float64MultiArray, or every stamp zero) is stamped with its log times (rule 1).
    Those run on the recorder's clock. When the timeline stream's header stamps
    run on another (simulated time, a robot clock the logging computer does
    not follow), its median header-minus-log offset is further from 0 than
    `tolerance_s`, and the log times are moved by that offset. A smaller offset,
    the recorder's own delay, is left as it is.

    Returns:
        The streams (those moved replaced) and the offset given to each moved
        topic [ns].
    """
    header = streams[timeline_topic].header_stamp_ns
    if header is None or not header.any():
        return streams, {}
    offset = int(np.median(header - streams[timeline_topic].log_time_ns))
    if abs(offset) <= tolerance_s * 1e9:
        return streams, {}
    moved = {
        topic: dataclasses.replace(stream, log_time_ns=stream.log_time_ns + offset)
        for topic, stream in streams.items()
        if stream.header_stamp_ns is None or not stream.header_stamp_ns.any()
    }
    return {**streams, **moved}, dict.fromkeys(moved, offset)


def without_zero_orientation(stream: Stream) -> tuple[Stream, int]:
    """The stream with its (0, 0, 0, 0) orientations absent, and how many there were.

    A driver without an orientation estimate may publish zeros instead of REP
    145's ``orientation_covariance[0] = -1``. In every message, the field is
    dropped: the IMU has no orientation. In some, those orientations become
    NaN, so that rule 4 drops their messages.
    """
    orientation = stream.fields.get("orientation")
    if orientation is None:
        return stream, 0
    zero = ~np.any(np.asarray(orientation) != 0, axis=1)
    count = int(zero.sum())
    if count == 0:
        return stream, 0
    fields = dict(stream.fields)
    if count == len(zero):
        del fields["orientation"]
    else:
        fields["orientation"] = np.where(zero[:, None], np.nan, orientation)
    return dataclasses.replace(stream, fields=fields), count


def clean_stream(
    stream: Stream,
    source: str,
    regularize: bool = True,
    checked: Sequence[str] | None = None,
    max_back_s: float = float("inf"),
) -> CleanStream:
    """Sorted, de-duplicated stamps of the messages whose `checked` fields (None: all) are
    finite, dejittered if `regularize` (rules 1-4 and 7 of `cfest.align`).

    Raises:
        DataError: The stream has no messages, or its clock was reset: its stamps
            jump back by more than `max_back_s` and stay there (`check_no_reset`).
    """
    stamps = np.asarray(stream.stamps(source), dtype=np.int64)
    by_log = stream.header_stamp_ns is None or source != "header"
    if not by_log and not stamps.any():
        stamps, by_log = np.asarray(stream.log_time_ns, dtype=np.int64), True
    if len(stamps) == 0:
        raise DataError(f"topic '{stream.topic}' has no messages")
    steps = np.diff(stamps)
    t, rows, out_of_order, duplicates = stamps, None, 0, 0
    if not (steps > 0).all():
        check_no_reset(stream, steps, max_back_s, "log times" if by_log else "header stamps")
        out_of_order = int(np.sum(stamps[1:] < np.maximum.accumulate(stamps)[:-1]))
        order = np.argsort(stamps, kind="stable")
        first = np.ones(len(order), dtype=bool)
        first[1:] = np.diff(stamps[order]) != 0
        t, rows = stamps[order][first], order[first]
        duplicates = int(len(stamps) - first.sum())
    finite = _finite_rows(stream, rows, checked)
    if finite is not None:
        t, rows = t[finite], (np.flatnonzero(finite) if rows is None else rows[finite])
    if rows is not None:
        steps = np.diff(t)
    median, median_s = medians(steps) if len(steps) else (0.0, 0.0)
    dejittered = False
    if regularize:
        t, dejittered = _dejitter(t, steps, median)
    report = TimelineReport(
        topic=stream.topic,
        count=len(stamps),
        rate_hz=1.0 / median_s if median_s > 0 else 0.0,
        jitter_s=float(np.std(steps * 1e-9)) if len(steps) else 0.0,
        largest_gap_s=float(steps.max() * 1e-9) if len(steps) else 0.0,
        duplicates=duplicates,
        out_of_order=out_of_order,
        dejittered=dejittered,
        non_finite=int(np.sum(~finite)) if finite is not None else 0,
    )
    if dejittered:
        median = float(np.median(np.diff(t)))
    return CleanStream(stream, t, rows, report, median)


def check_no_reset(stream: Stream, steps: np.ndarray, max_back_s: float, stamps: str) -> None:
    """Raise if the stamps jump back by more than `max_back_s` and stay there.

    Messages a little out of order are sorted (rule 2), and a lone wild stamp
    is dropped later (rule 6): it jumps away and back, or is the first or last
    message. A clock reset (a simulation restarted, a robot clock set back)
    jumps back once between two runs of messages and goes on from there, so
    sorting would interleave two stretches of the log.

    Args:
        steps: ``np.diff`` of the stream's `stamps` in message order [ns].

    Raises:
        DataError: Naming the topic, the message and the size of the jump.
    """
    tolerance = max_back_s * 1e9
    far = np.abs(steps) > tolerance
    for k in np.flatnonzero(steps < -tolerance):
        # a reset has a run on both sides; a wild stamp is one sample away from both
        if 0 < k < len(steps) - 1 and not far[k - 1] and not far[k + 1]:
            if stamps == "header stamps":
                remedy = 'Stamp by the log times if they run on: time_source = "log" in robot.toml'
            elif stream.header_stamp_ns is not None and stream.header_stamp_ns.any():
                remedy = 'Stamp by the header stamps if they run on: time_source = "header" in robot.toml'
            else:  # a headerless type: its log times are all there is
                remedy = (
                    "Split the log at the reset (mcap filter, rosbag filter) and estimate each part"
                )
            raise DataError(
                f"topic '{stream.topic}': its {stamps} jump back {-steps[k] * 1e-9:.3f} s at "
                f"message {k + 2} of {len(steps) + 1} and go on from there: the clock was reset "
                f"(a simulation restarted?); sorting would interleave two stretches of the log. "
                f"{remedy}"
            )


def _finite_rows(
    stream: Stream, rows: np.ndarray | None, checked: Sequence[str] | None
) -> np.ndarray | None:
    """(n,) whether each of the given message rows (None: all) holds only finite values
    in the checked fields; None when they all do."""
    names = stream.fields if checked is None else [n for n in checked if n in stream.fields]
    fields = [np.asarray(stream.fields[name], dtype=np.float64) for name in names]
    if all(_all_finite(values) for values in fields):
        return None
    n = len(stream) if rows is None else len(rows)
    finite = np.ones(n, dtype=bool)
    for values in fields:
        values = values if rows is None else values[rows]
        finite &= np.isfinite(values.reshape(n, -1)).all(axis=1)
    return finite


def _all_finite(values: np.ndarray) -> bool:
    """Whether every value is finite."""
    return bool(_finite(np.ascontiguousarray(values, dtype=np.float64).reshape(-1).view(np.uint64)))


_EXPONENT = np.uint64(0x7FF0_0000_0000_0000)


@njit(cache=True, nogil=True)
def _finite(bits: np.ndarray) -> bool:
    """Whether no float64 (as its bits) is NaN or Inf: all exponent bits set (branch-free
    blocks, so the loop vectorizes)."""
    n = len(bits)
    for start in range(0, n, 4096):
        bad = 0
        for k in range(start, min(start + 4096, n)):
            bad |= (bits[k] & _EXPONENT) == _EXPONENT
        if bad:
            return False
    return True
