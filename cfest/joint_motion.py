"""Joint positions, velocities and accelerations from encoder readings.

Two Kalman smoothers (`cfest.filtering.smooth_pieces`) run on the encoders of
one segment, each tuned for what it delivers, and both restart at each
touchdown (`touchdown_cuts`): an impact changes the joint velocities faster
than any smooth model, and smoothing across it smears the impact onto the
samples before the touchdown.

* **Position and velocity**: a constant-acceleration model (white jerk; or
  constant jerk, white snap) with a wide bandwidth.
* **Acceleration**: a constant-jerk model driven by low-density white snap
  (`smoothed_acceleration`).

One model cannot serve both. Its process noise sets its bandwidth, and the
encoder noise the smoother passes grows with the bandwidth to the power 1.5
in velocity but 2.5 in acceleration. Measured on the bundled biped's jog
(0.5 m/s, 17-bit encoders; velocity outside 20 ms after touchdowns, swing-leg
acceleration in the headline window of the other foot's stance):

====================================  ================  ====================
model, process noise                  knee vel [rad/s]  knee acc [rad/s^2]
====================================  ================  ====================
constant acceleration, jerk 2000      0.023             12
constant jerk, snap 1e4               0.058             0.8
====================================  ================  ====================

The restarts matter little to the acceleration with 17-bit encoders and more
with coarser ones, whose narrower bandwidth smears an impact further (total
force x RMSE at 0.5 m/s with 14-bit encoders: 0.33 % with them, 0.36 %
without; max 1.5 % against 1.9 %).

With the commanded accelerations ``u`` as a known input (``x_{k+1} = F x_k +
B u_k``) the acceleration smoother estimates the tracking error instead of the
motion: ``q'' = u + d`` with ``d`` smooth (`smoothed_acceleration` with
``input_acceleration``).
"""

from __future__ import annotations

import itertools
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from cfest.filtering import PieceSmoother, kinematic_model, smooth_pieces
from cfest.parallel import default_workers

MIN_PIECE_SAMPLES = 20  # touchdowns closer than this do not split the smoothers
# Loose priors on [q, q', q'', q'''] at the start of a smoother run.
PRIOR_STD = (1.0, 10.0, 1000.0, 1e5)


@dataclass(frozen=True, slots=True)
class JointMotion:
    """Smoothed joint motion of one segment (T samples, J joints).

    Attributes:
        position: (T, J) [rad or m].
        velocity: (T, J) at the sample instants [rad/s or m/s].
        interval_velocity: (T, J) mean velocity over the preceding sample
            period, ``v - a dt/2 + j dt^2/6`` with the velocity model's own
            acceleration and jerk (consistent with its velocity, also at
            impacts); None unless asked for.
        acceleration: (T, J) [rad/s^2 or m/s^2], from the acceleration smoother.
        jerk: (T, J) [rad/s^3 or m/s^3], from the acceleration smoother; None
            unless asked for.
        velocity_std: (T,) velocity std, common to all joints.
        acceleration_std: (T,) acceleration std, common to all joints.
    """

    position: np.ndarray
    velocity: np.ndarray
    interval_velocity: np.ndarray | None
    acceleration: np.ndarray
    jerk: np.ndarray | None
    velocity_std: np.ndarray
    acceleration_std: np.ndarray


def touchdown_cuts(contact: np.ndarray) -> tuple[int, ...]:
    """Samples where a foot touches down, at least `MIN_PIECE_SAMPLES` apart and from the ends.

    Args:
        contact: (T, C) bool stance state.
    """
    rises = np.flatnonzero(np.any(contact[1:] & ~contact[:-1], axis=1)) + 1
    cuts: list[int] = []
    for k in rises:
        if (
            k - (cuts[-1] if cuts else 0) >= MIN_PIECE_SAMPLES
            and len(contact) - k >= MIN_PIECE_SAMPLES
        ):
            cuts.append(int(k))
    return tuple(cuts)


def joint_motion(
    position: np.ndarray,
    dt: float,
    cuts: tuple[int, ...],
    *,
    position_noise: float,
    velocity_density: float,
    acceleration_snap: float,
    order: int = 3,
    causal: bool = False,
    extras: bool = True,
) -> JointMotion:
    """Position, velocity and acceleration, both smoothers restarted at `cuts`.

    Args:
        position: (T, J) encoder readings of one segment.
        dt: Sample period [s].
        cuts: Sample indices where the smoothers restart (touchdowns).
        position_noise: Encoder noise std [rad or m].
        velocity_density: White-noise density of the velocity model: jerk for
            ``order = 3`` [rad/s^3/sqrt(Hz)], snap for ``order = 4`` [rad/s^4/sqrt(Hz)].
        acceleration_snap: White snap density of the acceleration smoother [rad/s^4/sqrt(Hz)].
        order: 3 (constant acceleration) or 4 (constant jerk) for the velocity model.
        causal: Forward filters only.
        extras: Also the interval velocity and the jerk (a long log's caller
            that needs neither saves their memory).
    """
    z = np.asarray(position, dtype=float)
    velocity_model = _smoother(dt, cuts, len(z), order, velocity_density, position_noise)
    acceleration_model = _smoother(dt, cuts, len(z), 4, acceleration_snap, position_noise)
    names = ("position", "velocity", "acceleration")
    names += ("interval_velocity", "jerk") if extras else ()
    out = {name: np.empty(z.shape) for name in names}

    def smooth(j: int) -> None:  # one joint's full smoother states at a time, not all of them
        column = z[:, j : j + 1]
        mean = velocity_model.means(_prior(column, cuts, order), column, causal)[:, 0]
        out["position"][:, j], out["velocity"][:, j] = mean[:, 0], mean[:, 1]
        if extras:
            interval = mean[:, 1] - mean[:, 2] * dt / 2
            out["interval_velocity"][:, j] = interval + (
                mean[:, 3] * dt**2 / 6 if order == 4 else 0.0
            )
        mean = acceleration_model.means(_prior(column, cuts, 4), column, causal)[:, 0]
        out["acceleration"][:, j] = mean[:, 2]
        if extras:
            out["jerk"][:, j] = mean[:, 3]

    threads = min(default_workers(len(z)), z.shape[1])  # the compiled loops release the GIL
    if threads > 1:
        with ThreadPoolExecutor(threads) as pool:
            list(pool.map(smooth, range(z.shape[1])))
    else:
        for j in range(z.shape[1]):
            smooth(j)
    return JointMotion(
        position=out["position"],
        velocity=out["velocity"],
        interval_velocity=out.get("interval_velocity"),
        acceleration=out["acceleration"],
        jerk=out.get("jerk"),
        velocity_std=velocity_model.stds(causal)[:, 1],
        acceleration_std=acceleration_model.stds(causal)[:, 2],
    )


def _smoother(dt, cuts, t: int, order: int, density: float, sigma: float) -> PieceSmoother:
    """The shared gains of a chain-of-integrators smoother with a loose prior, restarted at `cuts`."""
    return PieceSmoother(_model(order, dt, density, sigma), np.array([0, *cuts, t]))


def _model(order: int, dt: float, density: float, sigma: float):
    """The chain-of-integrators model with the loose prior every piece starts from."""
    kf = kinematic_model(order, dt, density, sigma)
    kf.P = np.diag(np.square(PRIOR_STD[:order]))
    return kf


def _prior(z: np.ndarray, cuts, order: int) -> np.ndarray:
    """(P, K, order) initial states of the pieces: the first reading, at rest."""
    x0 = np.zeros((len(cuts) + 1, z.shape[1], order))
    x0[:, :, 0] = z[np.array([0, *cuts])]
    return x0


def smoothed_acceleration(
    position: np.ndarray,
    dt: float,
    cuts: tuple[int, ...] = (),
    *,
    position_noise: float,
    snap_noise: float,
    input_acceleration: np.ndarray | None = None,
    causal: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Joint accelerations of one segment, optionally around a known input.

    Without input: the constant-jerk smoother's acceleration. With the
    commanded accelerations ``u`` as input, the model is::

        x = [q, q', d, d'],   q'' = u + d
        x_{k+1} = F x_k + B u_k,   z_k = q_k + v_k

    with ``F`` the constant-jerk chain and white snap driving ``d`` only: the
    process noise models the servo's tracking error, not the motion. The
    estimate is ``u + d``, the reference plus the smoothed tracking error.
    Being linear, the filter splits into the input's open-loop response ``s``
    (from rest at each restart) and the homogeneous model observing the
    residual ``z - s``; ``s`` takes ``u_k`` as the acceleration at sample k
    (``s_{k+1} - 2 s_k + s_{k-1} = dt^2 u_k``, what a semi-implicit
    integrator such as MuJoCo's does), so ``B = [dt^2, dt, 0, 0]``.

    Args:
        position: (T, J) encoder readings of one segment.
        dt: Sample period [s].
        cuts: Sample indices where the smoother restarts (touchdowns).
        position_noise: Encoder noise std [rad or m].
        snap_noise: White snap density of the motion (no input) or of the
            tracking error (with input) [rad/s^4/sqrt(Hz)].
        input_acceleration: (T, J) commanded accelerations, or None.
        causal: Forward filter only.

    Returns:
        (T, J) accelerations and their (T,) std, common to all joints.
    """
    z = np.asarray(position, dtype=float)
    u = None if input_acceleration is None else np.asarray(input_acceleration, dtype=float)
    if u is not None:
        if u.shape != z.shape:
            raise ValueError(f"input_acceleration must be {z.shape}, found {u.shape}")
        edges = (0, *cuts, len(z))
        s = [_double_integral(u[a:b], dt) for a, b in itertools.pairwise(edges)]
        z = z - np.concatenate(s)
    acc, std, _ = _acceleration(z, dt, cuts, position_noise, snap_noise, causal)
    return (acc if u is None else u + acc), std


def _acceleration(z, dt, cuts, position_noise, snap, causal):
    """(T, J) acceleration, (T,) its std and (T, J) jerk of the constant-jerk smoother."""
    mean, std = _run(z, dt, cuts, 4, snap, position_noise, causal)
    return mean[:, :, 2], std[:, 2], mean[:, :, 3]


def _run(z, dt: float, cuts, order: int, density: float, sigma: float, causal: bool):
    """Smoothed (T, J, order) states and (T, order) stds, restarted at `cuts` (loose prior)."""
    kf = _model(order, dt, density, sigma)
    res = smooth_pieces(kf, _prior(z, cuts, order), z, tuple(cuts), causal=causal)
    return res.mean, res.std


def _double_integral(u: np.ndarray, dt: float) -> np.ndarray:
    """(T, J) ``s`` from rest: ``s_0 = 0``, ``s_{k+1} - 2 s_k + s_{k-1} = dt^2 u_k``."""
    w = np.zeros_like(u)
    w[1:] = np.cumsum(u[:-1], axis=0) * dt  # w_{k+1} = w_k + dt u_k
    s = np.zeros_like(u)
    s[1:] = np.cumsum(w[1:], axis=0) * dt  # s_{k+1} = s_k + dt w_{k+1}
    return s
