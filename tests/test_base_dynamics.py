"""The base rows of inverse dynamics from the kinematics' tree walk, against pinocchio's RNEA."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from test_world_kinematics import ROBOT, _every_joint_kind, _random_states

from cfest.base_dynamics import base_rows, body_table
from cfest.sim.quadruped import solo12_urdf
from cfest.world_kinematics import frame_motion, kinematic_tree


def _model(name: str) -> pin.Model:
    if name == "biped":
        return ROBOT.model
    if name == "solo12":
        return pin.buildModelFromUrdf(str(solo12_urdf()), pin.JointModelFreeFlyer())
    model = _every_joint_kind()
    rng = np.random.default_rng(11)
    for joint in range(1, model.njoints):  # every body massive, off its joint, tilted
        placement = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3) * 0.1)
        model.appendBodyToJoint(joint, pin.Inertia.Random(), placement)
    return model


@pytest.mark.parametrize("name", ["biped", "solo12", "every_kind"])
def test_base_rows_equal_pinocchio_rnea(name: str) -> None:
    """Every row of tau, from the walk's body motion, equals pinocchio's rnea to 1e-9
    relative, on random states and accelerations."""
    model = _model(name)
    data = model.createData()
    q, v = _random_states(model, 200, seed=len(name) + 1)
    a = np.random.default_rng(4).normal(size=v.shape) * 10.0
    expected = np.array([pin.rnea(model, data, *row) for row in zip(q, v, a, strict=True)])
    table = body_table(model)
    J, com, twist, bias, rotation = frame_motion(
        kinematic_tree(model), q, v, table.joint, table.com, rotations=True
    )
    got = base_rows(table, J, com, twist, bias, rotation, a, model.nv)
    scale = np.max(np.abs(expected))
    assert scale > 1.0 and np.max(np.abs(got - expected)) < 1e-9 * scale
    n = 6 if name != "biped" else 2
    np.testing.assert_array_equal(base_rows(table, J, com, twist, bias, rotation, a, n), got[:, :n])


def test_weight_at_rest_is_carried_by_the_vertical_slide() -> None:
    """At rest the planar base's vertical row is the whole weight, every other base row 0."""
    model = ROBOT.model
    q = np.tile(pin.neutral(model), (3, 1))
    zero = np.zeros((3, model.nv))
    table = body_table(model)
    J, com, twist, bias, rotation = frame_motion(
        kinematic_tree(model), q, zero, table.joint, table.com, rotations=True
    )
    tau = base_rows(table, J, com, twist, bias, rotation, zero, ROBOT.n_base)
    vertical = np.flatnonzero(np.all(np.isclose(J[0, :, : ROBOT.n_base].T, [0, 0, 1, 0, 0, 0]), 1))
    assert len(vertical) == 1
    np.testing.assert_allclose(tau[:, vertical[0]], ROBOT.weight, rtol=1e-12)
    others = np.delete(tau, vertical[0], axis=1)
    assert np.max(np.abs(others)) < 1e-9 * ROBOT.weight
