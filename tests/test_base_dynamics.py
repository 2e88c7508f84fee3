"""The base rows of the dynamics from the kinematics' tree walk, against pinocchio's RNEA and CRBA."""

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


def _terms(model: pin.Model, n: int, q: np.ndarray, v: np.ndarray):
    table = body_table(model, n)
    J, _, _, _, terms = frame_motion(
        kinematic_tree(model), q, v, np.zeros(0, dtype=int), np.zeros((0, 3)), table.arrays
    )
    return J, terms


@pytest.mark.parametrize("name", ["biped", "solo12", "every_kind"])
def test_base_terms_equal_pinocchio(name: str) -> None:
    """h equals RNEA at zero acceleration, M_b the mass matrix (CRBA) and h + M_b a RNEA,
    in the base rows, to 1e-9 relative on random states."""
    model = _model(name)
    n = 2 if name == "biped" else 6
    data = model.createData()
    q, v = _random_states(model, 200, seed=len(name) + 1)
    a = np.random.default_rng(4).normal(size=v.shape) * 10.0
    _, (h, M) = _terms(model, n, q, v)
    zero = np.zeros(model.nv)
    for k in range(len(q)):
        rnea = pin.rnea(model, data, q[k], v[k], a[k])[:n]
        bias = pin.rnea(model, data, q[k], v[k], zero)[:n]
        mass = pin.crba(model, data, q[k])
        mass = np.triu(mass) + np.triu(mass, 1).T
        scale = max(np.abs(rnea).max(), 1.0)
        assert np.max(np.abs(h[k] - bias)) < 1e-9 * scale
        assert np.max(np.abs(M[k] - mass[:n])) < 1e-9 * max(np.abs(mass).max(), 1.0)
        assert np.max(np.abs(base_rows(h[k : k + 1], M[k : k + 1], a[k : k + 1])[0] - rnea)) < (
            1e-9 * scale
        )


def test_weight_at_rest_is_carried_by_the_vertical_slide() -> None:
    """At rest the planar base's vertical row is the whole weight, every other base row 0."""
    model = ROBOT.model
    q = np.tile(pin.neutral(model), (3, 1))
    zero = np.zeros((3, model.nv))
    J, (h, M) = _terms(model, ROBOT.n_base, q, zero)
    tau = base_rows(h, M, zero)
    vertical = np.flatnonzero(np.all(np.isclose(J[0, :, : ROBOT.n_base].T, [0, 0, 1, 0, 0, 0]), 1))
    assert len(vertical) == 1
    np.testing.assert_allclose(tau[:, vertical[0]], ROBOT.weight, rtol=1e-12)
    others = np.delete(tau, vertical[0], axis=1)
    assert np.max(np.abs(others)) < 1e-9 * ROBOT.weight
