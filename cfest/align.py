"""Align a log's streams onto one timeline, the joint-state clock: `align`.

Policy, applied to every stream the config maps (counts go to its `StreamReport`):

1. **Stamps** follow ``config.time_source``; a stream whose header stamps are
   all zero (a JointTrajectory meaning "now") uses its log times instead, as
   do headerless types. When the joint states' header clock is not the
   recorder's (simulated time, an unsynchronized robot clock: their median
   header-minus-log offset exceeds ``windows.max_gap_s``), those log times
   are moved by that offset onto the header clock (`onto_header_clock`).
2. **Out of order**: stamps are stably sorted; ``out_of_order`` counts the
   messages stamped earlier than a message before them. Stamps that jump back
   by more than ``windows.max_gap_s`` between two runs of messages and go on
   from there are a clock reset, a DataError (`check_no_reset`): sorting
   would interleave two stretches of the log.
3. **Duplicates**: of messages with equal stamps the first is kept;
   ``duplicates`` counts the others.
4. **NaN and Inf**: messages holding a NaN or Inf are dropped
   (`TimelineReport.non_finite`): in the joint-state stream those with a
   non-finite joint position, in other continuous streams those with any
   non-finite value. A stretch of them is a gap like any other (rule 5).
   An IMU orientation of (0, 0, 0, 0), which a driver without an orientation
   estimate may publish instead of REP 145's ``orientation_covariance[0] =
   -1``, is absent: in every message, the IMU has no orientation; in some,
   those messages are dropped as if NaN (`TimelineReport.zero_orientation`).
5. **Timeline**: the joint-state stamps left.
6. **Gaps**: a joint-state interval longer than ``windows.max_gap_s`` splits
   the timeline into ``segments`` ((S, 2) start/stop sample indices, stop
   exclusive). A timeline sample inside a longer-than-``max_gap_s`` gap of
   another continuous stream is dropped and the timeline splits there too, so
   nothing is interpolated across a gap. A lone sample, farther than
   ``max_gap_s`` from both neighbours (a wild stamp), is dropped
   (`TimelineReport.isolated`) when other samples remain.
7. **Jitter**: within each regular run of a stream (intervals within 0.5 to
   1.5 median periods, at least `MIN_DEJITTER_RUN` samples), the stamps are
   replaced by their least-squares straight line when no stamp is off it by
   more than a quarter period (``windows.dejitter``, on by default): the
   samples were taken on a regular clock and the jitter is the stamping's,
   as with a driver stamping on receipt. `StreamReport.jitter_s` keeps the
   jitter as logged; `StreamReport.dejittered` says whether it was removed.
8. **Resampling**: continuous signals are interpolated linearly (quaternions:
   normalized linear interpolation, sign-aligned); std_msgs/Bool switches take
   the previous value (zero-order hold). Jitter is reported and absorbed.
9. **Edges**: a timeline sample before a stream's first (after its last)
   sample holds the first (last) value if within 2 sample periods (the larger
   of the stream's and the timeline's median period); further out is a
   DataError naming the topic and both time spans.

Rules 1-4 and 7 are `cfest.align_clean`, the resampling of rules 6, 8 and 9
`cfest.align_resample`, and the signals each stream becomes `cfest.align_fields`.
`alignment_notes` words what rules 2-4 and 6 dropped or reordered, for the user.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import Any

import numpy as np

from cfest.align_clean import (
    MIN_DEJITTER_RUN,
    CleanStream,
    TimelineReport,
    clean_stream,
    dejitter,
    onto_header_clock,
    without_zero_orientation,
)
from cfest.align_fields import at_timeline, commands, contacts, efforts, imu, joint_order, truth
from cfest.align_merge import merge_joint_sets
from cfest.align_resample import Resampler, gap_mask
from cfest.config import RobotConfig
from cfest.errors import TOPIC_CUTOFF, DataError, TopicNotFound, closest
from cfest.logs.records import RawLog
from cfest.logs.roles import topic_roles
from cfest.signals import BOOL, SignalSet, Stream

__all__ = ["MIN_DEJITTER_RUN", "TimelineReport", "align", "alignment_notes", "dejitter"]


def _stream(
    log: RawLog, topic: str, types: tuple[str, ...], role: str, mapped: Sequence[str] = ()
) -> Stream:
    stream = log.streams.get(topic)
    if stream is None:
        if topic in log.topics:
            raise DataError(
                f"topic '{topic}' ({role}) is in {log.path} but was not decoded; "
                "read the log with read_log(path, config_topics(config))"
            )
        others = [t for t in log.topics if t not in mapped]  # a mapped one is no alternative
        raise TopicNotFound(
            f"topic '{topic}' ({role}) not in log {log.path}{closest(topic, others, TOPIC_CUTOFF)}; "
            f"topics: {', '.join(sorted(log.topics))}"
        )
    if stream.msgtype not in types:
        raise DataError(
            f"topic '{topic}' ({role}) has type {stream.msgtype}; expected {' or '.join(types)}"
        )
    return stream


def align(log: RawLog, config: RobotConfig, joint_names: Sequence[str]) -> SignalSet:
    """Resample the config's streams onto the joint-state clock (policy: module docstring).

    Args:
        log: A log read with at least the config's topics (`cfest.logs.config_topics`).
        config: The robot config: topics, joint map, time source, max gap.
        joint_names: The model's actuated joints (URDF names), in model order
            (a string: one joint).

    Raises:
        TopicNotFound: A mapped topic is absent.
        ModelMismatch: Joint names of the log and the model differ.
        DataError: A stream is empty, of the wrong type, or does not cover the timeline.
        ConfigError: Contact switches are mapped for some contacts only, or a
            Float64MultiArray command has no ``topics.command_joints``.
    """
    joints = (joint_names,) if isinstance(joint_names, str) else tuple(joint_names)
    roles = {r.topic: r for r in topic_roles(config)}
    mapped = tuple(roles)
    streams = {t: _stream(log, t, r.types, r.role, mapped) for t, r in roles.items()}
    merged = {t: merge_joint_sets(s, joints, config) for t, s in streams.items()}
    streams = {t: stream for t, (stream, _) in merged.items()}
    imu_topic, zeros = config.topics.imu, 0
    if imu_topic is not None:
        streams[imu_topic], zeros = without_zero_orientation(streams[imu_topic])
    js = streams[config.topics.joint_states]
    if "position" not in js.fields:
        raise DataError(f"topic '{js.topic}' carries no joint positions")
    shifts: dict[str, int] = {}
    if config.time_source == "header":
        streams, shifts = onto_header_clock(streams, js.topic, config.windows.max_gap_s)
    with ThreadPoolExecutor(_workers()) as pool:
        cleaned = _clean_all(streams, js.topic, config, pool)
        if zeros:
            _amend_report(cleaned, imu_topic, zero_orientation=zeros)
        for topic, shift in shifts.items():
            _amend_report(cleaned, topic, clock_shift_s=shift * 1e-9)
        for topic, (_, sets) in merged.items():
            if sets is not None:
                _amend_report(cleaned, topic, joint_sets=sets)
        timeline = cleaned[js.topic]
        order = joint_order(js.topic, js.names, joints, config)
        others = [c for tp, c in cleaned.items() if tp != js.topic]
        for clean in others:
            if len(clean.t) == 0:
                raise DataError(
                    f"topic '{clean.stream.topic}' ({roles[clean.stream.topic].role}) has no "
                    f"finite samples: all {clean.report.count} messages hold NaN or Inf"
                )
        keep, segments, isolated = _timeline(timeline, others, config.windows.max_gap_s)
        t = timeline.t[keep]
        position = at_timeline(timeline, keep, "position", order)
        if len(t) < 2:
            non_finite = getattr(timeline.report, "non_finite", 0)
            repeated = timeline.report.duplicates
            raise DataError(
                f"topic '{js.topic}' has {len(t)} usable samples of {timeline.report.count} "
                f"({non_finite} with NaN/Inf positions"
                + (f", {repeated} repeating an earlier stamp" if repeated else "")
                + "); at least 2 are needed"
            )
        signals = _resampled(config, cleaned, (timeline, keep, order), t, joints, pool)
    report = dataclasses.replace(timeline.report, isolated=isolated)
    return SignalSet(
        stamp_ns=t,
        joint_names=joints,
        contact_names=config.contact_names,
        joint_position=position,
        **signals,
        reports=(report, *(c.report for c in others)),
        segments=segments,
    )


def _amend_report(cleaned: dict[str, CleanStream], topic: str, **found: Any) -> None:
    """`cleaned[topic]` with its report given what alignment found before cleaning."""
    clean = cleaned[topic]
    cleaned[topic] = dataclasses.replace(clean, report=dataclasses.replace(clean.report, **found))


def _resampled(
    config: RobotConfig,
    cleaned: dict[str, CleanStream],
    here: tuple[CleanStream, np.ndarray, np.ndarray],
    t: np.ndarray,
    joints: tuple[str, ...],
    pool: ThreadPoolExecutor,
) -> dict[str, Any]:
    """The `SignalSet` fields other than the timeline and joint positions, built in `pool`.

    Args:
        config: The robot config.
        cleaned: Every mapped stream, cleaned.
        here: The joint-state stream, its samples kept on the timeline, its model order.
        t: The timeline [ns].
        joints: The model's joints.
        pool: Threads to build the fields in.
    """
    timeline, keep, order = here
    rs = Resampler(t, timeline.median_step if len(t) == len(timeline.t) else None)
    js_fields = timeline.stream.fields
    velocity = at_timeline(timeline, keep, "velocity", order) if "velocity" in js_fields else None
    effort, imu_fields, command_fields, contact_fields, truth_fields = _in_order(pool, [
        partial(_then_forget, rs, efforts, config, cleaned, rs, joints, here),
        partial(_then_forget, rs, imu, config, cleaned, rs),
        partial(_then_forget, rs, commands, config, cleaned, rs, joints),
        partial(_then_forget, rs, contacts, config, cleaned, rs, len(t)),
        partial(_then_forget, rs, truth, config, cleaned, rs, joints),
    ])  # fmt: skip
    return {
        "joint_velocity": velocity,
        "joint_effort": effort,
        **imu_fields,
        **command_fields,
        **contact_fields,
        "truth": truth_fields,
    }


def _then_forget(rs: Resampler, build: Callable[..., Any], *args: Any) -> Any:
    """`build(*args)`, then drop what `rs` kept for this thread."""
    try:
        return build(*args)
    finally:
        rs.forget()


def _workers() -> int:
    """Threads to align with: the usable cores, at most 4."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return min(cores or 1, 4)


def _in_order(pool: ThreadPoolExecutor, tasks: Sequence[Callable[[], Any]]) -> list[Any]:
    """Each task's result, run in `pool`; the first task (in order) to raise raises,
    as when they run one after the other."""
    futures = [pool.submit(task) for task in tasks]
    return [future.result() for future in futures]


def _clean_all(
    streams: dict[str, Stream], js_topic: str, config: RobotConfig, pool: ThreadPoolExecutor
) -> dict[str, CleanStream]:
    """Each stream cleaned (rules 1-4, 7); the joint-state stream is checked on positions."""
    regularize = config.windows.dejitter
    tasks = [
        partial(
            clean_stream,
            s,
            config.time_source,
            regularize,
            ("position",) if t == js_topic else None,
            config.windows.max_gap_s,
        )
        for t, s in streams.items()
    ]
    return dict(zip(streams, _in_order(pool, tasks), strict=True))


def _timeline(
    timeline: CleanStream, others: list[CleanStream], max_gap_s: float
) -> tuple[np.ndarray, np.ndarray, int]:
    """Indices of the kept joint-state samples, the (S, 2) segments over them, and
    how many lone samples were dropped."""
    max_gap = round(max_gap_s * 1e9)
    inside = np.zeros(len(timeline.t), dtype=bool)
    for clean in others:
        if clean.stream.msgtype != BOOL:
            inside |= gap_mask(clean.t, timeline.t, max_gap)
    keep = np.flatnonzero(~inside)
    breaks = (np.diff(keep) > 1) | (np.diff(timeline.t[keep]) > max_gap)
    starts = np.concatenate([[0], np.flatnonzero(breaks) + 1]).astype(np.int64)
    lengths = np.diff(np.append(starts, len(keep)))
    lone = lengths == 1
    if lone.any() and len(keep) > lone.sum():
        keep = keep[~np.repeat(lone, lengths)]
        lengths = lengths[~lone]
        starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    else:
        lone[:] = False
    return keep, np.stack([starts, starts + lengths], axis=1), int(lone.sum())


def alignment_notes(signals: SignalSet) -> list[str]:
    """One line per stream that alignment had to repair: what it dropped or reordered."""
    notes = []
    for report in signals.reports:
        parts = []
        if report.duplicates:
            parts.append(f"{report.duplicates} duplicate stamps dropped")
        if report.out_of_order:
            parts.append(f"{report.out_of_order} out-of-order messages sorted")
        zeros = getattr(report, "zero_orientation", 0)
        if zeros and zeros == report.count:
            parts.append(
                "orientation (0, 0, 0, 0) in every message: taken as not logged (REP 145 marks "
                "that with orientation_covariance[0] = -1)"
            )
        elif zeros:
            parts.append(f"{zeros} messages with orientation (0, 0, 0, 0) dropped")
        sets = getattr(report, "joint_sets", None)
        if sets is not None:
            parts.append(sets.note())
        shift = getattr(report, "clock_shift_s", 0.0)
        if shift:
            parts.append(
                f"no header stamps; its log times were moved onto the header clock by {shift:+.3f} s "
                f"(the joint states' median header-minus-log offset)"
            )
        non_finite = getattr(report, "non_finite", 0) - (zeros if zeros < report.count else 0)
        if non_finite:
            parts.append(f"{non_finite} rows with NaN/Inf dropped")
        if getattr(report, "isolated", 0):
            parts.append(
                f"{report.isolated} lone sample(s) dropped (wild stamps: farther than "  # type: ignore[attr-defined]
                "windows.max_gap_s from both neighbours)"
            )
        if parts:
            notes.append(f"topic '{report.topic}': {', '.join(parts)}")
    return notes
