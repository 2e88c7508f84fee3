"""The reconstructed robot state: q, v, a at every sample, in pinocchio's conventions.

`cfest.reconstruct.reconstruct_state` fills it from a `SignalSet` with Kalman
filtering and smoothing. The estimators read it; the recorder animates it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cfest.errors import DataError


@dataclass(frozen=True, slots=True)
class RobotState:
    """Configuration, velocity and acceleration at every sample.

    Base parts follow pinocchio (see `cfest.model`): for a free-flyer, ``v[:, :6]``
    is the base twist in the base frame and ``a[:, :6]`` its spatial acceleration
    in the base frame; for a planar base, the base joints' rates.

    Attributes:
        stamp_ns: (T,) int64 sample stamps [ns].
        q: (T, nq) configurations.
        v: (T, nv) velocities.
        a: (T, nv) accelerations, as measured (filtered and smoothed).
        v_std: (T, nv) standard deviation of `v` where a filter gives one, else None
            (`cfest.reconstruct` stores it in float32: a std needs no more).
        a_std: (T, nv) standard deviation of `a` where a filter gives one, else None
            (float32, as `v_std`).
        contact: (T, C) bool contact state the reconstruction assumed.
        base_linear_acceleration_world: (T, 3) base origin acceleration, world [m/s^2].
        base_linear_velocity_world: (T, 3) base origin velocity, world [m/s].
        segments: (S, 2) start/stop sample indices of the segments filtered apart.
        metadata: What the reconstruction did (models, noise figures, modes).
        base_sources: Per segment start, what its base motion was made from
            (`cfest.reconstruct.BaseSources`), so that a reconstruction recycling this state
            computes leg odometry again only where the contacts changed, and the
            attitude not at all where the still phases are the same; None for
            states made otherwise.
    """

    stamp_ns: np.ndarray
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    contact: np.ndarray
    base_linear_acceleration_world: np.ndarray
    base_linear_velocity_world: np.ndarray
    v_std: np.ndarray | None = None
    a_std: np.ndarray | None = None
    segments: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)
    base_sources: dict[int, Any] | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = len(self.stamp_ns)
        for name in ("q", "v", "a", "contact"):
            value = getattr(self, name)
            if len(value) != t:
                raise DataError(f"state.{name} has {len(value)} rows for {t} samples")

    def __len__(self) -> int:
        return len(self.stamp_ns)
