"""One joint stream from a topic that several nodes publish to, each with its own joints.

A robot's ``/joint_states`` often carries the messages of more than one
publisher: the legs' driver and an arm's, or one driver per leg. Each message
names only its publisher's joints, and the reader gives one `Stream` per joint
set (`Stream.parts`). `merge_joint_sets` makes them one stream: the set with
the most messages gives the samples, and each joint only another set names is
interpolated linearly onto them, by the config's time source.

Where the model needs such a joint, it is NaN outside its set's messages and
across their gaps longer than ``windows.max_gap_s``: the aligner drops those
samples (rule 4) rather than hold a joint still where it was not logged.
Joints the model does not use are held at their first and last values.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cfest.config import RobotConfig
from cfest.signals import Stream


@dataclass(frozen=True, slots=True)
class MergedSets:
    """What `merge_joint_sets` did, for the alignment notes.

    Attributes:
        main: The number of joints and of messages of the set that gives the samples.
        added: Per other set: the joints it added (log names) and its message count.
    """

    main: tuple[int, int]
    added: tuple[tuple[tuple[str, ...], int], ...]

    def note(self) -> str:
        """One clause for the topic's alignment note."""
        sets = "; ".join(
            f"{list(names) if names else 'no other joints'} in {count} messages"
            for names, count in self.added
        )
        joints, count = self.main
        return (
            f"{len(self.added) + 1} joint sets (publishers): the largest, {joints} joints in "
            f"{count} messages, gives the samples, and the joints the others add are interpolated "
            f"onto them ({sets}); outside a model joint's messages, and across their gaps over "
            "windows.max_gap_s, a sample has none of its values (NaN)"
        )


def merge_joint_sets(
    stream: Stream, joints: tuple[str, ...], config: RobotConfig
) -> tuple[Stream, MergedSets | None]:
    """The stream with its parts' joints as more columns of its fields.

    Args:
        stream: A joint-state or joint-command stream, with `Stream.parts`.
        joints: The model's joints (URDF names).
        config: Gives the time source, the joint map and ``windows.max_gap_s``.

    Returns:
        The merged stream (no parts), and what was merged (None: `stream` had no parts).
    """
    if not stream.parts:
        return stream, None
    needed = set(joints)
    max_gap = round(config.windows.max_gap_s * 1e9)
    names, fields, added = list(stream.names), dict(stream.fields), []
    for part in stream.parts:
        new = [k for k, name in enumerate(part.names) if name not in names]
        added.append((tuple(part.names[k] for k in new), len(part)))
        if not new:
            continue
        at, times = _clocks(stream, part, config.time_source)
        gaps = [max_gap if config.urdf_joint_name(part.names[k]) in needed else None for k in new]
        for field, values in stream.fields.items():
            block = np.full((len(stream), len(new)), np.nan)  # NaN where the part lacks it
            source = part.fields.get(field)
            if source is not None and source.ndim == 2:
                for j, (k, gap) in enumerate(zip(new, gaps, strict=True)):
                    block[:, j] = interpolate(at, times, source[:, k], gap)
            fields[field] = np.concatenate([values.reshape(len(values), -1), block], axis=1)
        names += [part.names[k] for k in new]
    merged = replace(stream, fields=fields, names=tuple(names), parts=())
    return merged, MergedSets((len(stream.names), len(stream)), tuple(added))


def _clocks(stream: Stream, part: Stream, source: str) -> tuple[np.ndarray, np.ndarray]:
    """The stamps to interpolate `part` onto `stream` by: the time source's, or the
    log times where either lacks header stamps (the recorder's clock is both's)."""
    headers = (stream.header_stamp_ns, part.header_stamp_ns)
    if source == "header" and all(h is not None and np.all(h != 0) for h in headers):
        return stream.header_stamp_ns, part.header_stamp_ns
    return stream.log_time_ns, part.log_time_ns


def interpolate(
    at: np.ndarray, times: np.ndarray, values: np.ndarray, max_gap: int | None
) -> np.ndarray:
    """`values` (at `times` [ns]) linearly at `at` [ns], from their finite samples.

    With `max_gap` [ns], NaN outside the samples' span and between two samples
    farther apart than it; without, the first and last values are held.
    """
    finite = np.isfinite(values)
    times, values = times[finite], values[finite]
    if len(times) == 0:
        return np.full(len(at), np.nan)
    if np.any(np.diff(times) < 0):
        order = np.argsort(times, kind="stable")
        times, values = times[order], values[order]
    base = times[0]  # ns since the first sample: exact in float64 for years
    x, xp = (at - base).astype(float), (times - base).astype(float)
    out = np.interp(x, xp, values)
    if max_gap is not None:
        after = np.searchsorted(times, at, side="left")  # the first sample at or after
        next_at = times[np.minimum(after, len(times) - 1)]
        before = times[np.maximum(after - 1, 0)]
        inside = (after > 0) & (after < len(times)) & (next_at - before <= max_gap)
        out[~(inside | (next_at == at))] = np.nan  # at a sample itself: its value
    return out
