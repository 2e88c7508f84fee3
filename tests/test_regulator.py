"""Tests of the contact force regulator against its derivation (Zhang et al., eqs. 27-35)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from test_model import solo_config

from cfest.config import parse_config
from cfest.errors import UsageError
from cfest.estimate import contact_space_terms, joint_partition
from cfest.model import contact_point_kinematics, load_model
from cfest.regulator import (
    ForceRegulator,
    overall_force_map,
    position_command,
    regulator_terms,
    stance_acceleration,
)


@pytest.fixture(scope="module")
def solo(tmp_path_factory: pytest.TempPathFactory):
    folder = tmp_path_factory.mktemp("solo")
    return load_model(parse_config(solo_config(folder, radius=0.02), folder / "robot.toml"))


def _true_force(robot, q, v, stance, swing_acc, stance_acc):
    """The overall force the rigid-body dynamics give for prescribed joint accelerations.

    Unknowns: base acceleration and contact forces, from the base rows of eq. (4)
    and the contact constraint, with no use of Lambda, Pi or Upsilon.
    """
    model, data, n = robot.model, robot.data(), robot.n_base
    M = pin.crba(model, data, q)
    M = np.triu(M) + np.triu(M, 1).T
    h = pin.nonLinearEffects(model, data, q, v)
    pin.forwardKinematics(model, data, q, v, np.zeros(robot.nv))
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    rows = [contact_point_kinematics(robot, data, c) for c in stance]
    J = np.vstack([r[1] for r in rows])
    drift = np.concatenate([r[2] for r in rows])
    swing_v, stance_v = joint_partition(robot, stance)
    k = len(J)
    # [M_bb  -J_pC^T] [p_dd]   [-(M_bS aS + M_bC aC + h_b)]
    # [J_pC   0     ] [f   ] = [-(J_C aC + drift)         ]
    A = np.block([[M[:n, :n], -J[:, :n].T], [J[:, :n], np.zeros((k, k))]])
    b = np.concatenate(
        [
            -(M[:n, swing_v] @ swing_acc + M[:n, stance_v] @ stance_acc + h[:n]),
            -(J[:, stance_v] @ stance_acc + drift),
        ]
    )
    sol = np.linalg.solve(A, b)
    return sol[n:], drift


@pytest.mark.parametrize("moving", [False, True])
def test_eq27_gives_eq33(solo, moving: bool) -> None:
    """Commanded accelerations applied exactly give f = f_d + integral - epsilon (eqs. 33, 34)."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = pin.randomConfiguration(solo.model, -np.ones(solo.nq), np.ones(solo.nq))
        v = rng.normal(size=solo.nv) if moving else np.zeros(solo.nv)
        stance = (1,)
        terms = contact_space_terms(solo, q, v, stance)
        reg = regulator_terms(terms)
        swing_v, _ = joint_partition(solo, stance)
        f_d, integral = rng.normal(scale=50, size=3), rng.normal(scale=5, size=3)
        swing_acc = rng.normal(size=len(swing_v))
        accel = stance_acceleration(terms, reg, f_d, integral, swing_acc)  # eq. (27)
        force, drift = _true_force(solo, q, v, stance, swing_acc, accel)
        omega_qd = terms.Omega_qd_plus_eta - terms.eta
        epsilon = reg.Pi @ drift - reg.Upsilon @ omega_qd  # eq. (34)
        np.testing.assert_allclose(reg.H @ force, f_d + integral - epsilon, atol=1e-9)
        if not moving:
            np.testing.assert_allclose(reg.H @ force, f_d + integral, atol=1e-9)


def test_overall_force_map_single_stance_is_identity() -> None:
    """With one point of a planar model, f_G is the contact force's x and z components."""
    J_pC = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(overall_force_map(J_pC), [[1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_position_command_is_eq35() -> None:
    """Eq. (35) extrapolates the measured joint with the gains k_theta."""
    cmd = position_command(
        np.array([0.1]), np.array([2.0]), np.array([100.0]), np.array([1.5]), 0.001
    )
    np.testing.assert_allclose(cmd, 0.1 + 1.5 * (2.0 * 0.001 + 0.5 * 100.0 * 1e-6))


def test_regulator_integral_accumulates_and_resets(solo) -> None:
    """The integral sums k_I (f_d - f_hat) dt while the stance set stays, and restarts with a new one."""
    q = pin.neutral(solo.model)
    terms = contact_space_terms(solo, q, np.zeros(solo.nv), (0,))
    swing_v, stance_v = joint_partition(solo, (0,))
    regulator = ForceRegulator(k_I=20.0, k_theta=1.0, dt=0.001)
    args = (np.zeros(len(swing_v)), np.zeros(len(stance_v)), np.zeros(len(stance_v)))
    f_d, f_hat = np.array([0.0, 0.0, 30.0]), np.array([0.0, 0.0, 20.0])
    for _ in range(3):
        regulator.step(terms, (0,), f_d, f_hat, *args)
    expected = 3 * 20.0 * 0.001 * (regulator_terms(terms).H @ (f_d - f_hat))
    np.testing.assert_allclose(regulator.integral, expected, atol=1e-12)
    regulator.step(contact_space_terms(solo, q, np.zeros(solo.nv), (1,)), (1,), f_d, f_d, *args)
    np.testing.assert_allclose(regulator.integral, 0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("gains", "message"),
    [
        ({"k_I": 20.0, "k_theta": 1.0, "dt": -0.001}, r"dt -0.001: expected the control period in seconds, > 0"),
        ({"k_I": 20.0, "k_theta": 1.0, "dt": float("nan")}, r"dt nan: expected the control period"),
        ({"k_I": float("nan"), "k_theta": 1.0, "dt": 0.001}, r"k_I nan: expected finite gains >= 0"),
        ({"k_I": np.array([20.0, -1.0]), "k_theta": 1.0, "dt": 0.001}, r"k_I array\(\[20., -1.\]\): expected finite gains >= 0"),
        ({"k_I": 20.0, "k_theta": -1.0, "dt": 0.001}, r"k_theta -1.0: expected finite gains >= 0"),
    ],
)  # fmt: skip
def test_regulator_refuses_gains_it_cannot_run_with(gains, message) -> None:
    """A negative or NaN period or gain would run and command nonsense; it is refused at once."""
    with pytest.raises(UsageError, match=f"^{message}"):
        ForceRegulator(**gains)
