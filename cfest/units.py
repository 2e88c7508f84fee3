"""Whether a log's numbers are in the units cfest reads: `unit_notes`.

A driver may publish accelerations in g, angular rates in deg/s or joint
positions in degrees. Such a log reads without an error and gives forces off
by a factor. Each check takes a robust statistic of one aligned signal and,
when it is far outside what the units allow, says what it found and what was
expected. These are notes, not errors: a log can be odd and right.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cfest.errors import CfestError
from cfest.model import RobotModel
from cfest.signals import SignalSet

GRAVITY = 9.80665  # [m/s^2]
# Median |specific force| of a robot that spends its time on the ground: about
# g while it stands or walks. In g it is about 1, with gravity removed about 0.
ACCEL_MEDIAN_RANGE = (0.5 * GRAVITY, 2.0 * GRAVITY)  # [m/s^2]
GYRO_LIMIT = 35.0  # [rad/s]: 2000 deg/s, the widest range of common MEMS gyroscopes
LIMIT_SLACK = 0.2  # [rad or m] beyond a URDF joint limit before a position counts as outside
OUTSIDE_FRACTION = 0.01  # of the samples outside a joint's limits before it is noted
MOUNTING_ANGLE = 45.0  # [deg] between the mean specific force and the base's up
INERTIA_SLACK = 0.01  # of the largest principal moment: a CAD export's rounding is not noted
_STRIDE = 10  # every 10th sample is enough for a median or a percentile


def unit_notes(signals: SignalSet, robot: RobotModel) -> list[str]:
    """One line per signal whose values suggest other units than cfest reads, and per
    URDF body whose inertia no rigid body has."""
    return [
        *_imu_notes(signals, robot.config.topics.imu or "the IMU"),
        *_mounting_notes(signals, robot),
        *_joint_notes(signals, robot),
        *inertia_notes(robot),
    ]


def _mounting_notes(signals: SignalSet, robot: RobotModel) -> list[str]:
    """The IMU's mean specific force, in the base frame, far from the base's up: on a
    robot that is mostly upright it points up, unless the mounting is configured wrong."""
    from cfest.base_motion import base_geometry  # the IMU's pose in the base

    acc = signals.imu_linear_acceleration
    if acc is None or not len(acc):
        return []
    try:
        geometry = base_geometry(robot)
    except CfestError:
        return []  # the estimate says what is wrong with the IMU's frame
    mean = np.mean(acc[::_STRIDE], axis=0) @ geometry.rotation_base_imu.T
    size = float(np.linalg.norm(mean))
    if size < ACCEL_MEDIAN_RANGE[0]:
        return []  # in g, or without gravity: `_imu_notes` says so
    up = np.array([0.0, 0.0, 1.0])
    if not geometry.free_flyer:  # a planar base does not turn: its up is the world's
        up = geometry.rotation_world_base.T @ up
    angle = float(np.degrees(np.arccos(np.clip(mean @ up / size, -1.0, 1.0))))
    if angle <= MOUNTING_ANGLE:
        return []
    shown = ", ".join(f"{v:.2f}" for v in mean / size)
    return [
        f"topic '{robot.config.topics.imu}': its mean specific force points {angle:.0f} deg "
        f"from the base's up (base-frame direction {shown}); on a robot that is mostly "
        "upright it points up: is the IMU's mounting right ([imu] frame, xyz and rpy in "
        "robot.toml)?"
    ]


def inertia_notes(robot: RobotModel) -> list[str]:
    """One line per body of the URDF whose rotational inertia no rigid body has: a
    principal moment below 0, or one above the sum of the other two (a CAD export's
    slip, or a frame mix-up). The base rows of the dynamics use every body's."""
    model, notes = robot.model, []
    for j in range(1, model.njoints):
        moments = np.linalg.eigvalsh(model.inertias[j].inertia)  # ascending
        slack = 1e-9 + INERTIA_SLACK * float(np.max(np.abs(moments)))
        if moments[0] >= -slack and moments[0] + moments[1] >= moments[2] - slack:
            continue
        link = next(
            (f.name for f in model.frames if f.parentJoint == j and f.type == pin.FrameType.BODY),
            model.names[j],
        )
        shown = ", ".join(f"{m:.4g}" for m in moments)
        notes.append(
            f"URDF: the inertia of link '{link}' (with what is fixed to it) has principal "
            f"moments {shown} kg m^2, which no rigid body has (each must be >= 0 and at most "
            "the sum of the other two): the forces use it; check the URDF's <inertia>"
        )
    return notes


def _imu_notes(signals: SignalSet, topic: str) -> list[str]:
    notes = []
    acc = signals.imu_linear_acceleration
    if acc is not None and len(acc):
        median = float(np.median(np.linalg.norm(acc[::_STRIDE], axis=1)))
        low, high = ACCEL_MEDIAN_RANGE
        if not low <= median <= high:
            notes.append(
                f"topic '{topic}': linear acceleration has median magnitude {median:.3g}; a robot "
                f"on the ground feels about {GRAVITY:.2f} m/s^2 (REP 145: specific force, gravity "
                "included): is it in g, or with gravity removed? The forces are wrong if so"
            )
    gyro = signals.imu_angular_velocity
    if gyro is not None and len(gyro):
        high = float(np.percentile(np.linalg.norm(gyro[::_STRIDE], axis=1), 99))
        if high > GYRO_LIMIT:
            notes.append(
                f"topic '{topic}': angular velocity reaches {high:.3g} (99th percentile); common "
                f"gyroscopes stop at {GYRO_LIMIT:g} rad/s (2000 deg/s): is it in deg/s?"
            )
    return notes


def _joint_notes(signals: SignalSet, robot: RobotModel) -> list[str]:
    lower = robot.model.lowerPositionLimit[robot.joint_idx_q]
    upper = robot.model.upperPositionLimit[robot.joint_idx_q]
    position = signals.joint_position[::_STRIDE]
    notes = []
    for j, name in enumerate(robot.joint_names):
        lo, hi = lower[j], upper[j]
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            continue  # a continuous joint, or one the URDF gives no limits
        values = position[:, j]
        outside = (values < lo - LIMIT_SLACK) | (values > hi + LIMIT_SLACK)
        if outside.mean() > OUTSIDE_FRACTION:
            extreme = float(values[np.argmax(np.abs(values))])
            notes.append(
                f"joint '{name}': {outside.mean():.0%} of its positions lie outside the URDF's "
                f"limits [{lo:.3g}, {hi:.3g}] (extreme {extreme:.3g}): in degrees, or mapped to "
                "the wrong joint ([joint_map] in robot.toml)?"
            )
    return notes
