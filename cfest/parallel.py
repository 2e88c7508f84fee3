"""Per-sample work spread over processes: contiguous, overlap-free ranges of samples.

Eq. (25) is solved sample by sample, so a long log splits into ranges that
do not depend on each other. `map_ranges` solves the first range in this
process and the others in forked worker processes. A forked worker inherits
the inputs (its pages are shared with this process until written, nothing is
copied or pickled on the way in). Results too large to send back are written
into arrays from `shared_empty`, whose pages the workers and this process
share.

Forking is used only where the OS offers it (Linux, macOS) and for logs of at
least `PARALLEL_MIN_SAMPLES`; otherwise the ranges run one after the other
here, with the same result. ``CFEST_WORKERS`` sets the number of processes.
"""

from __future__ import annotations

import mmap
import multiprocessing
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

import numpy as np

from cfest.errors import CfestError, UsageError

PARALLEL_MIN_SAMPLES = 60_000  # one minute at 1 kHz; below it a fork costs more than it saves
WORKERS_ENV = "CFEST_WORKERS"

R = TypeVar("R")
_JOBS: dict[int, tuple[Callable[..., Any], Any]] = {}  # read by forked workers only


def available_cores() -> int:
    """CPUs this process may run on."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def can_fork() -> bool:
    """Whether worker processes can be forked here."""
    return "fork" in multiprocessing.get_all_start_methods()


def default_workers(samples: int) -> int:
    """Processes for a job of `samples` samples: ``CFEST_WORKERS``, else every core for long logs.

    Raises:
        UsageError: ``CFEST_WORKERS`` is not a positive integer.
    """
    given = os.environ.get(WORKERS_ENV)
    if given:
        try:
            count = int(given)
        except ValueError:
            count = 0
        if count < 1:
            raise UsageError(f"{WORKERS_ENV}={given!r}: expected a positive integer")
        return count if can_fork() else 1
    if samples < PARALLEL_MIN_SAMPLES or not can_fork():
        return 1
    return available_cores()


def split_ranges(total: int, parts: int, align: int = 1) -> list[slice]:
    """At most `parts` contiguous ranges covering ``0..total``, split on multiples of `align`."""
    blocks = -(-total // align)
    per = -(-blocks // max(parts, 1)) * align
    return [slice(start, min(start + per, total)) for start in range(0, total, max(per, 1))]


def shared_empty(shape: int | tuple[int, ...], dtype: Any = np.float64) -> np.ndarray:
    """An uninitialized array that forked workers write into and this process reads.

    Its memory is an anonymous shared mapping: a worker forked after it was
    made writes the same pages this process sees, so nothing is pickled back.
    """
    shape = (shape,) if isinstance(shape, int) else tuple(shape)
    dtype = np.dtype(dtype)
    size = int(np.prod(shape)) * dtype.itemsize
    if size == 0:
        return np.empty(shape, dtype)
    return np.frombuffer(mmap.mmap(-1, size), dtype).reshape(shape)


def _run(key: int, rows: slice) -> Any:
    fn, job = _JOBS[key]
    return fn(job, rows)


def map_ranges(
    fn: Callable[..., R],
    job: Any,
    ranges: Sequence[slice],
    progress: Callable[[float], None] | None = None,
    local: Callable[..., Any] | None = None,
) -> list[Any]:
    """``[fn(job, r) for r in ranges]``, the first here and the others in forked processes.

    Args:
        fn: Called as ``fn(job, rows)`` for a range.
        job: The inputs every range reads; inherited by the workers, not pickled.
        ranges: The sample ranges.
        progress: Called with the fraction done.
        local: Called instead of `fn` for the first range, here, as
            ``local(job, rows, progress)`` (its progress stands for the whole);
            its return value is the first result. Default: `fn` without progress.

    Raises:
        CfestError: A worker process died (out of memory, killed).
    """
    first = local or (lambda job, rows, progress: fn(job, rows))
    if len(ranges) <= 1 or not can_fork():
        return [
            first(job, rows, progress) if i == 0 else fn(job, rows) for i, rows in enumerate(ranges)
        ]
    total = sum(r.stop - r.start for r in ranges)
    share = (ranges[0].stop - ranges[0].start) / max(total, 1)
    here = None if progress is None else (lambda f: progress(f * share))
    key = id(job)
    _JOBS[key] = (fn, job)
    try:
        context = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(len(ranges) - 1, mp_context=context) as pool:
            pending = [pool.submit(_run, key, rows) for rows in ranges[1:]]
            results = [first(job, ranges[0], here)]
            for done, future in enumerate(pending, start=1):
                results.append(future.result())
                if progress is not None:
                    progress(share + (1 - share) * done / len(pending))
    except BrokenProcessPool as err:
        raise CfestError(
            f"a worker process died while estimating ({err}); set {WORKERS_ENV}=1 to run in "
            "one process, which needs less memory"
        ) from err
    finally:
        del _JOBS[key]
    return results
