"""Tests of cfest.packages and of robot.toml files naming their URDF by package:// URL."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from cfest.config import load_config, parse_config
from cfest.errors import ConfigError
from cfest.model import load_model
from cfest.packages import package_file
from cfest.sim.quadruped import quadruped_config, solo12_urdf

ROOT = Path(__file__).resolve().parents[1]
URDF = '<robot name="r"><link name="base"/></robot>'


@pytest.fixture
def no_ros(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    monkeypatch.delenv("ROS_PACKAGE_PATH", raising=False)
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    return monkeypatch


def _package(folder: Path, name: str) -> Path:
    folder.mkdir(parents=True)
    (folder / "package.xml").write_text(f"<package><name>{name}</name></package>")
    (folder / "urdf").mkdir()
    (folder / "urdf" / "r.urdf").write_text(URDF)
    return folder


def test_ros1_package_path_is_searched_below_each_entry(tmp_path: Path, no_ros) -> None:  # type: ignore[no-untyped-def]
    src = tmp_path / "ws" / "src"
    _package(src / "group" / "other_description", "other_description")
    wanted = _package(src / "group" / "r_description", "r_description")
    no_ros.setenv("ROS_PACKAGE_PATH", f"{tmp_path / 'missing'}:{src}")
    found, looked = package_file("package://r_description/urdf/r.urdf")
    assert found == wanted / "urdf" / "r.urdf" and looked[0] == wanted


def test_ament_prefix_path_share(tmp_path: Path, no_ros) -> None:  # type: ignore[no-untyped-def]
    wanted = _package(tmp_path / "install" / "share" / "r_description", "r_description")
    no_ros.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    assert package_file("package://r_description/urdf/r.urdf")[0] == wanted / "urdf" / "r.urdf"


def test_pip_installed_robot_packages(no_ros) -> None:  # type: ignore[no-untyped-def]
    """example-robot-data (a test dependency) installs its share folder for pip with cmeel."""
    url = "package://example-robot-data/robots/solo_description/robots/solo12.urdf"
    assert package_file(url)[0].resolve() == solo12_urdf()


def test_a_missing_package_or_file_is_named(tmp_path: Path, no_ros) -> None:  # type: ignore[no-untyped-def]
    (tmp_path / "robot.toml").write_text(
        'name = "r"\nurdf = "package://nowhere_description/urdf/r.urdf"\n'
        '[base]\nkind = "free_flyer"\nlink = "base"\n'
        '[[contacts]]\nname = "f"\nframe = "base"\n[topics]\njoint_states = "/j"\n'
    )
    with pytest.raises(
        ConfigError,
        match=r"robot\.toml: key 'urdf' names package 'nowhere_description', which is not "
        r"installed where cfest looks \(ROS_PACKAGE_PATH, AMENT_PREFIX_PATH, this Python's "
        r"share folders\): /",
    ):
        load_config(tmp_path)
    no_ros.setenv("AMENT_PREFIX_PATH", str(tmp_path / "install"))
    _package(tmp_path / "install" / "share" / "nowhere_description", "nowhere_description")
    assert load_config(tmp_path).urdf.name == "r.urdf"
    text = (tmp_path / "robot.toml").read_text().replace("urdf/r.urdf", "urdf/s.urdf")
    (tmp_path / "robot.toml").write_text(text)
    with pytest.raises(ConfigError, match=r"key 'urdf' names '.*nowhere_description/urdf/s\.urdf', which does not exist$"):  # fmt: skip
        load_config(tmp_path)
    with pytest.raises(ValueError, match=r"expected package://NAME/path/in/package"):
        package_file("package://only_a_name")


def test_bundled_solo12_config_is_the_simulators(no_ros) -> None:  # type: ignore[no-untyped-def]
    """robots/solo12 reads the MuJoCo quadruped's logs: the same URDF, feet, IMU, topics,
    force sensors and noise as the config the simulator writes with them."""
    bundled = load_config(ROOT / "robots" / "solo12")
    simulated = parse_config(
        quadruped_config(solo12_urdf(), noise="realistic"), ROOT / "robots" / "solo12" / "x.toml"
    )
    ignore = {"path"}
    for field in dataclasses.fields(bundled):
        if field.name not in ignore:
            assert getattr(bundled, field.name) == getattr(simulated, field.name), field.name
    robot = load_model(ROOT / "robots" / "solo12")
    assert (robot.nv, len(robot.joint_names), len(robot.contact_frames)) == (18, 12, 4)
