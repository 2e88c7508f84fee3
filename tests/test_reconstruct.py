"""Tests of cfest.reconstruct: joint and base motion against known trajectories."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cfest.config import parse_config
from cfest.errors import DataError, ModelMismatch, UsageError
from cfest.model import load_model
from cfest.reconstruct import MIN_SEGMENT_SAMPLES, reconstruct_state, same_filters
from cfest.signals import SignalSet

THIGH, SHANK, RADIUS = 0.25, 0.25, 0.03
HIP = {"left": (0.0, 0.1), "right": (0.0, -0.1)}  # hip x, y in the body frame
IMU_XYZ = (0.05, 0.0, 0.1)
STEP_17BIT = 2 * math.pi / 2**17


def _link(name: str, mass: float = 1.0) -> str:
    return (
        f'<link name="{name}"><inertial><origin xyz="0 0 0"/><mass value="{mass}"/>'
        '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
    )


def _joint(name: str, kind: str, parent: str, child: str, xyz: str, axis: str = "0 1 0") -> str:
    limit = '<limit lower="-10" upper="10" effort="100" velocity="100"/>' if kind != "fixed" else ""
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}"/><axis xyz="{axis}"/>{limit}</joint>'
    )


def planar_biped_urdf(base_revolute: bool = False) -> str:
    """A planar biped: prismatic x, z base, two 2-link legs with ball feet, an IMU."""
    parts = ['<robot name="tiny">', _link("world", 0.0), _link("slider", 0.1), _link("body", 10.0)]
    parts.append(_joint("base_x", "prismatic", "world", "slider", "0 0 0", "1 0 0"))
    kind = "revolute" if base_revolute else "prismatic"
    parts.append(_joint("base_z", kind, "slider", "body", "0 0 0", "0 0 1"))
    parts += [
        _link("imu", 0.0),
        _joint("imu_joint", "fixed", "body", "imu", " ".join(map(str, IMU_XYZ))),
    ]
    for side, (hx, hy) in HIP.items():
        parts += [_link(f"{side}_thigh"), _link(f"{side}_shank"), _link(f"{side}_foot", 0.1)]
        parts.append(_joint(f"{side}_hip", "revolute", "body", f"{side}_thigh", f"{hx} {hy} 0"))
        parts.append(
            _joint(f"{side}_knee", "revolute", f"{side}_thigh", f"{side}_shank", f"0 0 {-THIGH}")
        )
        parts.append(
            _joint(f"{side}_ankle", "fixed", f"{side}_shank", f"{side}_foot", f"0 0 {-SHANK}")
        )
    return "".join([*parts, "</robot>"])


def make_robot(tmp: Path, base_revolute: bool = False):
    (tmp / "tiny.urdf").write_text(planar_biped_urdf(base_revolute))
    contacts = [
        {"name": f"{s}_foot", "frame": f"{s}_foot", "geometry": "ball", "radius": RADIUS}
        for s in HIP
    ]
    data = {
        "name": "tiny",
        "urdf": "tiny.urdf",
        "base": {"kind": "planar", "link": "body", "joints": ["base_x", "base_z"]},
        "contacts": contacts,
        "imu": {"frame": "imu"},
        "topics": {"joint_states": "/joint_states", "imu": "/imu"},
        "filter": {"encoder_bits": 17},
    }
    return load_model(parse_config(data, tmp / "robot.toml"))


def _leg_ik(rel_x: np.ndarray, rel_z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hip and knee angles (about +y) that put the foot at (rel_x, rel_z) from the hip."""
    ux, uz = -rel_x, -rel_z
    c2 = (ux**2 + uz**2 - THIGH**2 - SHANK**2) / (2 * THIGH * SHANK)
    knee = -np.arccos(np.clip(c2, -1.0, 1.0))
    hip = np.arctan2(ux, uz) - np.arctan2(SHANK * np.sin(knee), THIGH + SHANK * np.cos(knee))
    return hip, knee


def _base(t: np.ndarray) -> np.ndarray:
    """(T, 2) base x, z: sums of sines."""
    x = 0.04 * np.sin(2 * np.pi * 1.3 * t) + 0.01 * np.sin(2 * np.pi * 4.1 * t + 1.0)
    z = 0.42 + 0.03 * np.sin(2 * np.pi * 2.0 * t) + 0.005 * np.sin(2 * np.pi * 7.0 * t)
    return np.stack([x, z], axis=1)


def _joint_angles(t: np.ndarray) -> np.ndarray:
    """(T, 4) hip, knee per leg that keep each ball rolling without slip on z = 0."""
    base = _base(t)
    angles = []
    for side, foot_x in (("left", 0.06), ("right", -0.06)):
        hip_x = base[:, 0] + HIP[side][0]
        pitch = np.zeros(len(t))
        for _ in range(8):  # the ball centre moves by r * (pitch change) as it rolls
            hip, knee = _leg_ik(foot_x + RADIUS * pitch - hip_x, RADIUS - base[:, 1])
            pitch = hip + knee
        angles += [hip, knee]
    return np.stack(angles, axis=1)


def synthetic_log(robot, duration: float = 4.0, rate: float = 1000.0, seed: int = 0) -> SignalSet:
    """Quantized encoders and a noisy IMU on the tiny biped, with truth."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * rate)) / rate
    h = 1e-5
    angles = _joint_angles(t)
    joint_velocity = (_joint_angles(t + h) - _joint_angles(t - h)) / (2 * h)
    base_v = (_base(t + h) - _base(t - h)) / (2 * h)
    base_a = (_base(t + h) - 2 * _base(t) + _base(t - h)) / h**2
    encoder = np.round(angles / STEP_17BIT) * STEP_17BIT
    specific_force = np.stack([base_a[:, 0], np.zeros(len(t)), base_a[:, 1] + 9.81], axis=1)
    order = [
        robot.joint_names.index(n) for n in ("left_hip", "left_knee", "right_hip", "right_knee")
    ]
    perm = np.argsort(order)
    zeros = np.zeros((len(t), 1))
    return SignalSet(
        stamp_ns=(t * 1e9).astype(np.int64),
        joint_names=robot.joint_names,
        contact_names=robot.config.contact_names,
        joint_position=encoder[:, perm],
        imu_angular_velocity=rng.normal(0.0, 0.002, (len(t), 3)),
        imu_linear_acceleration=specific_force + rng.normal(0.0, 0.02, (len(t), 3)),
        truth={
            "joint_position": angles[:, perm],
            "joint_velocity": joint_velocity[:, perm],
            "base_linear_velocity": np.hstack([base_v[:, :1], zeros, base_v[:, 1:]]),
            "base_linear_acceleration": np.hstack([base_a[:, :1], zeros, base_a[:, 1:]]),
            "base_position": np.hstack([_base(t)[:, :1], zeros, _base(t)[:, 1:]]),
        },
    )


def _flight_contact(n: int, rate: float = 1000.0) -> np.ndarray:
    """Both feet down, except a 'flight' from 1.5 s to 1.8 s (the odometry is not used)."""
    contact = np.ones((n, 2), dtype=bool)
    contact[int(1.5 * rate) : int(1.8 * rate)] = False
    return contact


def _rmse(a: np.ndarray, b: np.ndarray, keep: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a[keep] - b[keep]) ** 2)))


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    robot = make_robot(tmp_path_factory.mktemp("tiny"))
    signals = synthetic_log(robot)
    contact = _flight_contact(len(signals))
    return robot, signals, contact, reconstruct_state(signals, robot, contact)


def test_synthetic_kinematics_are_consistent(tiny):
    """The synthetic ball feet roll without slip: the stance constraint velocity is ~0."""
    robot, signals, _, _ = tiny
    from cfest.model import contact_point_kinematics

    data = robot.data()
    k = 1234
    q = robot.configuration(
        signals.truth["base_position"][k : k + 1, [0, 2]],
        signals.truth["joint_position"][k : k + 1],
    )[0]
    v = robot.velocity(
        signals.truth["base_linear_velocity"][k : k + 1, [0, 2]],
        signals.truth["joint_velocity"][k : k + 1],
    )[0]
    pin.computeJointJacobians(robot.model, data, q)
    pin.forwardKinematics(robot.model, data, q, v, np.zeros(robot.nv))
    pin.updateFramePlacements(robot.model, data)
    for c in range(2):
        point, jac, _ = contact_point_kinematics(robot, data, c)
        assert abs(point[2]) < 1e-9
        assert np.linalg.norm(jac @ v) < 1e-6


def test_planar_biped_joint_and_base_velocity(tiny):
    """Smoothed joint velocity RMSE <= 0.015 rad/s and base velocity <= 1 cm/s (17-bit encoders)."""
    robot, signals, contact, state = tiny
    keep = np.ones(len(signals), dtype=bool)
    joint_v = state.v[:, robot.joint_idx_v]
    assert _rmse(joint_v, signals.truth["joint_velocity"], keep) <= 0.015
    base_v = signals.truth["base_linear_velocity"]
    assert _rmse(state.base_linear_velocity_world, base_v, keep) <= 0.01
    assert _rmse(state.v[:, :2], base_v[:, [0, 2]], keep) <= 0.01
    flight = ~contact.any(axis=1)
    assert (
        _rmse(state.base_linear_velocity_world, base_v, flight) <= 0.01
    )  # the accelerometer alone
    base_a = signals.truth["base_linear_acceleration"]
    assert _rmse(state.a[:, :2], base_a[:, [0, 2]], keep) <= 0.05
    assert np.allclose(state.base_linear_acceleration_world[:, 1], 0.0)


def test_planar_base_position_is_anchored(tiny):
    """Base x starts at 0, the height puts the stance ball bottoms at z = 0 (within 1 cm)."""
    _, signals, _, state = tiny
    assert state.q[0, 0] == 0.0
    truth_z = signals.truth["base_position"][:, 2]
    assert np.sqrt(np.mean((state.q[:, 1] - truth_z) ** 2)) < 0.01


def test_state_metadata_and_std(tiny):
    """The state records the noise figures and mode, and stds where filters give them."""
    _, _, _, state = tiny
    assert state.metadata["causal"] is False
    assert state.metadata["noise"]["joint_position"] == pytest.approx(STEP_17BIT / math.sqrt(12))
    assert state.v_std is not None and np.all(state.v_std > 0)
    assert state.v_std[2000, 2] < 0.02  # a joint's velocity std [rad/s]
    np.testing.assert_array_equal(state.segments, [[0, len(state)]])


def test_causal_is_worse_than_smoothed(tiny):
    """The forward filter alone lags: its joint velocity error exceeds the smoother's."""
    robot, signals, contact, smoothed = tiny
    causal = reconstruct_state(signals, robot, contact, causal=True)
    keep = np.ones(len(signals), dtype=bool)
    truth = signals.truth["joint_velocity"]
    err_c = _rmse(causal.v[:, robot.joint_idx_v], truth, keep)
    err_s = _rmse(smoothed.v[:, robot.joint_idx_v], truth, keep)
    assert err_c > 2 * err_s
    assert causal.metadata["causal"] is True


def test_segments_are_filtered_apart(tiny):
    """Each segment is filtered alone; a too-short one is skipped, NaN, and noted."""
    robot, signals, contact, _ = tiny
    from dataclasses import replace

    segs = np.array([[0, 2000], [2000, 2000 + MIN_SEGMENT_SAMPLES - 1], [2200, 4000]])
    state = reconstruct_state(replace(signals, segments=segs), robot, contact)
    np.testing.assert_array_equal(state.segments, [[0, 2000], [2200, 4000]])
    assert state.metadata["skipped_segments"] == [[2000, 2000 + MIN_SEGMENT_SAMPLES - 1]]
    assert np.all(np.isnan(state.v[2000:2200])) and np.all(np.isfinite(state.v[2200:]))
    with pytest.raises(DataError, match="no segment has 100 samples"):
        reconstruct_state(replace(signals, segments=np.array([[0, 50], [50, 99]])), robot, contact)


def test_bad_inputs_are_refused(tiny):
    """NaN samples, a missing accelerometer and a wrong contact shape raise DataError."""
    robot, signals, contact, _ = tiny
    from dataclasses import replace

    pos = signals.joint_position.copy()
    pos[17, 1] = np.nan
    with pytest.raises(
        DataError, match=r"signal 'joint_position' has 1 non-finite samples \(first at sample 17\)"
    ):
        reconstruct_state(replace(signals, joint_position=pos), robot, contact)
    with pytest.raises(DataError, match=r"needs the IMU.*imu_linear_acceleration"):
        reconstruct_state(replace(signals, imu_linear_acceleration=None), robot, contact)
    with pytest.raises(DataError, match=r"contact has shape \(4000, 1\), expected \(4000, 2\)"):
        reconstruct_state(signals, robot, contact[:, :1])


def test_a_mistyped_choice_is_refused(tiny):
    """A misspelt model or convention is an error, not silently the other choice."""
    robot, signals, contact, _ = tiny
    with pytest.raises(
        UsageError,
        match=r"^joint_model must be one of constant_acceleration, constant_jerk, found "
        r"'constant_jerks'; did you mean 'constant_jerk'\?$",
    ):
        reconstruct_state(signals, robot, contact, joint_model="constant_jerks")
    with pytest.raises(
        UsageError,
        match=r"^velocity_convention must be one of instant, interval, found 'intervals';",
    ):
        reconstruct_state(signals, robot, contact, velocity_convention="intervals")


def test_rotating_planar_base_is_refused(tmp_path):
    """A non-free-flyer base with a revolute joint is refused naming the joint."""
    robot = make_robot(tmp_path, base_revolute=True)
    signals = synthetic_log(robot, duration=0.5)
    with pytest.raises(ModelMismatch, match="base joint 'base_z' is JointModelRZ"):
        reconstruct_state(signals, robot, np.ones((len(signals), 2), dtype=bool))


def test_noise_overrides(tiny):
    """Explicit noise figures override the config's, and land in the metadata."""
    robot, signals, contact, _ = tiny
    state = reconstruct_state(
        signals, robot, contact, joint_position_noise=1e-4, joint_jerk_noise=300.0
    )
    assert state.metadata["noise"]["joint_position"] == 1e-4
    assert state.metadata["noise"]["joint_jerk"] == 300.0


# --- free-flyer (Solo-12) -------------------------------------------------------------

SOLO12 = (
    Path(pin.__file__).parents[4]
    / "share"
    / "example-robot-data"
    / "robots"
    / "solo_description"
    / "robots"
    / "solo12.urdf"
)
SOLO_FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
SOLO_IMU = {"xyz": [0.1, -0.03, 0.02], "rpy": [0.1, -0.2, 0.3]}


@pytest.fixture(scope="module")
def solo(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("solo")
    data = {
        "name": "solo12",
        "urdf": str(SOLO12),
        "base": {"kind": "free_flyer", "link": "base_link"},
        "contacts": [
            {"name": f.lower(), "frame": f, "geometry": "ball", "radius": 0.02} for f in SOLO_FEET
        ],
        "imu": SOLO_IMU,
        "topics": {"joint_states": "/joint_states", "imu": "/imu"},
    }
    return load_model(parse_config(data, tmp / "robot.toml"))


def _random_state(robot, rng):
    q = pin.neutral(robot.model)
    q[:3] = rng.normal(0, 0.3, 3)
    q[3:7] = pin.Quaternion(pin.exp3(rng.normal(0, 0.5, 3))).coeffs()
    q[7:] += rng.normal(0, 0.3, robot.nv - 6)
    return q, rng.normal(0, 1.0, robot.nv), rng.normal(0, 3.0, robot.nv)


def test_free_flyer_leg_odometry(solo):
    """With a stance foot fixed (rolling ball), odometry recovers the world base velocity."""
    from cfest.base_motion import base_geometry
    from cfest.leg_odometry import leg_odometry
    from cfest.model import contact_point_kinematics

    rng = np.random.default_rng(3)
    q, v, _ = _random_state(solo, rng)
    data = solo.data()
    pin.computeJointJacobians(solo.model, data, q)
    pin.updateFramePlacements(solo.model, data)
    _, jac, _ = contact_point_kinematics(solo, data, 1)
    leg = solo.contact_joint_v[1]
    other = np.setdiff1d(np.arange(solo.nv), leg)
    v[leg] = np.linalg.solve(jac[:, leg], -jac[:, other] @ v[other])  # foot point at rest
    rotation = pin.Quaternion(q[3:7]).matrix()
    usable = np.array([[False, True, False, False]])
    odo = leg_odometry(
        solo, base_geometry(solo), q[None, 7:], v[None, 6:], rotation[None], v[None, 3:6], usable
    )
    np.testing.assert_allclose(odo.velocity[0], rotation @ v[:3], atol=1e-10)


def test_leg_odometry_reuse_equals_computing_every_sample(solo, monkeypatch):
    """Given an earlier call's odometry, only the samples whose usable contacts changed
    are computed, and the result is exactly that of computing them all."""
    import cfest.leg_odometry as lo
    from cfest.base_motion import base_geometry

    rng = np.random.default_rng(12)
    t = 3000
    states = [_random_state(solo, rng) for _ in range(t)]
    q = np.array([s[0] for s in states])
    v = np.array([s[1] for s in states])
    rotation = np.array([pin.Quaternion(x[3:7]).matrix() for x in q])
    before = rng.random((t, 4)) < 0.5
    after = before.copy()
    after[rng.choice(t, 40, replace=False), 2] ^= True  # 40 samples change one foot
    args = (solo, base_geometry(solo), q[:, 7:], v[:, 6:], rotation, v[:, 3:6])
    first = lo.leg_odometry(*args, before)
    fresh = lo.leg_odometry(*args, after)
    computed = []
    ground_points = lo._ground_points
    monkeypatch.setattr(
        lo, "_ground_points", lambda *a: computed.append(len(a[2])) or ground_points(*a)
    )
    reused = lo.leg_odometry(*args, after, reuse=(before, first))
    assert 0 < sum(computed) <= 40
    for name in ("velocity", "count", "contact_height"):
        np.testing.assert_array_equal(getattr(reused, name), getattr(fresh, name), err_msg=name)
    assert not np.array_equal(fresh.velocity, first.velocity)


def _imu_reading(robot, q, v, a):
    """Gyro and specific force of the configured IMU, from pinocchio's kinematics."""
    data = robot.data()
    pin.forwardKinematics(robot.model, data, q, v, a)
    m_imu = robot.imu_placement
    v_imu = m_imu.actInv(data.v[1])
    a_imu = m_imu.actInv(data.a[1])
    classical = a_imu.linear + np.cross(v_imu.angular, v_imu.linear)
    rot_world_imu = (data.oMi[1] * m_imu).rotation
    return v_imu.angular, classical - rot_world_imu.T @ np.array([0.0, 0.0, -9.81]), data


def test_accelerometer_lever_arm(solo):
    """Specific force at an offset, rotated IMU maps to the base origin's world acceleration."""
    from cfest.base_motion import base_geometry, imu_to_base_acceleration

    rng = np.random.default_rng(4)
    q, v, a = _random_state(solo, rng)
    gyro, force, data = _imu_reading(solo, q, v, a)
    rotation = data.oMi[1].rotation
    geometry = base_geometry(solo)
    np.testing.assert_allclose(geometry.rotation_base_imu @ gyro, v[3:6], atol=1e-12)
    got = imu_to_base_acceleration(
        geometry, rotation[None], force[None], v[None, 3:6], a[None, 3:6]
    )
    expected = rotation @ (a[:3] + np.cross(v[3:6], v[:3]))  # classical, world
    np.testing.assert_allclose(got[0], expected, atol=1e-10)


def _flying_solo(robot, amplitude=0.05, duration=3.0, rate=1000.0):
    """A Solo-12 tumbling gently in the air: base pose truth and IMU readings."""
    t = np.arange(int(duration * rate)) / rate
    w = 2 * np.pi * np.array([0.5, 0.8, 0.3])

    def pose(tt):
        pos = amplitude * (1 - np.cos(w * tt[:, None]))
        rotvec = 0.3 * np.sin(w[::-1] * tt[:, None])
        return pos, Rotation.from_rotvec(rotvec).as_matrix()

    from scipy.spatial.transform import Rotation

    h = 1e-5
    pos, rot = pose(t)
    (pp, rp), (pm, rm) = pose(t + h), pose(t - h)
    vel = (pp - pm) / (2 * h)
    acc = (pp - 2 * pos + pm) / h**2
    skew = np.einsum("tji,tjk->tik", rot, (rp - rm) / (2 * h))  # R^T R_dot
    omega = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
    omega_dot = np.gradient(omega, 1 / rate, axis=0)
    return t, pos, rot, vel, acc, omega, omega_dot


@pytest.mark.parametrize("with_quaternion", [True, False])
def test_free_flyer_in_flight(solo, with_quaternion):
    """In flight: angular motion from the gyro, linear motion from the accelerometer,
    and pinocchio's spatial base acceleration a[:, :3] = R^T x_ddot - omega x v_lin."""
    from scipy.spatial.transform import Rotation

    from cfest.base_motion import base_geometry

    rng = np.random.default_rng(5)
    # Mahony's tilt reference is the specific force: keep the linear acceleration small.
    amplitude = 0.05 if with_quaternion else 0.005
    t, _, rot, vel, acc, omega, omega_dot = _flying_solo(solo, amplitude)
    geo = base_geometry(solo)
    r_bi, r = geo.rotation_base_imu, geo.imu_in_base
    lever = np.cross(omega_dot, r) + np.cross(omega, np.cross(omega, r))
    acc_imu_base = np.einsum("tji,tj->ti", rot, acc + np.array([0.0, 0.0, 9.81])) + lever
    joints = np.tile(pin.neutral(solo.model)[7:], (len(t), 1))
    joints = np.round(joints / STEP_17BIT) * STEP_17BIT
    signals = SignalSet(
        stamp_ns=(t * 1e9).astype(np.int64),
        joint_names=solo.joint_names,
        contact_names=solo.config.contact_names,
        joint_position=joints,
        imu_orientation=Rotation.from_matrix(rot @ r_bi).as_quat() if with_quaternion else None,
        imu_angular_velocity=omega @ r_bi + rng.normal(0, 0.002, omega.shape),
        imu_linear_acceleration=acc_imu_base @ r_bi + rng.normal(0, 0.02, acc.shape),
    )
    state = reconstruct_state(signals, solo, np.zeros((len(t), 4), dtype=bool))
    inner = slice(50, -50)
    assert np.sqrt(np.mean((state.v[inner, 3:6] - omega[inner]) ** 2)) < 0.003
    assert np.sqrt(np.mean((state.a[inner, 3:6] - omega_dot[inner]) ** 2)) < 0.3
    if with_quaternion:
        np.testing.assert_allclose(
            state.base_linear_acceleration_world[inner], acc[inner], atol=0.1
        )
        assert np.sqrt(np.mean((state.base_linear_velocity_world - vel) ** 2)) < 0.01
        v_lin = np.einsum("tji,tj->ti", rot, vel)
        spatial = np.einsum("tji,tj->ti", rot, acc) - np.cross(omega, v_lin)
        np.testing.assert_allclose(state.a[inner, :3], spatial[inner], atol=0.1)
        np.testing.assert_allclose(state.q[:, 3:7], Rotation.from_matrix(rot).as_quat(), atol=1e-9)
    else:
        # Tilt from the accelerometer (Mahony): roll and pitch, not yaw.
        up_err = np.arccos(np.clip(np.einsum("ti,ti->t", _up(state.q[:, 3:7]), rot[:, 2]), -1, 1))
        assert np.degrees(up_err[1000:]).max() < 1.5
        assert "yaw drifts" in " ".join(state.metadata["base"])


def _up(quat_xyzw: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(quat_xyzw).as_matrix()[:, 2]


def test_gyro_bias_from_stationary_stretch(solo):
    """Standing still on four feet, the gyro bias is estimated and removed."""
    t = np.arange(1000) / 1000.0
    rng = np.random.default_rng(6)
    bias = np.array([0.01, -0.02, 0.005])
    joints = np.tile(pin.neutral(solo.model)[7:], (len(t), 1))
    f = np.tile([0.0, 0.0, 9.81], (len(t), 1)) @ solo.imu_placement.rotation
    signals = SignalSet(
        stamp_ns=(t * 1e9).astype(np.int64),
        joint_names=solo.joint_names,
        contact_names=solo.config.contact_names,
        joint_position=joints,
        imu_angular_velocity=bias + rng.normal(0, 0.002, (len(t), 3)),
        imu_linear_acceleration=f + rng.normal(0, 0.02, (len(t), 3)),
    )
    state = reconstruct_state(signals, solo, np.ones((len(t), 4), dtype=bool))
    assert np.abs(state.v[:, 3:6].mean(axis=0)).max() < 3e-4
    assert np.sqrt(np.mean(state.v[:, 3:6] ** 2)) < 2e-3
    assert "gyro bias from stationary samples" in state.metadata["base"]


# --- the bundled biped, against the simulator's truth ---------------------------------

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def biped_jog(tmp_path_factory):
    """A 10 s realistic-noise jog of the bundled biped, aligned, and its robot model."""
    align = pytest.importorskip("cfest.align")
    from cfest.config import load_config
    from cfest.logs.records import RawLog, TopicInfo
    from cfest.sim import biped_model
    from cfest.sim.simulate import simulate

    folder = REPO / "robots" / "planar_biped"
    if not (folder / "planar_biped.urdf").is_file():  # the URDF ships with the robot folder
        tmp = tmp_path_factory.mktemp("biped")
        (tmp / "robot.toml").write_text((folder / "robot.toml").read_text())
        (tmp / "planar_biped.urdf").write_text(biped_model.urdf_text())
        folder = tmp
    config = load_config(folder)
    robot = load_model(config)
    streams = simulate(speed=0.5, duration=10.0, seed=0, noise="realistic")
    topics = {s.topic: TopicInfo(s.topic, s.msgtype, len(s)) for s in streams}
    raw = RawLog(
        path=folder / "sim.mcap",
        format="mcap",
        topics=topics,
        streams={s.topic: s for s in streams},
    )
    signals = align.align(raw, config, robot.joint_names)
    # The simulator samples every 1 ms exactly but jitters the header stamps; the
    # aligner's timeline is those stamps, and resampling the exact-stamped truth onto
    # it would shift the truth by the jitter (a 50 us shift of a 1e4 rad/s^2 knee is
    # 0.5 rad/s). Sample k of the timeline is message k of every 1 ms topic here,
    # so the truth is taken message by message instead.
    raw_truth = {s.topic: s for s in streams}
    joints = raw_truth["/ground_truth/joint_states"]
    order = [joints.names.index(n) for n in robot.joint_names]
    truth = {
        "joint_velocity": joints.fields["velocity"][:, order],
        "base_linear_velocity": raw_truth["/ground_truth/base_twist"].fields["linear"],
        "base_linear_acceleration": raw_truth["/ground_truth/base_accel"].fields["linear"],
    }
    assert all(len(v) == len(signals) for v in truth.values())
    return robot, signals, truth


def _outside_touchdown(contact: np.ndarray, window: int = 20) -> np.ndarray:
    """(T,) samples not within `window` samples after any foot's touchdown."""
    keep = np.ones(len(contact), dtype=bool)
    for c in range(contact.shape[1]):
        for k in np.flatnonzero(contact[1:, c] & ~contact[:-1, c]) + 1:
            keep[k : k + window] = False
    return keep


def test_biped_jog_against_truth(biped_jog):
    """On the simulated jog (17-bit encoders, noisy biased IMU), outside 20 ms after each
    touchdown: joint velocity RMSE <= 0.015 rad/s, base velocity <= 1 cm/s.

    MuJoCo integrates semi-implicitly (q_k = q_{k-1} + dt v_k): its logged velocity
    is the mean over the preceding step, hence ``velocity_convention="interval"``.
    """
    robot, signals, truth = biped_jog
    contact = signals.contact_switch.astype(bool)
    # FilterConfig's 0.01 m/s odometry noise trusts the legs too much (measured
    # 6.8 mm/s base velocity RMSE against 1.1 mm/s with 0.1).
    state = reconstruct_state(
        signals, robot, contact, velocity_convention="interval", leg_odometry_noise=0.1
    )
    keep = _outside_touchdown(contact)
    joint_err = np.sqrt(
        np.mean((state.v[keep][:, robot.joint_idx_v] - truth["joint_velocity"][keep]) ** 2, axis=0)
    )
    base_err = np.sqrt(
        np.mean(
            (state.base_linear_velocity_world[keep] - truth["base_linear_velocity"][keep]) ** 2,
            axis=0,
        )
    )
    acc_err = np.sqrt(
        np.mean(
            (state.base_linear_acceleration_world[keep] - truth["base_linear_acceleration"][keep])
            ** 2,
            axis=0,
        )
    )
    assert np.all(base_err <= 0.01), base_err
    assert np.all(acc_err[[0, 2]] <= 0.1), acc_err
    assert np.all(joint_err <= 0.015), joint_err


@pytest.mark.parametrize("shift_touchdown", [False, True])
def test_recycled_state_equals_a_fresh_one(tiny, shift_touchdown):
    """reconstruct_state(recycle=...) gives exactly the fresh result, touchdowns kept or moved."""
    robot, signals, contact, _ = tiny
    first = reconstruct_state(signals, robot, contact)
    other = contact.copy()
    other[int(1.8 * 1000) : int(1.8 * 1000) + 7, 0] = False  # a later touchdown of one foot
    if not shift_touchdown:
        other = contact.copy()
        other[int(1.5 * 1000) - 9 : int(1.5 * 1000), 1] = False  # an earlier liftoff only
    fresh = reconstruct_state(signals, robot, other)
    recycled = reconstruct_state(signals, robot, other, recycle=first)
    assert recycled.q is first.q  # the arrays were reused
    names = ("q", "v", "a", "v_std", "a_std")
    for name in (*names, "base_linear_velocity_world", "base_linear_acceleration_world"):
        assert np.array_equal(getattr(recycled, name), getattr(fresh, name), equal_nan=True), name
    assert recycled.metadata == fresh.metadata
    assert not np.array_equal(fresh.v, reconstruct_state(signals, robot, contact).v)


def test_mismatched_recycle_is_ignored(tiny):
    """A state made with other noise settings is not reused."""
    robot, signals, contact, _ = tiny
    first = reconstruct_state(signals, robot, contact, accel_noise=0.5)
    again = reconstruct_state(signals, robot, contact, recycle=first)
    assert again.q is not first.q
    assert np.array_equal(again.v, reconstruct_state(signals, robot, contact).v)


def test_same_filters_only_where_touchdowns_and_still_phases_agree(tiny, solo):
    """A moved liftoff sets up the same filters; a moved touchdown does not, nor, for a
    free-flying base, another sample with every foot down."""
    robot, signals, contact, _ = tiny
    state = reconstruct_state(signals, robot, contact)
    assert same_filters(state, robot, contact)
    later_liftoff = contact.copy()
    later_liftoff[1500:1509, 1] = False  # an earlier liftoff only
    assert same_filters(state, robot, later_liftoff)
    later_touchdown = contact.copy()
    later_touchdown[1800:1807] = False  # both feet land later: the smoothers restart later
    assert not same_filters(state, robot, later_touchdown)
    assert not same_filters(state, robot, contact[:-1])

    from cfest.state import RobotState

    contact = _flight_contact(4000).repeat(2, axis=1)  # four feet, down but for a flight
    t = len(contact)
    state = RobotState(
        stamp_ns=np.arange(t) * 1_000_000,
        q=np.zeros((t, solo.nq)),
        v=np.zeros((t, solo.nv)),
        a=np.zeros((t, solo.nv)),
        contact=contact,
        base_linear_acceleration_world=np.zeros((t, 3)),
        base_linear_velocity_world=np.zeros((t, 3)),
    )
    fewer = contact.copy()
    fewer[1490:1500, 0] = False  # one foot lifts earlier: fewer samples with all four down
    assert not same_filters(state, solo, fewer)
    more = contact.copy()
    more[1500:1510, 1] = True  # one foot lifts later: all four down as before
    assert same_filters(state, solo, more)
