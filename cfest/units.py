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

from cfest.model import RobotModel
from cfest.signals import SignalSet

GRAVITY = 9.80665  # [m/s^2]
# Median |specific force| of a robot that spends its time on the ground: about
# g while it stands or walks. In g it is about 1, with gravity removed about 0.
ACCEL_MEDIAN_RANGE = (0.5 * GRAVITY, 2.0 * GRAVITY)  # [m/s^2]
GYRO_LIMIT = 35.0  # [rad/s]: 2000 deg/s, the widest range of common MEMS gyroscopes
LIMIT_SLACK = 0.2  # [rad or m] beyond a URDF joint limit before a position counts as outside
OUTSIDE_FRACTION = 0.01  # of the samples outside a joint's limits before it is noted
INERTIA_SLACK = 0.01  # of the largest principal moment: a CAD export's rounding is not noted
_STRIDE = 10  # every 10th sample is enough for a median or a percentile


def unit_notes(signals: SignalSet, robot: RobotModel) -> list[str]:
    """One line per signal whose values suggest other units than cfest reads, and per
    URDF body whose inertia no rigid body has."""
    return [
        *_imu_notes(signals, robot.config.topics.imu or "the IMU"),
        *_joint_notes(signals, robot),
        *inertia_notes(robot),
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
