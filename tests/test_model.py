"""Tests of the robot model: base handling, joint order, rolling contact kinematics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cfest.config import load_config, parse_config
from cfest.errors import ConfigError, ModelMismatch
from cfest.model import contact_point_kinematics, load_model

ROBOTS = Path(pin.__file__).parents[4] / "share" / "example-robot-data" / "robots"
SOLO12 = ROBOTS / "solo_description" / "robots" / "solo12.urdf"
FEET = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")


def solo_config(tmp_path: Path, radius: float = 0.0, **base: object) -> dict:
    return {
        "name": "solo12",
        "urdf": str(SOLO12),
        "base": {"kind": "free_flyer", "link": "base_link", **base},
        "contacts": [
            {
                "name": f.lower(),
                "frame": f,
                "geometry": "ball" if radius else "point",
                "radius": radius,
            }
            for f in FEET
        ],
        "imu": {"xyz": [0.1, 0.0, 0.02]},
        "topics": {"joint_states": "/joint_states", "imu": "/imu"},
    }


def test_free_flyer_model(tmp_path: Path) -> None:
    """A free-flyer base gives n = 6, nq_base = 7 and the twelve actuated joints."""
    robot = load_model(parse_config(solo_config(tmp_path), tmp_path / "robot.toml"))
    assert (robot.n_base, robot.nq_base, robot.nv) == (6, 7, 18)
    assert len(robot.joint_names) == 12
    assert robot.joint_names[0] == "FL_HAA"
    assert 2.0 < robot.mass < 3.0
    assert [len(idx) for idx in robot.contact_joint_v] == [3, 3, 3, 3]
    np.testing.assert_array_equal(robot.contact_joint_v[0], [6, 7, 8])


def test_load_model_takes_a_config_path() -> None:
    """A robot.toml or its folder builds the same model as the parsed config."""
    folder = Path(__file__).parents[1] / "robots" / "planar_biped"
    parsed = load_model(load_config(folder))
    for given in (folder, str(folder / "robot.toml")):
        robot = load_model(given)
        assert robot.config == parsed.config
        assert robot.joint_names == parsed.joint_names
        assert robot.mass == pytest.approx(parsed.mass, rel=0, abs=0)
    with pytest.raises(ConfigError, match=r"robot config '.*nope' does not exist"):
        load_model(folder.parent / "nope")


def test_base_link_must_be_root(tmp_path: Path) -> None:
    """A free-flyer on a link that is not the URDF root is refused, naming the root."""
    with pytest.raises(ModelMismatch, match=r"not the URDF's root link.*'base_link'"):
        load_model(parse_config(solo_config(tmp_path, link="FL_FOOT"), tmp_path / "robot.toml"))


@pytest.mark.parametrize("kind", ["floating", "fixed"])
def test_urdf_with_a_world_link(tmp_path: Path, kind: str) -> None:
    """A URDF that hangs the base from a world link, by its own floating joint or a fixed one
    (as description packages for simulators do), gives the same free-flyer model."""
    text = SOLO12.read_text()
    at = text.index('<link name="base_link"')
    world = (
        f'<link name="world"/><joint name="world_to_base" type="{kind}">'
        '<parent link="world"/><child link="base_link"/></joint>\n'
    )
    urdf = tmp_path / "solo12_world.urdf"
    urdf.write_text(text[:at] + world + text[at:])
    plain = load_model(parse_config(solo_config(tmp_path), tmp_path / "robot.toml"))
    robot = load_model(
        parse_config({**solo_config(tmp_path), "urdf": str(urdf)}, tmp_path / "r.toml")
    )
    assert (robot.n_base, robot.nq_base, robot.nv, robot.nq) == (6, 7, 18, 19)
    assert robot.joint_names == plain.joint_names
    np.testing.assert_array_equal(robot.joint_idx_q, plain.joint_idx_q)
    assert robot.mass == pytest.approx(plain.mass, rel=1e-12)
    rng = np.random.default_rng(0)
    q, v, a = _random_state(plain, rng)
    np.testing.assert_allclose(
        pin.rnea(robot.model, robot.data(), q, v, a),
        pin.rnea(plain.model, plain.data(), q, v, a),
        rtol=1e-12, atol=1e-12,
    )  # fmt: skip


def test_missing_contact_frame(tmp_path: Path) -> None:
    """A contact frame the URDF lacks is named with the closest frame."""
    data = solo_config(tmp_path)
    data["contacts"][0]["frame"] = "FL_FOT"
    with pytest.raises(
        ModelMismatch, match=r"frame 'FL_FOT' is not in the URDF; did you mean 'FL_FOOT'"
    ):
        load_model(parse_config(data, tmp_path / "robot.toml"))


def test_urdf_that_does_not_parse(tmp_path: Path) -> None:
    """A URDF that is not XML is a ConfigError naming the file."""
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'>")
    data = solo_config(tmp_path)
    data["urdf"] = str(bad)
    with pytest.raises(ConfigError, match=r"bad.urdf' does not parse"):
        load_model(parse_config(data, tmp_path / "robot.toml"))


def _random_state(robot, rng):
    q = pin.randomConfiguration(robot.model, -np.ones(robot.nq), np.ones(robot.nq))
    return q, rng.normal(size=robot.nv), rng.normal(size=robot.nv)


def _point_velocity(robot, data, q, v, contact):
    pin.computeJointJacobians(robot.model, data, q)
    pin.forwardKinematics(robot.model, data, q, v, np.zeros(robot.nv))
    pin.updateFramePlacements(robot.model, data)
    return contact_point_kinematics(robot, data, contact)


@pytest.mark.parametrize("radius", [0.0, 0.02])
def test_contact_jacobian_is_the_material_point_velocity(tmp_path: Path, radius: float) -> None:
    """J v equals the velocity of the foot's material point at the ground contact."""
    robot = load_model(parse_config(solo_config(tmp_path, radius), tmp_path / "robot.toml"))
    data, rng = robot.data(), np.random.default_rng(1)
    for _ in range(5):
        q, v, _ = _random_state(robot, rng)
        point, jac, _ = _point_velocity(robot, data, q, v, 2)
        frame = robot.contact_frames[2]
        twist = pin.getFrameVelocity(robot.model, data, frame, pin.LOCAL_WORLD_ALIGNED)
        offset = point - data.oMf[frame].translation
        np.testing.assert_allclose(
            jac @ v, twist.linear + np.cross(twist.angular, offset), atol=1e-12
        )


@pytest.mark.parametrize("radius", [0.0, 0.02])
def test_contact_drift_is_the_time_derivative(tmp_path: Path, radius: float) -> None:
    """J a + drift is d/dt (J v) along q(t) = q0 + v t + a t^2 / 2, the offset d fixed in the world."""
    robot = load_model(parse_config(solo_config(tmp_path, radius), tmp_path / "robot.toml"))
    data, rng, h = robot.data(), np.random.default_rng(2), 1e-6
    for _ in range(5):
        q0, v0, a = _random_state(robot, rng)

        def point_rate(t: float, q0=q0, v0=v0, a=a) -> np.ndarray:
            q = pin.integrate(robot.model, q0, v0 * t + 0.5 * a * t * t)
            _, jac, _ = _point_velocity(robot, data, q, v0 + a * t, 1)
            return jac @ (v0 + a * t)

        _, jac, drift = _point_velocity(robot, data, q0, v0, 1)
        numeric = (point_rate(h) - point_rate(-h)) / (2 * h)
        # pin.integrate on SE(3) follows a body-frame screw; only the base's own
        # acceleration convention matters here, the joints move linearly.
        np.testing.assert_allclose(jac @ a + drift, numeric, atol=1e-5)
