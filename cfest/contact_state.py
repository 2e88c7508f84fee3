"""Which contacts are in stance at each sample, and the touchdown windows.

Eq. (25) needs the stance set at every sample. Sources, in the order a log
offers them: contact switches (`contact_from_switches`), foot kinematics
(`contact_from_kinematics`: the contact point is near the ground and still),
and, in a second pass, hysteresis on the estimated normal force
(`refine_contact`). A switch or a schedule alone leaves liftoff spikes: a foot
stays loaded for several ms after the commanded liftoff (EQUATIONS.md). The
two-pass flow is

    candidate = extend_contact(switches, stamp_ns, LIFTOFF_EXTENSION_S)
    first = estimate_forces(robot, state, candidate, ...)
    contact = refine_contact(candidate, first)
    final = estimate_forces(robot, state, contact, ...)

Per-contact normal forces are determined only where observable (single
stance); elsewhere the refinement reads the split, so it is only as good as
the split there.

After a touchdown the foot is still decelerating and the no-slip constraint
(eq. 3) does not hold: `touchdown_windows` marks those samples.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from numba import njit

from cfest.contact_kinematics import contact_kinematics
from cfest.errors import DataError

LIFTOFF_EXTENSION_S = 0.015  # a foot stays loaded 7-9 ms past the commanded liftoff
ON_FRACTION = 0.04  # normal force above this fraction of body weight: contact starts
OFF_FRACTION = 0.02  # below this: contact ends


def _bool_matrix(x: Any, name: str) -> np.ndarray:
    arr = np.asarray(x)
    if arr.ndim != 2:
        raise DataError(f"{name} must be (T, C), found shape {arr.shape}")
    if arr.dtype != bool:
        if not np.all(np.isfinite(arr.astype(float))):
            raise DataError(f"{name} has non-finite values")
        arr = arr.astype(float) > 0.5
    return arr.copy()


def _ns(stamp_ns: np.ndarray, seconds: float) -> tuple[np.ndarray, int]:
    """Stamps as int64 ns, and a duration in ns: compared exactly, without float rounding."""
    return np.asarray(stamp_ns, dtype=np.int64), round(seconds * 1e9)


def contact_from_switches(switch: np.ndarray) -> np.ndarray:
    """(T, C) bool stance state from contact switches (bool, or 0/1 values)."""
    return _bool_matrix(switch, "contact_switch")


def _runs(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Start, stop (exclusive) and value of each run of equal values in 1-D bool x."""
    edges = np.flatnonzero(np.diff(x.astype(np.int8))) + 1
    starts = np.concatenate([[0], edges])
    stops = np.concatenate([edges, [len(x)]])
    return starts, stops, x[starts]


def remove_short_runs(
    contact: np.ndarray, stamp_ns: np.ndarray, min_on_s: float, min_off_s: float
) -> np.ndarray:
    """Drop stance runs shorter than `min_on_s`, then fill gaps shorter than `min_off_s` [s].

    Runs touching the ends of the log are kept: their length is unknown.
    """
    out = np.array(contact, dtype=bool)
    for value, min_s in ((True, min_on_s), (False, min_off_s)):
        t, min_ns = _ns(stamp_ns, min_s)
        for c in range(out.shape[1]):
            starts, stops, vals = _runs(out[:, c])
            for s, e, v in zip(starts, stops, vals, strict=True):
                inner = s > 0 and e < len(t)
                if v == value and inner and t[e] - t[s] < min_ns:
                    out[s:e, c] = not value
    return out


def hysteresis(values: np.ndarray, on: float, off: float) -> np.ndarray:
    """(T, C) bool: True from a sample above `on` until the next one below `off`.

    NaN and infinities count as below `off`. Starts False. One compiled pass
    per column.
    """
    x = np.ascontiguousarray(values, dtype=float).reshape(len(values), -1)
    out = np.empty(x.shape, dtype=np.bool_)
    _hysteresis(x, float(on), float(off), out)
    return out.reshape(np.shape(values))


@njit(cache=True, nogil=True)
def _hysteresis(x, on, off, out):
    for c in range(x.shape[1]):
        state = False
        for k in range(x.shape[0]):
            v = x[k, c]
            finite = np.isfinite(v)
            if finite and v > on:
                state = True
            elif not finite or v < off:
                state = False
            out[k, c] = state


def contact_from_force(
    normal_force: np.ndarray,
    stamp_ns: np.ndarray,
    weight: float,
    *,
    on_fraction: float = ON_FRACTION,
    off_fraction: float = OFF_FRACTION,
    min_on_s: float = 0.01,
    min_off_s: float = 0.005,
) -> np.ndarray:
    """(T, C) stance state by hysteresis on normal forces [N].

    Contact starts above ``on_fraction * weight`` and ends below
    ``off_fraction * weight``; runs shorter than the minimum durations are dropped.
    """
    if not 0.0 <= off_fraction <= on_fraction:
        raise DataError(
            f"need 0 <= off_fraction <= on_fraction, found {off_fraction}, {on_fraction}"
        )
    state = hysteresis(np.asarray(normal_force, float), on_fraction * weight, off_fraction * weight)
    return remove_short_runs(state, stamp_ns, min_on_s, min_off_s)


def extend_contact(
    contact: np.ndarray, stamp_ns: np.ndarray, after_s: float = LIFTOFF_EXTENSION_S
) -> np.ndarray:
    """Keep each stance `after_s` [s] longer: the candidate set for `refine_contact`."""
    t, after_ns = _ns(stamp_ns, after_s)
    out = np.array(contact, dtype=bool)
    for c in range(out.shape[1]):
        liftoff = np.flatnonzero(out[:-1, c] & ~out[1:, c]) + 1
        for s in liftoff:
            e = np.searchsorted(t, t[s - 1] + after_ns, side="right")
            out[s:e, c] = True
    return out


def refine_contact(
    initial: np.ndarray,
    estimate: Any,
    *,
    weight: float | None = None,
    on_fraction: float = ON_FRACTION,
    off_fraction: float = OFF_FRACTION,
    min_on_s: float = 0.01,
    min_off_s: float = 0.005,
) -> np.ndarray:
    """Second pass: stance where the candidate says so and the estimated normal force agrees.

    Within each candidate stance run, contact is the first hysteresis run of
    the estimated normal force (``split_force_world`` z, equal to the
    observable force where there is one): a liftoff inside a candidate run is
    final, so an estimate made wrong by a foot already in the air cannot bring
    it back.

    Args:
        initial: (T, C) candidate stance state the estimate was made with.
        estimate: The `cfest.forces.ForceEstimate` of that pass.
        weight: Body weight [N]; default ``estimate.metadata["weight"]``.
    """
    initial = _bool_matrix(initial, "initial")
    weight = float(estimate.metadata["weight"] if weight is None else weight)
    normal = np.where(initial, estimate.split_force_world[..., 2], np.nan)
    force_state = contact_from_force(
        normal,
        estimate.stamp_ns,
        weight,
        on_fraction=on_fraction,
        off_fraction=off_fraction,
        min_on_s=min_on_s,
        min_off_s=min_off_s,
    )
    return _first_runs_within(force_state & initial, initial)


def _first_runs_within(inner: np.ndarray, outer: np.ndarray) -> np.ndarray:
    """(T, C) bool: in each run of `outer`, the first run of `inner` (which lies inside `outer`).

    A run of `inner` cannot span two runs of `outer`, since these are apart; so
    a run of `inner` is kept when no earlier one began in the same `outer` run.
    """
    before = np.zeros((1, inner.shape[1]), dtype=bool)
    inner_starts = inner & ~np.concatenate([before, inner[:-1]])
    outer_run = np.cumsum(outer & ~np.concatenate([before, outer[:-1]]), axis=0)
    out = np.zeros_like(inner)
    for c in range(inner.shape[1]):
        at = np.flatnonzero(inner_starts[:, c])  # where each run of `inner` begins
        first = np.ones(len(at), dtype=bool)
        first[1:] = np.diff(outer_run[at, c]) > 0  # no earlier run in this `outer` run
        run = np.cumsum(inner_starts[:, c]) - 1  # the run of `inner` each sample is in
        out[:, c] = inner[:, c] & first[np.maximum(run, 0)] if len(at) else False
    return out


def contact_from_kinematics(
    point_world: np.ndarray,
    point_velocity_world: np.ndarray,
    stamp_ns: np.ndarray,
    *,
    height_threshold: float = 0.01,
    speed_threshold: float = 0.15,
    ground_height: float | None = None,
    min_on_s: float = 0.01,
    min_off_s: float = 0.01,
) -> np.ndarray:
    """(T, C) stance state: the contact point is near the ground and nearly still.

    Args:
        point_world: (T, C, 3) contact points [m] (`cfest.estimate.contact_kinematics`).
        point_velocity_world: (T, C, 3) their no-slip velocities ``J v`` [m/s].
        stamp_ns: (T,) stamps [ns].
        height_threshold: Above the ground by less than this [m].
        speed_threshold: Moving slower than this [m/s].
        ground_height: Ground z [m]; default: per contact, the 2nd percentile of
            its height (the foot is on the ground part of the time).
    """
    z = point_world[..., 2]
    ground = (
        np.percentile(z, 2.0, axis=0)
        if ground_height is None
        else np.full(z.shape[1], ground_height)
    )
    speed = np.linalg.norm(point_velocity_world, axis=2)
    state = (z - ground < height_threshold) & (speed < speed_threshold)
    return remove_short_runs(state, stamp_ns, min_on_s, min_off_s)


def detect_contact(robot: Any, state: Any, *, estimate: Any = None, **options: Any) -> np.ndarray:
    """(T, C) stance state without switches: foot kinematics, refined by an estimate if given.

    Args:
        robot: The `cfest.model.RobotModel`.
        state: The `cfest.state.RobotState`.
        estimate: A `ForceEstimate` made with the kinematic contact state; when
            given, the result is `refine_contact` of the kinematic state.
        options: Keywords of `contact_from_kinematics`.
    """
    points, velocity = [], []
    for start in range(0, len(state), 4096):
        kin = contact_kinematics(
            robot, state.q[start : start + 4096], state.v[start : start + 4096]
        )
        points.append(kin.point_world)
        velocity.append(kin.point_velocity_world)
    kinematic = contact_from_kinematics(
        np.concatenate(points), np.concatenate(velocity), state.stamp_ns, **options
    )
    return kinematic if estimate is None else refine_contact(kinematic, estimate)


def touchdown_windows(contact: np.ndarray, stamp_ns: np.ndarray, window_s: float) -> np.ndarray:
    """(T, C) bool: in stance, less than `window_s` [s] after the stance began.

    A stance already on at the first sample is not a touchdown.
    """
    contact = _bool_matrix(contact, "contact")
    t, window_ns = _ns(stamp_ns, window_s)
    out = np.zeros_like(contact)
    for c in range(contact.shape[1]):
        onsets = np.flatnonzero(contact[1:, c] & ~contact[:-1, c]) + 1
        if len(onsets) == 0:
            continue
        last = np.full(len(t), -1)  # each sample's latest onset so far (its index in `onsets`)
        last[onsets] = np.arange(len(onsets))
        np.maximum.accumulate(last, out=last)
        since = t - t[onsets[np.maximum(last, 0)]]
        out[:, c] = contact[:, c] & (last >= 0) & (since < window_ns)
    return out


def contact_patterns(contact: np.ndarray) -> Iterator[tuple[tuple[int, ...], np.ndarray]]:
    """Yield (stance contacts, sample indices) for each stance pattern in (B, C) `contact`."""
    codes = contact.astype(np.int64) @ (np.int64(1) << np.arange(contact.shape[1], dtype=np.int64))
    values, inverse = np.unique(codes, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(len(values) + 1))
    for j, code in enumerate(values):
        if code:
            stance = tuple(i for i in range(contact.shape[1]) if (int(code) >> i) & 1)
            yield stance, order[bounds[j] : bounds[j + 1]]
