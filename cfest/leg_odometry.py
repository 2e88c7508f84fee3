"""Base linear motion: leg odometry fused with the accelerometer, and the base position.

Leg odometry: a stance foot's ground point does not move, ``J_c v = 0`` with
``J_c`` its world-aligned Jacobian (`cfest.model.contact_point_kinematics`,
which handles the rolling ball). Split ``v`` into the unknown base linear part
and the rest, ``v₀`` (joint velocities, and for a free-flyer the angular
velocity): the base linear part enters as ``A ṗ`` with ``A`` the base's world
axes (`cfest.base_motion.BaseGeometry`), so ``ṗ = −A⁺ J_c v₀``. For a
free-flyer ``A = I`` and the channels are the world axes of the base origin's
velocity (``J_c[:, :3] = R`` maps the base-frame linear velocity to the world).

Fusion (in the spirit of Bloesch et al. 2013), per channel: state
``[v, a, b]``: velocity and acceleration (a random-walk acceleration driven by
white jerk) and the accelerometer bias (a slow random walk).
Measurement rows: ``v`` (odometry, mean over the usable stance feet, noise
``σ²/m``) and ``a + b`` (accelerometer). In flight the accelerometer alone
carries ``v``.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from cfest.base_motion import BaseGeometry
from cfest.contact_kinematics import contact_kinematics
from cfest.filtering import process_noise, smooth_switching
from cfest.model import RobotModel
from cfest.parallel import default_workers
from cfest.rotations import matrix_quaternion
from cfest.world_kinematics import frame_twists

ODOMETRY_CHUNK = 8192  # samples per batch of kinematics: bounds memory (6 * nv floats a sample)


@dataclass(frozen=True, slots=True)
class Odometry:
    """Leg-odometry base velocity.

    Attributes:
        velocity: (T, n) base coordinate rates (free-flyer: world velocity of the
            base origin), mean over the usable stance contacts; 0 where none.
        count: (T,) usable stance contacts at each sample.
        contact_height: (T,) mean world height of those contacts' ground points
            with the base coordinates (position) at zero [m]; 0 where none.
    """

    velocity: np.ndarray
    count: np.ndarray
    contact_height: np.ndarray


def leg_odometry(
    robot: RobotModel,
    geometry: BaseGeometry,
    joint_position: np.ndarray,
    joint_velocity: np.ndarray,
    rotation_world_base: np.ndarray,
    omega_base: np.ndarray,
    usable: np.ndarray,
    *,
    reuse: tuple[np.ndarray, Odometry] | None = None,
) -> Odometry:
    """Base velocity from the stance legs: batched kinematics (`cfest.world_kinematics`).

    Args:
        robot: The model.
        geometry: From `cfest.base_motion.base_geometry`.
        joint_position: (T, J) joint positions. joint_velocity: (T, J) their rates.
        rotation_world_base: (T, 3, 3) base orientation.
        omega_base: (T, 3) base angular velocity, base frame [rad/s].
        usable: (T, C) bool, contacts whose stance constraint holds.
        reuse: (usable, odometry) of an earlier call with the same joint motion
            and base rotation: its samples are kept where the usable contacts
            are the same, and only the others computed (each sample's result
            depends on that sample alone, so this equals computing them all).
    """
    t, n = len(joint_position), geometry.axes_world.shape[1]
    pinv_axes = np.linalg.pinv(geometry.axes_world)  # (n, 3)
    count = usable.sum(axis=1)
    tree = robot.tree
    if reuse is not None and reuse[0].shape == usable.shape:
        changed = np.flatnonzero(np.any(reuse[0] != usable, axis=1))
        velocity, height = reuse[1].velocity.copy(), reuse[1].contact_height.copy()
        velocity[changed], height[changed] = 0.0, 0.0
        rows = changed[count[changed] > 0]
    else:
        velocity, height = np.zeros((t, n)), np.zeros(t)
        rows = np.flatnonzero(count)

    def chunk(idx: np.ndarray) -> None:  # rows `idx` of the stance samples
        base_q = np.zeros((len(idx), robot.nq_base))
        base_v = np.zeros((len(idx), robot.n_base))
        if geometry.free_flyer:
            base_q[:, 3:7] = matrix_quaternion(rotation_world_base[idx])
            base_v[:, 3:6] = omega_base[idx]
        q = robot.configuration(base_q, joint_position[idx])
        v0 = robot.velocity(base_v, joint_velocity[idx])
        points, feet = _ground_points(robot, tree, q, v0)  # (b, C, 3) each
        stance = usable[idx]
        # the points rest; einsum, not a BLAS product, so a sample's sums do not depend
        # on the batch it is in
        velocity[idx] = -np.einsum("bi,ni->bn", np.einsum("bc,bci->bi", stance, feet), pinv_axes)
        height[idx] = np.einsum("bc,bc->b", stance, points[:, :, 2])

    chunks = [rows[s : s + ODOMETRY_CHUNK] for s in range(0, len(rows), ODOMETRY_CHUNK)]
    threads = default_workers(t) if tree is not None else 1  # the tree walk releases the GIL
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(chunk, chunks))
    nonzero = np.maximum(count[rows], 1)
    velocity[rows] /= nonzero[:, None]
    height[rows] /= nonzero
    return Odometry(velocity, count, height)


def _ground_points(robot, tree, q, v) -> tuple[np.ndarray, np.ndarray]:
    """(b, C, 3) world position and no-slip velocity of each contact's ground point."""
    if tree is None:  # a joint the compiled tree walk does not cover
        kin = contact_kinematics(robot, q, v, rates=False)
        every = np.arange(len(q))
        feet = [kin.point_velocity(c, every, v) for c in range(len(robot.contact_frames))]
        return kin.point_world, np.stack(feet, axis=1)
    frames = [robot.model.frames[f] for f in robot.contact_frames]
    joint = np.array([f.parentJoint for f in frames])
    offset = np.array([f.placement.translation for f in frames])
    points, twist = frame_twists(tree, q, v, joint, offset)
    points[..., 2] -= robot.contact_radius  # the ball's ground point, below its centre
    return points, twist[..., :3] + np.cross(twist[..., 3:], points)


@dataclass(frozen=True, slots=True)
class LinearMotion:
    """Base linear velocity and acceleration per channel.

    Attributes:
        velocity: (T, n) [m/s]. acceleration: (T, n) [m/s^2].
        jerk: (T, n) [m/s^3]; 0, the model has no jerk state.
        velocity_std: (T, n). acceleration_std: (T, n).
        accel_bias: (T, n) accelerometer bias estimate [m/s^2].
    """

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    velocity_std: np.ndarray
    acceleration_std: np.ndarray
    accel_bias: np.ndarray


def fuse_linear(
    odometry: Odometry,
    acceleration: np.ndarray,
    dt: float,
    *,
    accel_noise: float,
    jerk_noise: float,
    odometry_noise: float,
    bias_walk: float,
    bias_std: float,
    causal: bool,
) -> LinearMotion:
    """Kalman filter + RTS smoother over odometry velocity and measured acceleration.

    Args:
        odometry: From `leg_odometry`.
        acceleration: (T, n) measured base acceleration per channel (accelerometer,
            gravity removed, lever arm removed) [m/s^2].
        dt: Sample period [s].
        accel_noise: Accelerometer noise std [m/s^2].
        jerk_noise: White jerk density [m/s^3/sqrt(Hz)].
        odometry_noise: Odometry velocity noise std, one foot [m/s].
        bias_walk: Accelerometer bias random walk density [m/s^2/sqrt(s)]; 0 with
            `bias_std` 0 disables the bias state.
        bias_std: Prior std of the accelerometer bias [m/s^2].
        causal: Forward filter only.
    """
    F = np.eye(3)
    F[0, 1] = dt
    Q = np.zeros((3, 3))
    Q[:2, :2] = process_noise(2, dt, jerk_noise**2)
    Q[2, 2] = bias_walk**2 * dt
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    count = odometry.count
    r = np.stack([odometry_noise**2 / np.maximum(count, 1), np.full(len(count), accel_noise**2)], 1)
    available = np.stack([count > 0, np.ones(len(count), dtype=bool)], axis=1)
    z = np.stack([odometry.velocity, acceleration], axis=2)  # (T, n, 2)
    x0 = np.zeros((z.shape[1], 3))
    x0[:, 0] = odometry.velocity[np.argmax(count > 0)] if np.any(count) else 0.0
    x0[:, 1] = acceleration[0]
    P0 = np.diag([0.5**2, 10.0**2, max(bias_std, 1e-12) ** 2])
    res = smooth_switching(F, Q, H, r, z, available, x0, P0, causal=causal)
    return LinearMotion(
        velocity=res.mean[:, :, 0],
        acceleration=res.mean[:, :, 1],
        jerk=np.broadcast_to(0.0, res.mean.shape[:2]),
        velocity_std=np.broadcast_to(res.std[:, :1], res.mean.shape[:2]),
        acceleration_std=np.broadcast_to(res.std[:, 1:2], res.mean.shape[:2]),
        accel_bias=res.mean[:, :, 2],
    )


def base_position(
    velocity: np.ndarray, dt: float, odometry: Odometry, axes_world: np.ndarray
) -> np.ndarray:
    """Base coordinates by integrating the velocity, height anchored to the stance feet.

    ``p(t) = ∫ ṗ dt + c``, starting from 0. Horizontal position is unobservable
    and starts at 0; the constant ``c`` is the minimum-norm offset that puts the
    stance contacts' ground points at world height 0 on average. The force
    estimate does not use the base position (Zhang et al., appendix); this is
    for drawing the robot.

    Args:
        velocity: (T, n) base coordinate rates (free-flyer: world velocity).
        dt: Sample period [s].
        odometry: Gives the stance contacts' heights at zero base position.
        axes_world: (3, n) world axes of the coordinates.

    Returns:
        (T, n) base coordinates (free-flyer: world position) [m].
    """
    p = np.zeros_like(velocity, dtype=float)  # the trapezoid rule's running integral
    np.cumsum(dt * (velocity[1:] + velocity[:-1]) / 2.0, axis=0, out=p[1:])
    stance = odometry.count > 0
    up = axes_world[2]  # (n,) height change per unit coordinate
    if not np.any(stance) or up @ up < 1e-12:
        return p
    height = odometry.contact_height[stance] + p[stance] @ up
    return p - float(np.mean(height)) * up / (up @ up)
