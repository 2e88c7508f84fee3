"""Tests of the robot config parser: typed records and one clear message per mistake."""

from __future__ import annotations

from pathlib import Path

import pytest

from cfest.config import load_config, parse_config
from cfest.errors import ConfigError

URDF = """<robot name="r"><link name="base"/></robot>"""


def _config(**overrides: object) -> dict:
    data: dict = {
        "name": "r",
        "urdf": "r.urdf",
        "base": {"kind": "free_flyer", "link": "base"},
        "contacts": [{"name": "foot", "frame": "foot", "geometry": "ball", "radius": 0.02}],
        "imu": {"xyz": [0.1, 0, 0]},
        "topics": {"joint_states": "/joint_states", "imu": "/imu"},
    }
    data.update(overrides)
    return data


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    (tmp_path / "r.urdf").write_text(URDF)
    return tmp_path


def test_parses_typed_records(folder: Path) -> None:
    """A valid config becomes typed records with resolved paths and defaults."""
    cfg = parse_config(_config(), folder / "robot.toml")
    assert cfg.urdf == (folder / "r.urdf").resolve()
    assert cfg.base.kind == "free_flyer"
    assert cfg.contacts[0].radius == 0.02
    assert cfg.imu.xyz == (0.1, 0.0, 0.0)
    assert cfg.windows.touchdown_s == 0.020
    assert cfg.time_source == "header"
    assert cfg.ignore_joints == ()
    assert parse_config(_config(ignore_joints=["head"]), folder / "r.toml").ignore_joints == (
        "head",
    )


def test_bundled_biped_config_loads() -> None:
    """The bundled planar biped's config parses and names its two feet."""
    cfg = load_config(Path(__file__).parents[1] / "robots" / "planar_biped")
    assert cfg.base.joints == ("base_x", "base_z")
    assert cfg.contact_names == ("left_foot", "right_foot")
    assert [s.contact for s in cfg.force_sensors] == ["left_foot", "right_foot"]


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"nmae": "x"}, r"unknown key 'nmae'; did you mean 'name'\?"),
        ({"base": {"kind": "free_flyer", "link": "base", "lnik": 1}}, r"unknown key 'base.lnik'"),
        (
            {"base": {"kind": "freeflyer", "link": "base"}},
            r"base.kind' must be one of .*did you mean 'free_flyer'",
        ),
        ({"base": {"kind": "planar", "link": "base"}}, r"needs base.joints"),
        ({"urdf": 3}, r"key 'urdf' must be str, found int 3"),
        ({"urdf": "missing.urdf"}, r"missing.urdf', which does not exist"),
        ({"contacts": []}, r"at least one contact"),
        ({"contacts": [{"name": "f", "frame": "f", "geometry": "ball"}]}, r"radius must be > 0"),
        ({"topics": {"imu": "/imu"}}, r"missing required key 'topics.joint_states'"),
        ({"imu": {"xyz": [0, 0]}}, r"imu.xyz' must be 3 numbers"),
        ({"time_source": "stamp"}, r"time_source' must be one of header, log"),
        (
            {"topics": {"joint_states": "/j", "contact_switches": {"fot": "/c"}}},
            r"names contact 'fot'.*did you mean 'foot'",
        ),
        (
            {"force_sensors": [{"contact": "foot"}]},
            r"missing required key 'force_sensors\[0\].topic'",
        ),
        ({"windows": {"touchdown_s": "20ms"}}, r"windows.touchdown_s' must be float"),
        ({"ignore_joint": ["head"]}, r"unknown key 'ignore_joint'; did you mean 'ignore_joints'\?"),
        ({"ignore_joints": "head"}, r"key 'ignore_joints' must be list, found str"),
        ({"ignore_joints": ["head", 3]}, r"key 'ignore_joints' must be a list of strings"),
    ],
)
def test_mistakes_name_the_key(folder: Path, overrides: dict, message: str) -> None:
    """Each config mistake raises ConfigError naming the key and what was expected."""
    with pytest.raises(ConfigError, match=message):
        parse_config(_config(**overrides), folder / "robot.toml")


def test_not_toml(tmp_path: Path) -> None:
    """A file that is not TOML is reported with its path."""
    path = tmp_path / "robot.toml"
    path.write_text("name = [unclosed\n")
    with pytest.raises(ConfigError, match=r"robot.toml: not valid TOML"):
        load_config(path)


def test_saved_by_a_windows_editor(tmp_path: Path) -> None:
    """A byte-order mark and CRLF line ends, as Notepad saves, read like the bundled config
    (the mark was 'not valid TOML: Invalid statement (at line 1, column 1)')."""
    bundled = Path(__file__).parents[1] / "robots" / "planar_biped"
    for name in ("robot.toml", "planar_biped.urdf"):
        (tmp_path / name).write_bytes((bundled / name).read_bytes())
    text = (bundled / "robot.toml").read_text()
    (tmp_path / "robot.toml").write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    assert load_config(tmp_path).topics == load_config(bundled).topics


def test_missing_file(tmp_path: Path) -> None:
    """A config path that does not exist says so."""
    with pytest.raises(ConfigError, match=r"does not exist; expected a robot.toml"):
        load_config(tmp_path / "nope")
