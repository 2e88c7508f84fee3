"""Cutting an aligned log to a time range, and an estimate to some contacts."""

from __future__ import annotations

import dataclasses

import numpy as np

from cfest.errors import UsageError, closest
from cfest.forces import ForceEstimate
from cfest.signals import SignalSet


def crop_signals(signals: SignalSet, start_s: float | None, end_s: float | None) -> SignalSet:
    """The samples between `start_s` and `end_s` seconds from the log's start.

    Raises:
        UsageError: The range is empty or holds fewer than 2 samples.
    """
    if start_s is None and end_s is None:
        return signals
    t = signals.time_s
    lo = -np.inf if start_s is None else start_s
    hi = np.inf if end_s is None else end_s
    keep = (t >= lo) & (t <= hi)
    if keep.sum() < 2:
        raise UsageError(
            f"time range [{'start' if start_s is None else start_s}, "
            f"{'end' if end_s is None else end_s}] s holds {int(keep.sum())} samples; "
            f"the log spans 0 to {t[-1]:.3f} s"
        )
    rows = np.flatnonzero(keep)
    first, last = int(rows[0]), int(rows[-1]) + 1
    changes: dict[str, object] = {}
    for field in dataclasses.fields(signals):
        value = getattr(signals, field.name)
        if isinstance(value, np.ndarray) and field.name != "segments" and len(value) == len(t):
            changes[field.name] = value[first:last]
    changes["truth"] = {k: v[first:last] for k, v in signals.truth.items()}
    if signals.segments is not None:
        seg = np.clip(np.asarray(signals.segments) - first, 0, last - first)
        changes["segments"] = seg[seg[:, 1] > seg[:, 0]]
    return dataclasses.replace(signals, **changes)


def range_notes(signals: SignalSet, start_s: float | None, end_s: float | None) -> list[str]:
    """A line for each end of the time range that lies outside the log (it was clipped)."""
    t = signals.time_s
    notes = []
    if start_s is not None and start_s < t[0]:
        notes.append(
            f"--start {start_s:g} s is before the log's start (0 s): the estimate starts there"
        )
    if end_s is not None and end_s > t[-1]:
        notes.append(
            f"--end {end_s:g} s is past the log's end ({t[-1]:.3f} s): the estimate ends there"
        )
    return notes


def check_contacts(names: tuple[str, ...] | None, known: tuple[str, ...]) -> None:
    """Check the contacts a user named (None: all) against the robot's.

    Raises:
        UsageError: A name is not a contact, or is given twice.
    """
    for i, name in enumerate(names or ()):
        if name not in known:
            raise UsageError(
                f"--contacts: '{name}' is not a contact{closest(name, known)}; "
                f"contacts: {', '.join(known)}"
            )
        if name in names[:i]:
            raise UsageError(f"--contacts: '{name}' is given twice")


def select_contacts(forces: ForceEstimate, names: tuple[str, ...] | None) -> ForceEstimate:
    """The estimate with only the named contacts' per-contact columns (the total stays whole).

    Raises:
        UsageError: A name is not a contact.
    """
    if names is None:
        return forces
    check_contacts(names, forces.contact_names)
    idx = [forces.contact_names.index(n) for n in names]
    return dataclasses.replace(
        forces,
        contact_names=tuple(names),
        contact_force_world=forces.contact_force_world[:, idx],
        observable=forces.observable[:, idx],
        split_force_world=forces.split_force_world[:, idx],
        contact=forces.contact[:, idx],
        touchdown=forces.touchdown[:, idx],
    )
