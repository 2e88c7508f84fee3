"""Where things are in the world, for drawing a recording.

`scene_kinematics` runs forward kinematics over the reconstructed
configurations and returns what a recording draws: the base origin at every
sample (its height is plotted, the total wrench is drawn there) and each
contact's ground point at the drawn samples (the contact forces start there).
It also turns force sensor readings into the world frame. Pure functions, no IO.

Frame positions come from the compiled tree walk (`cfest.world_kinematics`).
Rotations, needed only for force sensors not in the world frame, and models
with joints the walk does not cover take one pinocchio pass per sample. Only
what is needed runs at every sample: the base (none for a free-flyer, whose
base position is ``q[:3]``) and the frames of force sensors not in the world
frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from cfest.errors import ModelMismatch
from cfest.model import RobotModel
from cfest.signals import SignalSet
from cfest.world_kinematics import frame_positions, kinematic_tree


@dataclass(frozen=True, slots=True)
class SceneKinematics:
    """World positions of the drawn points and the measured forces.

    Attributes:
        base_position_world: (T, 3) base link origin at every sample, world [m].
        scene_index: (R,) the samples at which the 3D scene is drawn.
        contact_point_world: (R, C, 3) each contact's ground point at those
            samples, world [m] (a ball foot's centre minus its radius along world
            z), in the robot config's contact order.
        measured_force_world: (T, C', 3) force sensor force on the robot, world
            [N], in the signals' contact order; NaN where a contact has no
            sensor. None when the log has no sensors.
    """

    base_position_world: np.ndarray
    scene_index: np.ndarray
    contact_point_world: np.ndarray
    measured_force_world: np.ndarray | None


def scene_kinematics(
    robot: RobotModel, q: np.ndarray, signals: SignalSet, scene_index: np.ndarray
) -> SceneKinematics:
    """Forward kinematics of the drawn frames.

    Args:
        robot: The robot model.
        q: (T, nq) configurations.
        signals: The log's signals (for the force sensors).
        scene_index: (R,) the samples at which the 3D scene is drawn.

    Returns:
        The base and contact positions, and the measured forces in the world.

    Raises:
        ModelMismatch: A force sensor's frame is not in the URDF.
    """
    sensors = _sensor_frames(robot, signals)
    if robot.is_free_flyer:
        base = np.array(q[:, :3], dtype=float)
        _, rotations = _placements(robot, q, [], list(sensors.values()))
    else:
        positions, rotations = _placements(robot, q, [robot.base_frame], list(sensors.values()))
        base = positions[:, 0]
    points, _ = _placements(robot, q[scene_index], list(robot.contact_frames), [])
    points[:, :, 2] -= robot.contact_radius
    return SceneKinematics(
        base_position_world=base,
        scene_index=np.asarray(scene_index),
        contact_point_world=points,
        measured_force_world=measured_force_world(
            signals, dict(zip(sensors, rotations, strict=True))
        ),
    )


def measured_force_world(signals: SignalSet, rotations: dict[int, np.ndarray]) -> np.ndarray | None:
    """Force sensor forces in the world frame.

    A sensor configured in a URDF frame B reports ``f_B``; in the world it is
    ``f_W = R_WB f_B`` with ``R_WB`` the frame's orientation at the sample.
    Sensors configured in ``world`` pass through.

    Args:
        signals: The signals; `force_sensor` (T, C, 6) holds force then torque
            on the robot, in each sensor's configured frame.
        rotations: Contact index to (T, 3, 3) ``R_WB`` of its sensor's frame, for
            sensors not in the world frame.

    Returns:
        (T, C, 3) forces on the robot, world [N], or None without sensors.
    """
    if signals.force_sensor is None:
        return None
    force = np.array(signals.force_sensor[:, :, :3], dtype=float)
    for contact, rotation in rotations.items():
        force[:, contact] = np.einsum("tij,tj->ti", rotation, force[:, contact])
    return force


def _sensor_frames(robot: RobotModel, signals: SignalSet) -> dict[int, int]:
    """Contact index (signals order) to pinocchio frame id, for sensors in a URDF frame."""
    if signals.force_sensor is None:
        return {}
    names = list(signals.contact_names)
    frames = {}
    for sensor in robot.config.force_sensors:
        if sensor.frame == "world" or sensor.contact not in names:
            continue
        if not robot.model.existFrame(sensor.frame):
            raise ModelMismatch(
                f"force sensor of '{sensor.contact}': frame '{sensor.frame}' is not in the URDF"
            )
        frames[names.index(sensor.contact)] = int(robot.model.getFrameId(sensor.frame))
    return frames


def _placements(
    robot: RobotModel, q: np.ndarray, at: list[int], oriented: list[int]
) -> tuple[np.ndarray, list[np.ndarray]]:
    """World positions (T, len(at), 3) of frames `at`, rotations (T, 3, 3) of `oriented`."""
    model, data = robot.model, robot.data()
    tree = kinematic_tree(model)
    if tree is not None and not oriented:  # positions only: the compiled tree walk
        joint = np.array([model.frames[f].parentJoint for f in at], dtype=np.int64)
        offset = np.array([model.frames[f].placement.translation for f in at]).reshape(-1, 3)
        return frame_positions(tree, q, joint, offset), []
    positions = np.empty((len(q), len(at), 3))
    rotations = [np.empty((len(q), 3, 3)) for _ in oriented]
    if not at and not oriented:
        return positions, rotations
    for t in range(len(q)):
        pin.forwardKinematics(model, data, q[t])
        for k, frame in enumerate(at):
            positions[t, k] = pin.updateFramePlacement(model, data, frame).translation
        for k, frame in enumerate(oriented):
            rotations[k][t] = pin.updateFramePlacement(model, data, frame).rotation
    return positions, rotations
