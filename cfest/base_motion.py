"""Base motion from the IMU and the legs: orientation, angular and linear motion.

Two kinds of base are supported:

* a free-flyer: orientation from the IMU's quaternion when logged, else from the
  gyro with accelerometer tilt correction (Mahony's complementary filter; yaw is
  then unobservable and drifts with the gyro bias). Angular velocity and
  acceleration come from the bias-corrected gyro, smoothed (KF + RTS).
* a base made of prismatic URDF joints only (the planar biped: x and z at fixed
  attitude). Its orientation is fixed, it has no angular motion, and its
  coordinates move the base origin along constant world axes ``A`` (3, n):
  ``ẋ = A ṗ``. A base joint that rotates is refused.

`imu_to_base_acceleration` turns the accelerometer's specific force into the
base origin's world acceleration; `cfest.leg_odometry` fuses it with the legs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cfest.errors import ModelMismatch
from cfest.filtering import kinematic_model, smooth_shared
from cfest.model import WORLD_ALIGNED, RobotModel
from cfest.rotations import quaternion_matrix, rotation_onto_z

MAHONY_GAIN = 1.0  # tilt correction gain [rad/s per unit gravity-direction error]
STATIONARY_MIN_S = 0.25  # shortest stationary stretch used for the gyro bias [s]
STATIONARY_JOINT_SPEED = 0.05  # joint speeds below this are "still" [rad/s]
STATIONARY_ACCEL = 0.3  # |specific force| within this of g is "still" [m/s^2]
GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True, slots=True)
class BaseGeometry:
    """What is constant about a model's base.

    Attributes:
        free_flyer: The base is a free-flyer (else prismatic joints only).
        axes_world: (3, n) world direction of each prismatic base coordinate
            (free-flyer: the identity, the channels are world axes).
        rotation_world_base: (3, 3) fixed base orientation (prismatic base).
        rotation_base_imu: (3, 3) IMU orientation in the base frame.
        imu_in_base: (3,) IMU origin in the base frame [m].
    """

    free_flyer: bool
    axes_world: np.ndarray
    rotation_world_base: np.ndarray
    rotation_base_imu: np.ndarray
    imu_in_base: np.ndarray


def base_geometry(robot: RobotModel) -> BaseGeometry:
    """The base's constant geometry; refuses bases this module cannot handle.

    Raises:
        ModelMismatch: A base joint rotates, or the IMU is not rigid with the base.
    """
    model = robot.model
    if not robot.is_free_flyer:
        _check_prismatic(robot)
    imu_joint = model.frames[robot.imu_frame].parentJoint
    if imu_joint != model.frames[robot.base_frame].parentJoint:
        raise ModelMismatch(
            f"the IMU frame '{model.frames[robot.imu_frame].name}' is not on the base link "
            f"'{model.frames[robot.base_frame].name}'; the IMU must be rigid with the base"
        )
    data = model.createData()
    q0 = pin.neutral(model)
    pin.computeJointJacobians(model, data, q0)
    pin.updateFramePlacements(model, data)
    world_base = data.oMf[robot.base_frame]
    base_imu = world_base.actInv(data.oMf[robot.imu_frame] * robot.imu_placement)
    if robot.is_free_flyer:
        axes = np.eye(3)
    else:
        jac = pin.getFrameJacobian(model, data, robot.base_frame, WORLD_ALIGNED)
        axes = jac[:3, : robot.n_base].copy()
    return BaseGeometry(
        free_flyer=robot.is_free_flyer,
        axes_world=axes,
        rotation_world_base=world_base.rotation.copy(),
        rotation_base_imu=base_imu.rotation.copy(),
        imu_in_base=base_imu.translation.copy(),
    )


def _check_prismatic(robot: RobotModel) -> None:
    model = robot.model
    for joint_id in range(1, model.njoints):
        joint = model.joints[joint_id]
        if joint.idx_v < robot.n_base and not joint.shortname().startswith("JointModelP"):
            raise ModelMismatch(
                f"base joint '{model.names[joint_id]}' is {joint.shortname()}; a non-free-flyer "
                "base must be prismatic joints only (fixed attitude); use base.kind = "
                "'free_flyer' for a base that rotates"
            )


@dataclass(frozen=True, slots=True)
class AngularMotion:
    """Base orientation and angular motion, base frame.

    Attributes:
        rotation_world_base: (T, 3, 3) base orientation.
        velocity_base: (T, 3) angular velocity, base frame [rad/s].
        acceleration_base: (T, 3) angular acceleration, base frame [rad/s^2].
        velocity_std: (T, 3) std of `velocity_base`, or None.
        acceleration_std: (T, 3) std of `acceleration_base`, or None.
        gyro_bias_imu: (3,) gyro bias removed, IMU frame [rad/s].
        notes: What was done (orientation source, bias source).
    """

    rotation_world_base: np.ndarray
    velocity_base: np.ndarray
    acceleration_base: np.ndarray
    velocity_std: np.ndarray | None
    acceleration_std: np.ndarray | None
    gyro_bias_imu: np.ndarray
    notes: tuple[str, ...]


def fixed_attitude(geometry: BaseGeometry, t: int) -> AngularMotion:
    """A prismatic base: constant orientation, no angular motion."""
    zeros = np.zeros((t, 3))
    rotation = np.broadcast_to(geometry.rotation_world_base, (t, 3, 3))
    return AngularMotion(rotation, zeros, zeros, None, None, np.zeros(3), ("fixed attitude",))


def angular_motion(
    geometry: BaseGeometry,
    gyro_imu: np.ndarray,
    specific_force_imu: np.ndarray,
    orientation_imu: np.ndarray | None,
    still: np.ndarray,
    dt: float,
    *,
    gyro_noise: float,
    jerk_noise: float,
    causal: bool,
) -> AngularMotion:
    """Free-flyer orientation, angular velocity and acceleration.

    Args:
        geometry: From `base_geometry`.
        gyro_imu: (T, 3) gyro, IMU frame [rad/s].
        specific_force_imu: (T, 3) accelerometer, IMU frame [m/s^2].
        orientation_imu: (T, 4) IMU orientation xyzw, or None.
        still: (T,) bool, samples where the robot is believed stationary.
        dt: Sample period [s].
        gyro_noise: Gyro noise std [rad/s].
        jerk_noise: Angular jerk noise density [rad/s^3/sqrt(Hz)].
        causal: Forward filter only.
    """
    notes = []
    bias = _gyro_bias(gyro_imu, still, dt)
    notes.append("gyro bias from stationary samples" if np.any(bias) else "gyro bias not estimated")
    omega_base = (gyro_imu - bias) @ geometry.rotation_base_imu.T
    kf = kinematic_model(3, dt, jerk_noise, gyro_noise)
    kf.P = np.diag([1.0, 10.0**2, 1000.0**2])  # loose prior on the state before sample 0
    x0 = np.zeros((3, 3))
    x0[:, 0] = omega_base[0]
    res = smooth_shared(kf, x0, omega_base, causal=causal)
    omega = res.mean[:, :, 0]
    if orientation_imu is not None:
        world_imu = quaternion_matrix(orientation_imu)
        rotation = world_imu @ geometry.rotation_base_imu.T
        notes.append("orientation from the IMU quaternion")
    else:
        force_base = specific_force_imu @ geometry.rotation_base_imu.T
        rotation = mahony(omega, force_base, dt)
        notes.append("orientation from gyro + accelerometer tilt (Mahony); yaw drifts")
    return AngularMotion(
        rotation_world_base=rotation,
        velocity_base=omega,
        acceleration_base=res.mean[:, :, 1],
        velocity_std=np.repeat(res.std[:, :1], 3, axis=1),
        acceleration_std=np.repeat(res.std[:, 1:2], 3, axis=1),
        gyro_bias_imu=bias,
        notes=tuple(notes),
    )


def _gyro_bias(gyro_imu: np.ndarray, still: np.ndarray, dt: float) -> np.ndarray:
    """Mean gyro over stationary stretches of at least `STATIONARY_MIN_S`, else 0."""
    keep = np.zeros(len(still), dtype=bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], still.astype(int), [0]])))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        if (stop - start) * dt >= STATIONARY_MIN_S:
            keep[start:stop] = True
    return gyro_imu[keep].mean(axis=0) if np.any(keep) else np.zeros(3)


def mahony(omega_base: np.ndarray, specific_force_base: np.ndarray, dt: float) -> np.ndarray:
    """Orientation from gyro and accelerometer, Mahony's complementary filter.

    ``Ṙ = R [ω + k e]×`` with ``e = f̂ × (Rᵀ e_z)``: the measured up direction
    (specific force, normalized) is pulled onto the predicted one. The initial
    tilt comes from the first sample, the initial yaw is 0; yaw drifts.

    Args:
        omega_base: (T, 3) bias-free angular velocity, base frame [rad/s].
        specific_force_base: (T, 3) specific force, base frame [m/s^2].
        dt: Sample period [s].

    Returns:
        (T, 3, 3) rotations world from base.
    """
    up = specific_force_base / np.linalg.norm(specific_force_base, axis=1, keepdims=True)
    rotation = np.empty((len(omega_base), 3, 3))
    R = _tilt(up[0])
    for k in range(len(omega_base)):
        error = np.cross(up[k], R[2])  # R[2] is R^T e_z, the predicted up direction
        R = R @ pin.exp3((omega_base[k] + MAHONY_GAIN * error) * dt)
        rotation[k] = R
    return rotation


def _tilt(up_base: np.ndarray) -> np.ndarray:
    """The zero-yaw rotation that maps `up_base` onto world +z."""
    return rotation_onto_z(up_base)


def imu_to_base_acceleration(
    geometry: BaseGeometry,
    rotation_world_base: np.ndarray,
    specific_force_imu: np.ndarray,
    omega_base: np.ndarray,
    omega_dot_base: np.ndarray,
) -> np.ndarray:
    """World acceleration of the base origin from the accelerometer.

    The accelerometer measures specific force ``f = R_wiᵀ (ẍ_imu − g)``, so
    ``ẍ_imu = R_wi f + g``. The IMU sits at ``r`` from the base origin (base
    frame); rigid-body kinematics in the base frame give
    ``ẍ_base = ẍ_imu − R (ω̇ × r + ω × (ω × r))``.

    Returns:
        (T, 3) base origin acceleration, world [m/s^2].
    """
    force_base = specific_force_imu @ geometry.rotation_base_imu.T  # (T, 3)
    relative = force_base
    if geometry.free_flyer:  # a prismatic base does not rotate: no lever-arm terms
        r = geometry.imu_in_base
        relative -= np.cross(omega_dot_base, r) + np.cross(omega_base, np.cross(omega_base, r))
    if rotation_world_base.strides[0] == 0:  # one rotation for all samples (`fixed_attitude`)
        return relative @ rotation_world_base[0].T + GRAVITY_WORLD
    # ẍ_base = R (f_base − lever) + g, in one pass over the (T, 3, 3) rotations.
    return np.einsum("tij,tj->ti", rotation_world_base, relative) + GRAVITY_WORLD
