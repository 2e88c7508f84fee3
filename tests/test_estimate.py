"""Tests of eq. (25): against the explicit contact-space model and exact constrained dynamics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cfest.config import parse_config
from cfest.contact_kinematics import contact_kinematics
from cfest.errors import DataError, UsageError
from cfest.estimate import contact_space_terms, estimate_forces, joint_partition, rnea_batch
from cfest.model import RobotModel, contact_point_kinematics, load_model
from cfest.oracle import constrained_dynamics, estimate_forces_dense
from cfest.references import measured_acceleration, reference_acceleration
from cfest.rotations import skew
from cfest.signals import SignalSet
from cfest.split import friction_cone_split, least_squares_forces, pyramid_edges
from cfest.state import RobotState

SOLO12 = (
    Path(pin.__file__).parents[4]
    / "share/example-robot-data/robots/solo_description/robots/solo12.urdf"
)
BUNDLED_BIPED = Path(__file__).parents[1] / "robots" / "planar_biped"
TOL = 1e-9

_BIPED_URDF = """<?xml version="1.0"?>
<robot name="test_planar_biped">
  <link name="world"/>
  <link name="slider"/>
  <joint name="base_x" type="prismatic"><parent link="world"/><child link="slider"/>
    <axis xyz="1 0 0"/><limit lower="-100" upper="100" effort="0" velocity="100"/></joint>
  <joint name="base_z" type="prismatic"><parent link="slider"/><child link="body"/>
    <axis xyz="0 0 1"/><limit lower="-100" upper="100" effort="0" velocity="100"/></joint>
  <link name="body"><inertial><origin xyz="0.02 0 0.05"/><mass value="20"/>
    <inertia ixx="0.4" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.3"/></inertial></link>
  <link name="imu"/>
  <joint name="imu_joint" type="fixed"><parent link="body"/><child link="imu"/>
    <origin xyz="0.05 0 0.1"/></joint>
  LEGS
</robot>"""

_LEG = """
  <joint name="S_hip" type="revolute"><parent link="body"/><child link="S_thigh"/>
    <origin xyz="0 Y -0.1"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="30"/></joint>
  <link name="S_thigh"><inertial><origin xyz="0.01 0 -0.15"/><mass value="2.0"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.002"/></inertial></link>
  <joint name="S_knee" type="revolute"><parent link="S_thigh"/><child link="S_shank"/>
    <origin xyz="0 0 -0.3"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="100" velocity="30"/></joint>
  <link name="S_shank"><inertial><origin xyz="0 0 -0.15"/><mass value="1.0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial></link>
  <joint name="S_foot_joint" type="fixed"><parent link="S_shank"/><child link="S_foot"/>
    <origin xyz="0 0 -0.3"/></joint>
  <link name="S_foot"><inertial><mass value="0.1"/>
    <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial></link>"""


def planar_biped(tmp_path: Path) -> RobotModel:
    """A 26 kg planar biped (base_x, base_z; ball feet r = 0.03), legs offset in y."""
    legs = _LEG.replace("S_", "left_").replace("Y", "0.1") + _LEG.replace("S_", "right_").replace(
        "Y", "-0.1"
    )
    (tmp_path / "biped.urdf").write_text(_BIPED_URDF.replace("LEGS", legs))
    data = {
        "name": "test_biped",
        "urdf": "biped.urdf",
        "base": {"kind": "planar", "link": "body", "joints": ["base_x", "base_z"]},
        "contacts": [
            {"name": f"{s}_foot", "frame": f"{s}_foot", "geometry": "ball", "radius": 0.03}
            for s in ("left", "right")
        ],
        "imu": {"frame": "imu"},
        "topics": {"joint_states": "/joint_states"},
    }
    return load_model(parse_config(data, tmp_path / "robot.toml"))


def solo12(tmp_path: Path, radius: float = 0.0) -> RobotModel:
    """Solo12 on a free-flyer with four point (or ball) feet."""
    feet = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
    data = {
        "name": "solo12",
        "urdf": str(SOLO12),
        "base": {"kind": "free_flyer", "link": "base_link"},
        "contacts": [
            {"name": f, "frame": f, "geometry": "ball" if radius else "point", "radius": radius}
            for f in feet
        ],
        "topics": {"joint_states": "/joint_states"},
    }
    return load_model(parse_config(data, tmp_path / "robot.toml"))


def make_state(
    q: np.ndarray, v: np.ndarray, a: np.ndarray, contact: np.ndarray, dt: float = 1e-3
) -> RobotState:
    """A `RobotState` on a uniform clock."""
    t = len(q)
    return RobotState(
        stamp_ns=np.round(np.arange(t) * dt * 1e9).astype(np.int64),
        q=q,
        v=v,
        a=a,
        contact=contact,
        base_linear_acceleration_world=np.zeros((t, 3)),
        base_linear_velocity_world=np.zeros((t, 3)),
    )


def random_states(
    robot: RobotModel, rng: np.random.Generator, t: int
) -> tuple[np.ndarray, np.ndarray]:
    """Random configurations (base within +-1 m) and velocities."""
    lo, hi = -np.ones(robot.nq), np.ones(robot.nq)
    q = np.array([pin.randomConfiguration(robot.model, lo, hi) for _ in range(t)])
    return q, rng.standard_normal((t, robot.nv))


def kkt_samples(robot: RobotModel, rng: np.random.Generator, t: int, p_stance: float = 0.6):
    """Exact constrained-dynamics samples: state, contact (T, C), torques, forces (T, C, 3)."""
    q, v = random_states(robot, rng, t)
    contact = rng.random((t, len(robot.contact_frames))) < p_stance
    tau = 5.0 * rng.standard_normal((t, len(robot.joint_names)))
    a, forces = np.zeros((t, robot.nv)), np.zeros((t, len(robot.contact_frames), 3))
    for k in range(t):
        a[k], f = constrained_dynamics(robot, q[k], v[k], tau[k], np.flatnonzero(contact[k]))
        forces[k, contact[k]] = f
    return make_state(q, v, a, contact), contact, tau, forces


@pytest.fixture(params=["planar", "free_flyer", "free_flyer_ball"])
def robot(request: pytest.FixtureRequest, tmp_path: Path) -> RobotModel:
    if request.param == "planar":
        return planar_biped(tmp_path)
    return solo12(tmp_path, radius=0.02 if request.param.endswith("ball") else 0.0)


def test_batched_kinematics_match_model(tmp_path: Path) -> None:
    """Batched points, Jacobians and drifts equal `contact_point_kinematics` (ball, point)."""
    rng = np.random.default_rng(0)
    for robot in (planar_biped(tmp_path), solo12(tmp_path), solo12(tmp_path, radius=0.02)):
        q, v = random_states(robot, rng, 20)
        kin = contact_kinematics(robot, q, v)
        jac, drift, data = kin.jacobian, kin.drift, robot.data()
        for k in range(len(q)):
            pin.forwardKinematics(robot.model, data, q[k], v[k], np.zeros(robot.nv))
            pin.computeJointJacobians(robot.model, data, q[k])
            pin.updateFramePlacements(robot.model, data)
            for c in range(len(robot.contact_frames)):
                point, J, dr = contact_point_kinematics(robot, data, c)
                np.testing.assert_allclose(kin.point_world[k, c], point, atol=1e-12)
                np.testing.assert_allclose(jac[k, c], J, atol=1e-12)
                np.testing.assert_allclose(drift[k, c], dr, atol=1e-10)


def test_rnea_base_rows_equal_explicit_contact_space_model(robot: RobotModel) -> None:
    """RNEA(q, qd, q''*)[:n] equals Lambda p'' + Phi theta_S'' + Omega qd + eta (eq. 14) to 1e-9."""
    rng = np.random.default_rng(1)
    q, v = random_states(robot, rng, 12)
    n, C = robot.n_base, len(robot.contact_frames)
    for k, stance in enumerate([[0], [1], list(range(C)), [0, 1]] * 3):
        terms = contact_space_terms(robot, q[k], v[k], stance)
        swing_v, stance_v = joint_partition(robot, stance)
        a = rng.standard_normal(robot.nv)
        _, J, drift = _stacked(robot, q[k], v[k], stance)
        a[stance_v] = -np.linalg.pinv(J[:, stance_v]) @ (J[:, :n] @ a[:n] + drift)
        explicit = terms.Lambda @ a[:n] + terms.Phi @ a[swing_v] + terms.Omega_qd_plus_eta
        rnea = rnea_batch(robot, q[k : k + 1], v[k : k + 1], a[None])[0, :n]
        np.testing.assert_allclose(rnea, explicit, atol=TOL * max(1.0, np.abs(explicit).max()))
        g = pin.computeGeneralizedGravity(robot.model, robot.data(), q[k])[:n]
        np.testing.assert_allclose(terms.eta, g, atol=1e-12)


def _stacked(robot, q, v, stance):
    from cfest.oracle import stacked_contact_kinematics

    return stacked_contact_kinematics(robot, q, v, stance)


def test_estimate_equals_dense_transcription(robot: RobotModel) -> None:
    """The RNEA route and eq. (25) with explicit Lambda/Phi/Omega/eta agree to 1e-9."""
    rng = np.random.default_rng(2)
    q, v = random_states(robot, rng, 60)
    a = rng.standard_normal((60, robot.nv))
    contact = rng.random((60, len(robot.contact_frames))) < 0.5
    swing = rng.standard_normal((60, len(robot.joint_names)))
    est = estimate_forces(robot, make_state(q, v, a, contact), contact, swing)
    forces, total = estimate_forces_dense(robot, q, v, a, contact, swing)
    scale = max(1.0, np.abs(forces).max())
    np.testing.assert_allclose(est.split_force_world, forces, atol=TOL * scale)
    np.testing.assert_allclose(est.total_force_world, total, atol=TOL * scale)


def test_recovers_constrained_dynamics_forces(robot: RobotModel) -> None:
    """From KKT data, eq. (25) recovers totals, and observable per-contact forces, to 1e-9."""
    rng = np.random.default_rng(3)
    state, contact, _, truth = kkt_samples(robot, rng, 80)
    est = estimate_forces(robot, state, contact, state.a[:, robot.joint_idx_v])
    scale = max(1.0, np.abs(truth).max())
    np.testing.assert_allclose(est.total_force_world, truth.sum(axis=1), atol=TOL * scale)
    obs = est.observable
    assert obs.sum() >= 5
    np.testing.assert_allclose(est.contact_force_world[obs], truth[obs], atol=TOL * scale)
    kin = contact_kinematics(robot, state.q, state.v)
    moment = np.cross(kin.point_world - kin.base_origin_world[:, None], truth).sum(axis=1)
    seen = est.metadata["diagnostics"]["total_observable"][:, 3:]
    np.testing.assert_allclose(
        np.where(seen, est.total_moment_world, 0), np.where(seen, moment, 0), atol=TOL * scale
    )
    assert np.all(est.metadata["diagnostics"]["fit_residual"][contact.any(axis=1)] < TOL * scale)


def test_free_flyer_total_wrench_always_observable(tmp_path: Path) -> None:
    """On a free-flyer the whole wrench about the base origin is recovered in every pattern."""
    robot = solo12(tmp_path)
    state, contact, _, truth = kkt_samples(robot, np.random.default_rng(4), 40)
    est = estimate_forces(robot, state, contact, state.a[:, robot.joint_idx_v])
    assert est.metadata["diagnostics"]["total_observable"].all()
    kin = contact_kinematics(robot, state.q, state.v)
    moment = np.cross(kin.point_world - state.q[:, None, :3], truth).sum(axis=1)
    np.testing.assert_allclose(est.total_moment_world, moment, atol=1e-9 * np.abs(truth).max())


def test_observability_by_pattern(robot: RobotModel) -> None:
    """Single stance is observable, more contacts are not; NaN there, split labelled."""
    rng = np.random.default_rng(5)
    C = len(robot.contact_frames)
    contact = np.zeros((4, C), dtype=bool)
    contact[0, 0] = contact[1, 1] = True
    contact[2, :2] = contact[3, :] = True
    q, v = random_states(robot, rng, 4)
    est = estimate_forces(
        robot,
        make_state(q, v, rng.standard_normal((4, robot.nv)), contact),
        contact,
        np.zeros((4, len(robot.joint_names))),
    )
    np.testing.assert_array_equal(
        est.observable, contact & np.array([[True], [True], [False], [False]])
    )
    assert (
        np.isnan(est.contact_force_world[2:]).all()
        and np.isnan(est.contact_force_world[0, 1:]).all()
    )
    assert np.isfinite(est.split_force_world).all() and est.split == "min_norm"
    np.testing.assert_allclose(est.split_force_world.sum(axis=1), est.total_force_world, atol=1e-9)
    if robot.n_base == 2:  # a planar base cannot see y forces: reported as 0
        assert (
            np.all(est.split_force_world[..., 1] == 0.0)
            or np.abs(est.split_force_world[..., 1]).max() < 1e-12
        )


def test_flight_total_is_zero(robot: RobotModel) -> None:
    """With no contact the total is 0, and the RNEA base rows are kept as a residual."""
    rng = np.random.default_rng(6)
    q, v = random_states(robot, rng, 5)
    a = rng.standard_normal((5, robot.nv))
    contact = np.zeros((5, len(robot.contact_frames)), dtype=bool)
    est = estimate_forces(robot, make_state(q, v, a, contact), contact, a[:, robot.joint_idx_v])
    assert np.all(est.total_force_world == 0) and np.all(est.total_moment_world == 0)
    assert np.all(est.split_force_world == 0) and not est.observable.any()
    expected = rnea_batch(robot, q, v, a)[:, : robot.n_base]
    np.testing.assert_allclose(
        est.metadata["diagnostics"]["generalized_force"], expected, atol=1e-9
    )


def test_qp_split_is_unilateral_and_inside_cone(tmp_path: Path) -> None:
    """With true forces inside the cone, the qp split keeps the total and stays in the cone."""
    robot = solo12(tmp_path)
    rng = np.random.default_rng(7)
    q, v = random_states(robot, rng, 30)
    contact = np.zeros((30, 4), dtype=bool)
    contact[:, [0, 3]] = True
    kin = contact_kinematics(robot, q, v)
    G = np.swapaxes(
        np.concatenate([kin.contact_jacobian(c)[:, :, :6] for c in (0, 3)], axis=1), 1, 2
    )
    truth = np.concatenate([rng.uniform(-2, 2, (30, 2)), rng.uniform(10, 20, (30, 1))] * 2, axis=1)
    split = friction_cone_split(G, np.einsum("bij,bj->bi", G, truth), friction=0.8)
    f = split.reshape(30, 2, 3)
    assert np.all(f[..., 2] >= 0)
    assert np.all(np.linalg.norm(f[..., :2], axis=2) <= 0.8 * f[..., 2] + 1e-9)
    np.testing.assert_allclose(f.sum(axis=1), truth.reshape(30, 2, 3).sum(axis=1), atol=1e-4)


def test_qp_split_through_estimate(tmp_path: Path) -> None:
    """split='qp' is labelled, keeps observable forces, gives nonnegative normals elsewhere."""
    robot = planar_biped(tmp_path)
    state, contact, _, _ = kkt_samples(robot, np.random.default_rng(8), 40)
    swing = state.a[:, robot.joint_idx_v]
    qp = estimate_forces(robot, state, contact, swing, split="qp", friction=0.6)
    mn = estimate_forces(robot, state, contact, swing)
    assert qp.split == "qp" and qp.metadata["friction"] == 0.6
    np.testing.assert_array_equal(qp.observable, mn.observable)
    np.testing.assert_allclose(
        qp.split_force_world[qp.observable], mn.split_force_world[mn.observable]
    )
    multi = contact.sum(axis=1) > 1
    assert np.all(qp.split_force_world[multi][..., 2] >= -1e-9)
    assert np.abs(qp.split_force_world[..., 1]).max() < 1e-9


def test_least_squares_fallback_on_degenerate_samples() -> None:
    """Ill-conditioned samples fall back to the SVD pseudo-inverse and are judged one by one."""
    rng = np.random.default_rng(9)
    G = rng.standard_normal((5, 6, 6))  # two contacts, each seen in all 3 directions
    G[3, :, 3] = G[3, :, 0]  # their columns dependent at one sample: rank 5, not observable
    b = rng.standard_normal((5, 6))
    f, obs = least_squares_forces(G, b)
    np.testing.assert_array_equal(obs, [True, True, True, False, True])
    for k in range(5):
        np.testing.assert_allclose(f[k], np.linalg.pinv(G[k]) @ b[k], atol=1e-9)


@pytest.mark.parametrize("form", ["column", "row", "planar_row", "squeeze"])
def test_least_squares_forms_equal_pinv(form: str) -> None:
    """Each full-rank form the solver picks gives pinv(G) b and the observability of its
    pattern; a sample whose invisible direction differs from the first one's falls back."""
    rng = np.random.default_rng(len(form))
    B, points = 30, None
    if form == "column":  # one contact on a 6-DoF base: observable
        G, want_obs = rng.standard_normal((B, 6, 3)), True
    elif form == "row":  # three contacts: G of full row rank
        G, want_obs = rng.standard_normal((B, 6, 9)), False
    elif form == "planar_row":  # two contacts on a planar base: y unseen
        G, want_obs = rng.standard_normal((B, 3, 6)), False
        G[:, :, [1, 4]] = 0.0
        G[B // 2, 0, 1] = 1.0  # one sample sees a y force after all: it falls back
    else:  # two point contacts on a 6-DoF base: the squeeze between them is unseen
        points = rng.standard_normal((B, 2, 3))
        G = np.array([np.block([[np.eye(3), np.eye(3)], [skew(p[0]), skew(p[1])]]) for p in points])
        want_obs = False
    b = rng.standard_normal((B, G.shape[1]))
    f, obs = least_squares_forces(G, b, points)
    for k in range(B):
        np.testing.assert_allclose(f[k], np.linalg.pinv(G[k], rcond=1e-9) @ b[k], atol=1e-9)
    expected = np.full(B, want_obs)
    if form == "planar_row":
        expected[B // 2] = False  # judged by its own singular values: 5 visible, rank 3
        from cfest.split import RANK_TOL, invisible_directions
        from cfest.split_kernel import pattern_forces

        Z, _ = invisible_directions(G[0])
        bad = pattern_forces(G, b, Z.T, False, None, RANK_TOL)[2]
        assert np.flatnonzero(bad).tolist() == [B // 2]  # the compiled check caught it
    np.testing.assert_array_equal(obs, expected)


def test_pyramid_edges_inside_cone() -> None:
    """Pyramid edges are unit vectors on the cone surface."""
    edges = pyramid_edges(0.5, 8)
    np.testing.assert_allclose(np.linalg.norm(edges, axis=0), 1.0)
    np.testing.assert_allclose(np.linalg.norm(edges[:2], axis=0), 0.5 * edges[2])


def test_input_errors(tmp_path: Path) -> None:
    """Wrong shapes, non-finite data and unknown splits are reported with the expected values."""
    robot = planar_biped(tmp_path)
    q, v = random_states(robot, np.random.default_rng(10), 3)
    contact = np.ones((3, 2), dtype=bool)
    state = make_state(q, v, np.zeros_like(v), contact)
    with pytest.raises(DataError, match=r"contact has shape \(3, 3\), expected \(3, 2\)"):
        estimate_forces(robot, state, np.ones((3, 3), bool), np.zeros((3, 4)))
    with pytest.raises(DataError, match=r"swing_acceleration has shape"):
        estimate_forces(robot, state, contact, np.zeros((3, 2)))
    with pytest.raises(UsageError, match=r"split must be one of min_norm, qp, found 'lsq'"):
        estimate_forces(robot, state, contact, np.zeros((3, 4)), split="lsq")
    swing = np.zeros((3, 4))
    swing[1, 2] = np.nan
    with pytest.raises(
        DataError, match=r"swing_acceleration is non-finite at 1 samples \(first: index 1\)"
    ):
        estimate_forces(robot, state, contact, swing)


def test_progress_and_chunks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Chunked processing gives the same result and reports increasing progress up to 1."""
    import cfest.estimate as module

    robot = solo12(tmp_path)
    state, contact, _, _ = kkt_samples(robot, np.random.default_rng(11), 25)
    swing = state.a[:, robot.joint_idx_v]
    whole = estimate_forces(robot, state, contact, swing)
    monkeypatch.setattr(module, "CHUNK", 7)
    seen: list[float] = []
    chunked = estimate_forces(robot, state, contact, swing, progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) == 4
    np.testing.assert_allclose(chunked.split_force_world, whole.split_force_world, atol=1e-12)


def test_touchdown_windows_default_from_config(tmp_path: Path) -> None:
    """By default the config's touchdown_s (20 ms) marks the samples after each touchdown."""
    robot = planar_biped(tmp_path)
    q, v = random_states(robot, np.random.default_rng(12), 50)
    contact = np.zeros((50, 2), dtype=bool)
    contact[10:45, 0] = True
    est = estimate_forces(
        robot, make_state(q, v, np.zeros_like(v), contact), contact, np.zeros((50, 4))
    )
    np.testing.assert_array_equal(np.flatnonzero(est.touchdown[:, 0]), np.arange(10, 30))
    assert not est.touchdown[:, 1].any()


@pytest.mark.skipif(
    not (BUNDLED_BIPED / "planar_biped.urdf").exists(), reason="bundled biped not built yet"
)
def test_bundled_planar_biped_kkt() -> None:
    """On the bundled planar biped eq. (25) recovers KKT totals and single-stance forces."""
    from cfest.config import load_config

    robot = load_model(load_config(BUNDLED_BIPED))
    state, contact, _, truth = kkt_samples(robot, np.random.default_rng(13), 60)
    est = estimate_forces(robot, state, contact, state.a[:, robot.joint_idx_v])
    scale = max(1.0, np.abs(truth).max())
    np.testing.assert_allclose(est.total_force_world, truth.sum(axis=1), atol=TOL * scale)
    obs = est.observable
    assert obs.sum() >= 10
    np.testing.assert_allclose(est.contact_force_world[obs], truth[obs], atol=TOL * scale)


def _signals(t: int, dt: float, **commands: np.ndarray) -> SignalSet:
    stamp = np.round(np.arange(t) * dt * 1e9).astype(np.int64)
    return SignalSet(stamp, ("j0", "j1"), (), np.zeros((t, 2)), **commands)


def test_reference_acceleration_sources() -> None:
    """Logged command accelerations are used as is, else velocities or positions differentiated."""
    dt, t = 1e-3, 400
    time = np.arange(t) * dt
    pos = np.stack([np.sin(3 * time), time**3], axis=1)
    vel = np.stack([3 * np.cos(3 * time), 3 * time**2], axis=1)
    acc = np.stack([-9 * np.sin(3 * time), 6 * time], axis=1)
    logged = reference_acceleration(_signals(t, dt, command_position=pos, command_acceleration=acc))
    assert logged.source == "command_acceleration" and logged.method == "logged"
    np.testing.assert_array_equal(logged.acceleration, acc)
    from_vel = reference_acceleration(_signals(t, dt, command_position=pos, command_velocity=vel))
    assert (
        from_vel.source == "command_velocity"
        and from_vel.metadata["swing_acceleration_method"] == "savgol"
    )
    np.testing.assert_allclose(from_vel.acceleration, acc, atol=2e-3)
    from_pos = reference_acceleration(_signals(t, dt, command_position=pos))
    assert from_pos.source == "command_position"
    np.testing.assert_allclose(from_pos.acceleration, acc, atol=2e-2)


def test_reference_acceleration_errors() -> None:
    """No commands, or non-finite ones, are DataErrors saying what to do."""
    with pytest.raises(DataError, match=r"no joint commands.*measured swing accelerations"):
        reference_acceleration(_signals(10, 1e-3))
    pos = np.zeros((10, 2))
    pos[4, 1] = np.nan
    with pytest.raises(
        DataError, match=r"command_position is non-finite at 1 samples \(first: index 4\)"
    ):
        reference_acceleration(_signals(10, 1e-3, command_position=pos))


def test_measured_swing_acceleration(tmp_path: Path) -> None:
    """The measured option takes the state's joint accelerations, labelled as such."""
    robot = planar_biped(tmp_path)
    q, v = random_states(robot, np.random.default_rng(14), 4)
    a = np.random.default_rng(15).standard_normal((4, robot.nv))
    ref = measured_acceleration(robot, make_state(q, v, a, np.zeros((4, 2), bool)))
    np.testing.assert_array_equal(ref.acceleration, a[:, robot.joint_idx_v])
    assert ref.source == "measured"


def test_stance_only_equals_full_estimate_in_stance(biped_jog_log):
    """stance_only gives the full estimate's forces wherever a contact is in stance, 0 in flight."""
    from cfest.config import load_config
    from cfest.contact_state import extend_contact
    from cfest.pipeline import EstimateOptions, initial_contact, read_signals
    from cfest.reconstruct import reconstruct_state
    from cfest.references import reference_acceleration

    robot = load_model(load_config(BUNDLED_BIPED))
    signals = read_signals(biped_jog_log, robot, EstimateOptions(), [])
    contact = extend_contact(
        initial_contact(signals, robot, EstimateOptions(), []), signals.stamp_ns
    )
    state = reconstruct_state(signals, robot, contact)
    swing = reference_acceleration(signals).acceleration
    full = estimate_forces(robot, state, contact, swing)
    part = estimate_forces(robot, state, contact, swing, stance_only=True)
    stance = contact.any(axis=1)
    assert 0.2 < stance.mean() < 0.95
    assert np.array_equal(part.split_force_world[stance], full.split_force_world[stance])
    assert np.array_equal(part.total_force_world[stance], full.total_force_world[stance])
    assert np.all(part.split_force_world[~stance] == 0.0)
    assert np.all(np.isnan(part.metadata["diagnostics"]["generalized_force"][~stance]))


@pytest.mark.parametrize("stance_only", [False, True])
def test_worker_processes_equal_one_process(biped_jog_log, monkeypatch, stance_only):
    """Ranges solved in forked workers give exactly the single-process estimate."""
    import cfest.estimate as estimate_module
    from cfest.config import load_config
    from cfest.pipeline import EstimateOptions, initial_contact, read_signals
    from cfest.reconstruct import reconstruct_state

    monkeypatch.setattr(estimate_module, "CHUNK", 700)  # several chunks per range
    robot = load_model(load_config(BUNDLED_BIPED))
    signals = read_signals(biped_jog_log, robot, EstimateOptions(), [])
    contact = initial_contact(signals, robot, EstimateOptions(), [])
    state = reconstruct_state(signals, robot, contact)
    swing = reference_acceleration(signals).acceleration
    kwargs = {"stance_only": stance_only}
    one = estimate_forces(robot, state, contact, swing, workers=1, **kwargs)
    three = estimate_forces(robot, state, contact, swing, workers=3, **kwargs)
    for name in ("total_force_world", "total_moment_world", "split_force_world", "observable"):
        assert np.array_equal(
            getattr(one, name), getattr(three, name), equal_nan=name != "observable"
        )
    assert np.array_equal(one.contact_force_world, three.contact_force_world, equal_nan=True)


@pytest.mark.parametrize("stance_only", [False, True])
def test_previous_estimate_solved_again_where_contact_changed(robot, stance_only) -> None:
    """An estimate updated from one with another contact state equals a fresh one: the
    samples whose contact changed (a foot lifted, a foot added, all lifted) are solved
    again, the others keep their forces, and the arrays are the previous estimate's."""
    rng = np.random.default_rng(7)
    state, contact, _, _ = kkt_samples(robot, rng, 60)
    swing = rng.standard_normal((60, len(robot.joint_names)))
    other = contact.copy()
    other[5:15, 0] = ~other[5:15, 0]  # one foot changed
    other[20:25] = False  # flight
    other[30:33] = True  # every foot down
    kwargs = {"stance_only": stance_only}
    first = estimate_forces(robot, state, contact, swing, **kwargs)
    total, before = first.total_force_world, first.total_force_world.copy()
    fresh = estimate_forces(robot, state, other, swing, **kwargs)
    updated = estimate_forces(robot, state, other, swing, previous=first, **kwargs)
    assert updated.total_force_world is total
    assert np.array_equal(updated.contact, other)
    for name in ("total_force_world", "total_moment_world", "split_force_world", "observable"):
        np.testing.assert_allclose(getattr(updated, name), getattr(fresh, name), atol=1e-9)
    np.testing.assert_allclose(updated.contact_force_world, fresh.contact_force_world, atol=1e-9)
    for name in ("generalized_force", "fit_residual", "total_observable"):
        np.testing.assert_allclose(
            updated.metadata["diagnostics"][name], fresh.metadata["diagnostics"][name], atol=1e-9
        )
    assert np.abs(fresh.total_force_world[5:15] - before[5:15]).max() > 1e-3  # it did change
    assert np.array_equal(fresh.total_force_world[40:], before[40:])


def test_previous_estimate_of_another_length_is_an_error(tmp_path: Path) -> None:
    robot = planar_biped(tmp_path)
    state, contact, _, _ = kkt_samples(robot, np.random.default_rng(1), 10)
    swing = np.zeros((10, len(robot.joint_names)))
    first = estimate_forces(robot, state, contact, swing)
    short = make_state(state.q[:6], state.v[:6], state.a[:6], contact[:6])
    with pytest.raises(DataError, match="previous estimate has 10 samples"):
        estimate_forces(robot, short, contact[:6], swing[:6], previous=first)


def test_stance_joint_accelerations_equal_pinv(robot: RobotModel) -> None:
    """Eq. (3) from the compiled kernel equals ``-pinv(J_thetaC) (J_pC p'' + drift)`` per
    sample, with G = J_pC^T, on random states; straight knees included, which make a
    point-foot limb singular and are handed to the SVD fallback."""
    from cfest.estimate import constraint_consistent_acceleration, limb_blocks
    from cfest.oracle import stacked_contact_kinematics
    from cfest.stance_kernel import BlockTable, constraint_rows

    rng = np.random.default_rng(8)
    t, n, C = 60, robot.n_base, len(robot.contact_frames)
    q, v = random_states(robot, rng, t)
    knees = [i for i, name in enumerate(robot.joint_names) if "knee" in name or "KFE" in name]
    q[::3][:, robot.joint_idx_q[knees]] = 0.0  # every third sample: legs straight
    contact = rng.random((t, C)) < 0.6
    contact[~contact.any(axis=1), 0] = True
    a_base, swing = rng.standard_normal((t, n)), rng.standard_normal((t, len(robot.joint_names)))
    kin = contact_kinematics(robot, q, v)
    a, problems = constraint_consistent_acceleration(robot, kin, a_base, swing, contact)
    seen = 0
    for stance, idx, G in problems:
        for row, k in enumerate(idx):
            _, J, drift = stacked_contact_kinematics(robot, q[k], v[k], list(stance))
            swing_v, stance_v = joint_partition(robot, list(stance))
            want = np.zeros(robot.nv)
            want[:n], want[swing_v] = a_base[k], a[k, swing_v]
            want[stance_v] = -np.linalg.pinv(J[:, stance_v], rcond=1e-9) @ (
                J[:, :n] @ a_base[k] + drift
            )
            np.testing.assert_allclose(a[k], want, atol=1e-8 * max(1.0, np.abs(want).max()))
            np.testing.assert_allclose(G[row], J[:, :n].T, atol=1e-12)
            seen += 1
    assert seen == t
    one = np.zeros(t, dtype=np.int64)  # every sample as all-stance: the singular ones flagged
    table = BlockTable([limb_blocks(robot, range(C))])
    _, bad = constraint_rows(kin, np.zeros((t, robot.nv)), n, one, table)
    assert not bad[1::3].any()
    if not robot.contact_radius.any():  # a ball's ground point is off the straight leg's line
        assert bad[::3].all()


@pytest.mark.parametrize(
    ("given", "message"),
    [
        ({"method": "papers"}, r"method must be one of paper, torque, momentum, found 'papers'; did you mean 'paper'\?"),
        ({"swing_acc": "fuse"}, r"swing_acc must be one of reference, measured, fused, found 'fuse'; did you mean 'fused'\?"),
        ({"split": "minnorm"}, r"split must be one of min_norm, qp, found 'minnorm'; did you mean 'min_norm'\?"),
        ({"contact_source": "switches"}, r"contact_source must be one of auto, switch, detect, found 'switches'; did you mean 'switch'\?"),
    ],
)  # fmt: skip
def test_estimate_options_refuse_what_would_run_as_another_choice(given, message) -> None:
    """A misspelt option fails where it is made: run_estimate would have taken its else branch
    (a mistyped method ran the momentum baseline, a mistyped swing_acc the references)."""
    from cfest.pipeline import EstimateOptions

    with pytest.raises(UsageError, match=f"^{message}$"):
        EstimateOptions(**given)


def test_estimate_options_take_a_list_or_a_string_of_contacts() -> None:
    """A string is one contact, not one per letter (which --contacts then refused as 'l')."""
    from cfest.pipeline import EstimateOptions

    assert EstimateOptions(contacts=["left", "right"]).contacts == ("left", "right")
    assert EstimateOptions(contacts="left_foot").contacts == ("left_foot",)
    assert EstimateOptions().contacts is None
