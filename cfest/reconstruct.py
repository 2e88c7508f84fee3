"""Reconstruct q, v, a at every sample from encoders, the IMU and the contact state.

Per segment of the log (`SignalSet.segments`):

1. Joints (`cfest.joint_motion`): Kalman filters and RTS smoothers (zero
   phase; ``causal=True`` keeps the forward filters) on each encoder, one for
   position and velocity, one for acceleration. Position noise defaults to
   the encoder quantization, ``2π/2^bits/√12``. The velocity smoother is a
   constant-acceleration model (white jerk; or constant jerk, white snap) that
   restarts at each touchdown: an impact changes the joint velocities faster
   than any smooth model, and smoothing across it smears the impact onto the
   samples before touchdown. Measured on the bundled biped's jog (17-bit
   encoders, outside 20 ms after touchdowns, knee velocity RMSE): constant
   acceleration 0.023 rad/s without the restarts, 0.013 with them; constant
   jerk 0.017 and 0.014. Hence the default: constant acceleration with
   restarts. The accelerations come from a constant-jerk smoother of low
   process noise, with the same restarts: the velocity smoother's bandwidth
   passes 12 rad/s^2 RMS of encoder noise into the knee acceleration, this
   one 0.8 (`cfest.joint_motion`).
2. Base attitude and angular motion (`cfest.base_motion`): fixed for a
   prismatic base; from the IMU for a free-flyer.
3. Base linear motion (`cfest.leg_odometry`): leg odometry in stance, except for
   `touchdown_s` after each touchdown when the foot is still settling, fused
   with the accelerometer.

Segments shorter than `MIN_SEGMENT_SAMPLES` are skipped: their rows are NaN,
they are left out of ``RobotState.segments`` and listed in
``metadata["skipped_segments"]``. If no segment is long enough, `DataError`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Literal, get_args

import numpy as np

from cfest.base_motion import (
    AngularMotion,
    BaseGeometry,
    angular_motion,
    base_geometry,
    fixed_attitude,
    imu_to_base_acceleration,
)
from cfest.errors import DataError, check_choice
from cfest.joint_motion import JointMotion, joint_motion, touchdown_cuts
from cfest.leg_odometry import Odometry, base_position, fuse_linear, leg_odometry
from cfest.model import RobotModel, columns
from cfest.rotations import matrix_quaternion
from cfest.signals import SignalSet
from cfest.state import RobotState

MIN_SEGMENT_SAMPLES = 100
MIN_POSITION_NOISE = 1e-7  # floor on the joint position noise std [rad]
DEFAULT_POSITION_NOISE = 1e-5  # without encoder_bits or a figure [rad]

JointModel = Literal["constant_acceleration", "constant_jerk"]
VelocityConvention = Literal["instant", "interval"]


@dataclass(frozen=True, slots=True)
class NoiseFigures:
    """The noise figures the filters use (SI units, see `cfest.config.FilterConfig`).

    Attributes:
        joint_position: Encoder noise std [rad or m].
        joint_jerk: Joint white jerk density, constant-acceleration model
            [rad/s^3/sqrt(Hz)].
        joint_snap: Joint white snap density, constant-jerk velocity model
            [rad/s^4/sqrt(Hz)].
        joint_acceleration_snap: Joint white snap density of the acceleration
            smoother [rad/s^4/sqrt(Hz)].
        tracking_error_snap: White snap density of the servo's tracking error,
            for accelerations fused with the commands
            (`cfest.references.fused_acceleration`) [rad/s^4/sqrt(Hz)].
        gyro: Gyro noise std [rad/s].
        angular_jerk: Base angular white jerk density [rad/s^3/sqrt(Hz)].
        accel: Accelerometer noise std [m/s^2].
        base_jerk: Base linear white jerk density [m/s^3/sqrt(Hz)].
        leg_odometry: Stance-foot velocity noise std [m/s].
        accel_bias_walk: Accelerometer bias random walk [m/s^2/sqrt(s)].
        accel_bias_prior: Accelerometer bias prior std [m/s^2].
        touchdown_s: Odometry is not used this long after a touchdown [s].
    """

    joint_position: float
    joint_jerk: float
    gyro: float
    angular_jerk: float
    accel: float
    base_jerk: float
    leg_odometry: float
    joint_snap: float = 1e7
    joint_acceleration_snap: float = 1e4
    tracking_error_snap: float = 1e4
    accel_bias_walk: float = 1e-3
    accel_bias_prior: float = 0.1
    touchdown_s: float = 0.020


def noise_figures(robot: RobotModel, **overrides: float | None) -> NoiseFigures:
    """The robot config's noise figures with defaults filled in and overrides applied."""
    cfg = robot.config.filter
    if cfg.joint_position_noise is not None:
        position = cfg.joint_position_noise
    elif cfg.encoder_bits is not None:
        position = max(2.0 * math.pi / 2**cfg.encoder_bits / math.sqrt(12.0), MIN_POSITION_NOISE)
    else:
        position = DEFAULT_POSITION_NOISE
    figures = NoiseFigures(
        joint_position=position,
        joint_jerk=cfg.joint_jerk_noise,
        gyro=cfg.gyro_noise,
        angular_jerk=cfg.base_jerk_noise,
        accel=cfg.accel_noise,
        base_jerk=cfg.base_jerk_noise,
        leg_odometry=cfg.leg_odometry_noise,
        touchdown_s=robot.config.windows.touchdown_s,
    )
    given = {k: float(v) for k, v in overrides.items() if v is not None}
    return replace(figures, **given)


def reconstruct_state(
    signals: SignalSet,
    robot: RobotModel,
    contact: np.ndarray,
    *,
    causal: bool = False,
    joint_position_noise: float | None = None,
    joint_jerk_noise: float | None = None,
    gyro_noise: float | None = None,
    angular_jerk_noise: float | None = None,
    accel_noise: float | None = None,
    base_jerk_noise: float | None = None,
    leg_odometry_noise: float | None = None,
    accel_bias_walk: float | None = None,
    accel_bias_prior: float | None = None,
    touchdown_s: float | None = None,
    joint_snap_noise: float | None = None,
    joint_acceleration_snap_noise: float | None = None,
    joint_model: JointModel = "constant_acceleration",
    velocity_convention: VelocityConvention = "instant",
    recycle: RobotState | None = None,
) -> RobotState:
    """Joint and base positions, velocities and accelerations at every sample.

    Args:
        signals: The aligned log.
        robot: The model; ``signals.joint_names`` must be its actuated joints.
        contact: (T, C) bool stance state per contact, config order.
        causal: Forward filters only (no smoothing), for comparison.
        joint_position_noise, joint_jerk_noise, gyro_noise, angular_jerk_noise,
        accel_noise, base_jerk_noise, leg_odometry_noise, accel_bias_walk,
        accel_bias_prior, touchdown_s, joint_snap_noise,
        joint_acceleration_snap_noise: Override the figures of `NoiseFigures`.
        joint_model: ``constant_acceleration`` (state q, q̇, q̈; white jerk) or
            ``constant_jerk`` (adds the jerk; white snap) for the joint
            position and velocity (the accelerations have their own smoother).
        velocity_convention: ``instant``: velocities at the sample instants.
            ``interval``: the mean velocity over the preceding sample period,
            ``v − a Δt/2 + j Δt²/6``, which is what a semi-implicit Euler
            simulator (MuJoCo: ``q_k = q_{k-1} + Δt v_k``) logs as its velocity.
        recycle: A state this function made from the same signals with the same
            settings and another contact state, no longer needed: its arrays
            are overwritten with the result, and where both contact states
            have the same touchdowns its joint motion, which depends on the
            contact only through them, is kept instead of smoothed again.
            Ignored if it does not match.

    Returns:
        The state, in pinocchio's conventions (`cfest.state.RobotState`).

    Raises:
        UsageError: `joint_model` or `velocity_convention` is none of its choices.
        DataError: NaN samples, a wrong contact shape, a missing IMU, or no
            segment long enough.
    """
    check_choice("joint_model", joint_model, get_args(JointModel))
    check_choice("velocity_convention", velocity_convention, get_args(VelocityConvention))
    contact = _check_inputs(signals, robot, contact)
    noise = noise_figures(
        robot,
        joint_position=joint_position_noise,
        joint_jerk=joint_jerk_noise,
        gyro=gyro_noise,
        angular_jerk=angular_jerk_noise,
        accel=accel_noise,
        base_jerk=base_jerk_noise,
        leg_odometry=leg_odometry_noise,
        accel_bias_walk=accel_bias_walk,
        accel_bias_prior=accel_bias_prior,
        touchdown_s=touchdown_s,
        joint_snap=joint_snap_noise,
        joint_acceleration_snap=joint_acceleration_snap_noise,
    )
    modes = _Modes(
        order=3 if joint_model == "constant_acceleration" else 4,
        causal=causal,
        interval=velocity_convention == "interval",
    )
    geometry = base_geometry(robot)
    t = len(signals)
    metadata = _metadata(robot, noise, joint_model, causal, velocity_convention)
    out = _recycled(recycle, metadata, t)
    if out is None:
        recycle = None
        out = {
            name: np.full((t, width), np.nan, dtype=np.float32 if name.endswith("_std") else float)
            for name, width in _widths(robot).items()
        }
    segments = signals.segments if signals.segments is not None else np.array([[0, t]])
    kept, skipped, notes, sources = [], [], set(), {}
    earlier = (recycle.base_sources or {}) if recycle is not None else {}
    for start, stop in np.asarray(segments, dtype=int):
        if stop - start < MIN_SEGMENT_SAMPLES:
            skipped.append([int(start), int(stop)])
            continue
        sl = slice(int(start), int(stop))
        same = recycle is not None and _same_touchdowns(recycle.contact, contact, sl)
        prior = earlier.get(sl.start) if same else None
        found, sources[sl.start] = _segment(
            signals, robot, geometry, contact, sl, noise, modes, out, same, prior
        )
        notes.update(found)
        kept.append([int(start), int(stop)])
    if not kept:
        raise DataError(
            f"no segment has {MIN_SEGMENT_SAMPLES} samples or more (segments: "
            f"{', '.join(f'{a}-{b}' for a, b in skipped)}); the filters need at least that many"
        )
    metadata = {**metadata, "base": sorted(notes), "skipped_segments": skipped}
    return RobotState(
        stamp_ns=signals.stamp_ns,
        q=out["q"],
        v=out["v"],
        a=out["a"],
        contact=contact,
        base_linear_acceleration_world=out["acc_world"],
        base_linear_velocity_world=out["vel_world"],
        v_std=out["v_std"],
        a_std=out["a_std"],
        segments=np.array(kept, dtype=int),
        metadata=metadata,
        base_sources=sources,
    )


def same_filters(
    state: RobotState,
    robot: RobotModel,
    contact: np.ndarray,
    signals: SignalSet | None = None,
) -> bool:
    """Whether `contact` sets up the filters of `state` as the contact it was made with did.

    That is: in each segment the same touchdowns (where the joint smoothers
    restart) and, for a free-flying base, the same still phases of the
    attitude filter. Those are compared from all feet being down at the same
    samples or, given the `signals` the state was made from, computed again
    (a state with instant velocities and its `RobotState.base_sources`). A
    state made with `contact` could then differ only in its leg odometry, at
    the samples where a foot's stance begins or ends elsewhere.
    """
    contact = np.asarray(contact, dtype=bool)
    if contact.shape != state.contact.shape:
        return False
    segments = state.segments if state.segments is not None else np.array([[0, len(state)]])
    segments = [(int(a), int(b)) for a, b in np.asarray(segments, dtype=int)]
    if not all(_same_touchdowns(state.contact, contact, slice(a, b)) for a, b in segments):
        return False
    if not robot.is_free_flyer or np.array_equal(contact.all(axis=1), state.contact.all(axis=1)):
        return True
    sources = state.base_sources or {}
    if signals is None or state.metadata.get("velocity_convention") != "instant":
        return False  # the still phases' joint velocities are not the state's
    for a, b in segments:
        prior = sources.get(a)
        if prior is None or prior.still is None:
            return False
        velocity = state.v[a:b][:, columns(robot.joint_idx_v)]  # as `_segment` read them
        still = _still(contact[a:b], velocity, signals.imu_linear_acceleration[a:b])
        if not np.array_equal(still, prior.still):
            return False
    return True


def _same_touchdowns(first: np.ndarray, second: np.ndarray, sl: slice) -> bool:
    """Whether two contact states restart a segment's joint smoothers at the same samples."""
    return touchdown_cuts(first[sl]) == touchdown_cuts(second[sl])


def _metadata(robot, noise, joint_model, causal, velocity_convention) -> dict:
    """What the reconstruction does, for ``RobotState.metadata`` (and to match a recycled state)."""
    return {
        "model": robot.config.name,
        "joint_model": joint_model.replace("_", " ")
        + ", Kalman filter"
        + ("" if causal else " + RTS smoother"),
        "velocity_convention": velocity_convention,
        "joint_smoother_pieces": "none (causal)" if causal else "split at each touchdown",
        "joint_acceleration_model": "constant jerk, Kalman filter"
        + ("" if causal else " + RTS smoother"),
        "causal": causal,
        "noise": asdict(noise),
        "base_position": "integrated base velocity from 0; height anchored so the stance "
        "contacts' ground points are at z = 0 on average",
        "min_segment_samples": MIN_SEGMENT_SAMPLES,
    }


def _recycled(state: RobotState | None, metadata: dict, t: int) -> dict[str, np.ndarray] | None:
    """The arrays of `state` to write the new state into, if it was made the same way."""
    if state is None or len(state) != t or state.v_std is None or state.a_std is None:
        return None
    made = {k: v for k, v in state.metadata.items() if k not in ("base", "skipped_segments")}
    if made != metadata:
        return None
    return {
        "q": state.q,
        "v": state.v,
        "a": state.a,
        "v_std": state.v_std,
        "a_std": state.a_std,
        "acc_world": state.base_linear_acceleration_world,
        "vel_world": state.base_linear_velocity_world,
    }


def _widths(robot: RobotModel) -> dict[str, int]:
    nv = robot.nv
    return {
        "q": robot.nq,
        "v": nv,
        "a": nv,
        "v_std": nv,
        "a_std": nv,
        "acc_world": 3,
        "vel_world": 3,
    }


def _check_inputs(signals: SignalSet, robot: RobotModel, contact: np.ndarray) -> np.ndarray:
    if tuple(signals.joint_names) != tuple(robot.joint_names):
        raise DataError(
            f"signals carry joints {list(signals.joint_names)}, the model's actuated joints "
            f"are {list(robot.joint_names)}"
        )
    contact = np.asarray(contact)
    n_contacts = len(robot.contact_frames)
    if contact.shape != (len(signals), n_contacts):
        raise DataError(
            f"contact has shape {contact.shape}, expected ({len(signals)}, {n_contacts}) "
            f"(samples, contacts {', '.join(robot.config.contact_names)})"
        )
    names = ["joint_position", "imu_angular_velocity", "imu_linear_acceleration", "imu_orientation"]
    for name in names:
        value = getattr(signals, name)
        if value is not None and not np.all(np.isfinite(value)):
            bad = np.flatnonzero(~np.all(np.isfinite(value.reshape(len(value), -1)), axis=1))
            raise DataError(
                f"signal '{name}' has {len(bad)} non-finite samples (first at sample {bad[0]}); "
                "the aligner should have dropped them"
            )
    missing = [n for n in names[1:3] if getattr(signals, n) is None]
    if (robot.is_free_flyer and missing) or signals.imu_linear_acceleration is None:
        raise DataError(
            f"the base motion needs the IMU, but the signals have no {' and no '.join(missing)} "
            f"(config topics.imu = {robot.config.topics.imu!r})"
        )
    return contact.astype(bool)


@dataclass(frozen=True, slots=True)
class _Modes:
    order: int
    causal: bool
    interval: bool


@dataclass(frozen=True, slots=True)
class BaseSources:
    """What a segment's base motion was made from (`RobotState.base_sources`)."""

    usable: np.ndarray  # (T, C) contacts the leg odometry used
    still: np.ndarray | None  # (T,) still phases of the attitude filter; None: fixed attitude
    odometry: Odometry
    attitude: AngularMotion
    acceleration_world: np.ndarray  # (T, 3) base origin, from the accelerometer


def _segment(
    signals, robot, geometry: BaseGeometry, contact, sl, noise, modes, out, keep_joints: bool,
    prior: BaseSources | None = None,
) -> tuple[set[str], BaseSources]:  # fmt: skip
    """Reconstruct one segment into the `out` arrays; returns notes on the base, and
    what its base motion was made from (for a later `prior`).

    With `keep_joints` the joint parts already in `out` are this segment's, and
    `prior` is what an earlier reconstruction with them made. If its attitude
    filter saw the same still phases, its attitude and base acceleration are
    this one's, and its leg odometry is kept at the samples whose usable
    contacts are unchanged.
    """
    dt = float(np.median(np.diff(signals.stamp_ns[sl]))) * 1e-9
    causal = modes.causal
    if keep_joints and not modes.interval:
        position, velocity = _joint_views(robot, sl, out)
    else:
        position, velocity = _smooth_joints(signals, robot, contact, sl, noise, modes, out, dt)
    accel_imu = signals.imu_linear_acceleration[sl]
    still = _still(contact[sl], velocity, accel_imu) if geometry.free_flyer else None
    same_attitude = prior is not None and (still is None or np.array_equal(still, prior.still))
    if same_attitude:  # the same inputs as before: the same attitude and acceleration
        ang, acc_world = prior.attitude, prior.acceleration_world
    else:
        ang, acc_world = _attitude(signals, geometry, sl, still, dt, noise, causal)
    rot = ang.rotation_world_base
    usable = contact[sl] & ~_after_touchdown(contact[sl], round(noise.touchdown_s / dt))
    reuse = (prior.usable, prior.odometry) if same_attitude else None
    odo = leg_odometry(
        robot, geometry, position, velocity, rot, ang.velocity_base, usable, reuse=reuse
    )
    lin = fuse_linear(
        odo,
        acc_world @ np.linalg.pinv(geometry.axes_world).T,
        dt,
        accel_noise=noise.accel,
        jerk_noise=noise.base_jerk,
        odometry_noise=noise.leg_odometry,
        bias_walk=noise.accel_bias_walk,
        bias_std=noise.accel_bias_prior,
        causal=causal,
    )
    base_p = base_position(lin.velocity, dt, odo, geometry.axes_world)
    made = BaseSources(usable, still, odo, ang, acc_world)
    if modes.interval:  # velocities as means over the preceding period: v − a Δt/2 + j Δt²/6
        lin = replace(lin, velocity=lin.velocity - lin.acceleration * dt / 2 + lin.jerk * dt**2 / 6)
        ang = replace(ang, velocity_base=ang.velocity_base - ang.acceleration_base * dt / 2)
    _assemble(robot, geometry, ang, lin, base_p, sl, out)
    return set(ang.notes), made


def _attitude(signals, geometry, sl, still, dt, noise, causal) -> tuple[AngularMotion, np.ndarray]:
    """A segment's attitude (`angular_motion`, fixed for a prismatic base) and the world
    acceleration of the base origin from the accelerometer."""
    accel_imu = signals.imu_linear_acceleration[sl]
    if geometry.free_flyer:
        ang = angular_motion(
            geometry,
            signals.imu_angular_velocity[sl],
            accel_imu,
            None if signals.imu_orientation is None else signals.imu_orientation[sl],
            still,
            dt,
            gyro_noise=noise.gyro,
            jerk_noise=noise.angular_jerk,
            causal=causal,
        )
    else:
        ang = fixed_attitude(geometry, len(accel_imu))
    acc_world = imu_to_base_acceleration(
        geometry, ang.rotation_world_base, accel_imu, ang.velocity_base, ang.acceleration_base
    )
    return ang, acc_world


def _smooth_joints(signals, robot, contact, sl, noise, modes, out, dt):
    """Smooth a segment's joints into `out`; returns (T, J) position and velocity."""
    joints = joint_motion(
        signals.joint_position[sl],
        dt,
        () if modes.causal else touchdown_cuts(contact[sl]),
        position_noise=noise.joint_position,
        velocity_density=noise.joint_jerk if modes.order == 3 else noise.joint_snap,
        acceleration_snap=noise.joint_acceleration_snap,
        order=modes.order,
        causal=modes.causal,
        extras=modes.interval,
    )
    return _put_joints(robot, joints, sl, out, modes.interval)


def _joint_views(robot, sl, out):
    """(T, J) joint position and velocity of a segment, as views of `out`."""
    return (
        out["q"][sl][:, columns(robot.joint_idx_q)],
        out["v"][sl][:, columns(robot.joint_idx_v)],
    )


def _put_joints(robot, joints: JointMotion, sl, out, interval: bool):
    """Write a segment's joint parts of q, v, a and their stds; returns (T, J) position and velocity.

    The returned arrays are views of `out` (the instant velocity, also with
    `interval`, where ``v`` gets the interval velocity).
    """
    vel = joints.interval_velocity if interval else joints.velocity
    q, v = out["q"][sl], out["v"][sl]
    q[:, columns(robot.joint_idx_q)] = joints.position
    v[:, columns(robot.joint_idx_v)] = vel
    out["a"][sl][:, columns(robot.joint_idx_v)] = joints.acceleration
    out["v_std"][sl][:, columns(robot.joint_idx_v)] = joints.velocity_std[:, None]
    out["a_std"][sl][:, columns(robot.joint_idx_v)] = joints.acceleration_std[:, None]
    if interval:
        return q[:, columns(robot.joint_idx_q)], joints.velocity
    return _joint_views(robot, sl, out)


def _still(contact: np.ndarray, joint_velocity: np.ndarray, accel_imu: np.ndarray) -> np.ndarray:
    """(T,) samples where all feet are down, joints still and the IMU feels only gravity."""
    g = 9.81
    return (
        np.all(contact, axis=1)
        & np.all(np.abs(joint_velocity) < 0.05, axis=1)
        & (np.abs(np.linalg.norm(accel_imu, axis=1) - g) < 0.3)
    )


def _after_touchdown(contact: np.ndarray, window: int) -> np.ndarray:
    """(T, C) bool: within `window` samples from a touchdown (a rise of `contact`)."""
    rises = np.zeros_like(contact)
    rises[1:] = contact[1:] & ~contact[:-1]
    counts = np.cumsum(rises, axis=0, dtype=np.int32)
    lagged = np.zeros_like(counts)
    lagged[window:] = counts[:-window] if window > 0 else counts
    return (counts - lagged) > 0 if window > 0 else np.zeros_like(contact)


def _assemble(robot, geometry, ang, lin, base_p, sl, out) -> None:
    """Write one segment's base parts of q, v, a (pinocchio conventions) and their stds."""
    n = robot.n_base
    q, v, a = out["q"][sl], out["v"][sl], out["a"][sl]
    v_std, a_std = out["v_std"][sl], out["a_std"][sl]
    if geometry.free_flyer:  # [linear, angular], both in the base frame
        rot = ang.rotation_world_base
        q[:, :3] = base_p
        q[:, 3:7] = matrix_quaternion(rot)
        v[:, :3] = np.einsum("tji,tj->ti", rot, lin.velocity)  # R^T v_world
        # pinocchio's spatial acceleration: R^T x_ddot - omega x v_lin (base frame).
        a[:, :3] = np.einsum("tji,tj->ti", rot, lin.acceleration)
        a[:, :3] -= np.cross(ang.velocity_base, v[:, :3])
        v[:, 3:6], a[:, 3:6] = ang.velocity_base, ang.acceleration_base
        v_std[:, :3], v_std[:, 3:6] = lin.velocity_std, ang.velocity_std
        a_std[:, :3], a_std[:, 3:6] = lin.acceleration_std, ang.acceleration_std
    else:
        q[:, : robot.nq_base] = base_p
        v[:, :n], a[:, :n] = lin.velocity, lin.acceleration
        v_std[:, :n], a_std[:, :n] = lin.velocity_std[:, :n], lin.acceleration_std[:, :n]
    out["vel_world"][sl] = lin.velocity @ geometry.axes_world.T
    out["acc_world"][sl] = lin.acceleration @ geometry.axes_world.T
