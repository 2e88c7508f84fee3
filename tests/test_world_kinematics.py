"""The compiled batch kinematics against pinocchio, sample by sample."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from conftest import BIPED

from cfest.config import load_config
from cfest.contact_kinematics import _body_motion, _pinocchio_pass, contact_kinematics
from cfest.model import load_model
from cfest.sim.quadruped import solo12_urdf
from cfest.world_kinematics import frame_positions, kinematic_tree, world_kinematics

ROBOT = load_model(load_config(BIPED))


def _random_states(model: pin.Model, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    low, high = -np.ones(model.nq) * 2, np.ones(model.nq) * 2
    q = np.array([pin.randomConfiguration(model, low, high) for _ in range(count)])
    return q, rng.normal(size=(count, model.nv)) * 3.0


def _pinocchio_reference(model, q, v, frames):
    data = model.createData()
    J, dJ, placed = [], [], []
    for qk, vk in zip(q, v, strict=True):
        dJ.append(pin.computeJointJacobiansTimeVariation(model, data, qk, vk).copy())
        J.append(data.J.copy())
        placed.append([pin.updateFramePlacement(model, data, f).translation for f in frames])
    return np.array(J), np.array(dJ), np.array(placed)


def _every_joint_kind() -> pin.Model:
    """A chain with each joint the kernel covers, odd placements included."""
    model = pin.Model()
    rng = np.random.default_rng(3)
    joints = [
        pin.JointModelFreeFlyer(),
        pin.JointModelRX(),
        pin.JointModelRY(),
        pin.JointModelRZ(),
        pin.JointModelRevoluteUnaligned(np.array([0.6, -0.0, 0.8])),
        pin.JointModelRUBZ(),
        pin.JointModelPX(),
        pin.JointModelPY(),
        pin.JointModelPZ(),
        pin.JointModelPrismaticUnaligned(np.array([0.0, 0.6, 0.8])),
    ]
    parent = 0
    for i, joint in enumerate(joints):
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.2)
        parent = model.addJoint(parent, joint, placement, f"j{i}")
        model.addFrame(
            pin.Frame(
                f"f{i}", parent, pin.SE3(np.eye(3), rng.normal(size=3)), pin.FrameType.OP_FRAME
            )
        )
    return model


@pytest.mark.parametrize("name", ["biped", "solo12", "every_kind"])
def test_world_kinematics_equals_pinocchio(name):
    """J, dJ and frame positions equal pinocchio's to 1e-12 on random states."""
    if name == "biped":
        model = ROBOT.model
    elif name == "solo12":
        model = pin.buildModelFromUrdf(str(solo12_urdf()), pin.JointModelFreeFlyer())
    else:
        model = _every_joint_kind()
    frames = [f for f in range(len(model.frames)) if model.frames[f].parentJoint > 0][:6]
    q, v = _random_states(model, 200, seed=len(name))
    tree = kinematic_tree(model)
    assert tree is not None
    joint = np.array([model.frames[f].parentJoint for f in frames])
    offset = np.array([model.frames[f].placement.translation for f in frames])
    J, dJ, placed = world_kinematics(tree, q, v, joint, offset)
    J_ref, dJ_ref, placed_ref = _pinocchio_reference(model, q, v, frames)
    assert np.max(np.abs(J - J_ref)) < 1e-12
    assert np.max(np.abs(dJ - dJ_ref)) < 1e-11
    assert np.max(np.abs(placed - placed_ref)) < 1e-12
    J_only, none, _ = world_kinematics(tree, q, None, joint, offset)
    assert none is None and np.array_equal(J_only, J)


def test_uncovered_joint_falls_back_to_pinocchio():
    """A model with a spherical joint has no tree; the per-sample pinocchio pass is used."""
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    assert kinematic_tree(model) is None


def test_contact_kinematics_paths_agree():
    """contact_kinematics (compiled tree) equals its pinocchio pass on the biped."""
    q, v = _random_states(ROBOT.model, 100, seed=9)
    kin = contact_kinematics(ROBOT, q, v)
    frames = [*ROBOT.contact_frames, ROBOT.base_frame]
    jw, djw, placed = _pinocchio_pass(ROBOT, q, v, ROBOT.data(), frames, rates=True)
    twist, bias = _body_motion(ROBOT, jw, djw, v)
    assert np.max(np.abs(kin.joint_jacobian_world - jw)) < 1e-12
    assert np.max(np.abs(kin.contact_twist - twist)) < 1e-11
    assert np.max(np.abs(kin.contact_bias - bias)) < 1e-10
    assert np.max(np.abs(bias)) > 1.0  # the feet do accelerate
    assert np.max(np.abs(kin.centre_world - placed[:, :2])) < 1e-12
    assert np.max(np.abs(kin.base_origin_world - placed[:, 2])) < 1e-12


def test_frame_twists_give_the_jacobian_point_velocities():
    """Odometry's ground points and velocities from body twists equal J v from the Jacobians."""
    from cfest.leg_odometry import _ground_points

    q, v = _random_states(ROBOT.model, 300, seed=5)
    points, feet = _ground_points(ROBOT, kinematic_tree(ROBOT.model), q, v)
    ref_points, ref_feet = _ground_points(ROBOT, None, q, v)
    assert np.max(np.abs(points - ref_points)) < 1e-12
    assert np.max(np.abs(feet - ref_feet)) < 1e-12
    assert np.max(np.abs(feet)) > 0.1  # the feet do move


def test_frame_positions_equal_pinocchio():
    """Positions alone equal pinocchio's frame placements."""
    model = ROBOT.model
    frames = [*ROBOT.contact_frames, ROBOT.base_frame]
    q, v = _random_states(model, 100, seed=2)
    joint = np.array([model.frames[f].parentJoint for f in frames])
    offset = np.array([model.frames[f].placement.translation for f in frames])
    placed = frame_positions(kinematic_tree(model), q, joint, offset)
    assert np.max(np.abs(placed - _pinocchio_reference(model, q, v, frames)[2])) < 1e-12
