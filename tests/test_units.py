"""Tests of cfest.units: notes on signals that look like other units."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from cfest.model import load_model
from cfest.pipeline import EstimateOptions, read_signals
from cfest.signals import SignalSet
from cfest.units import unit_notes

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "sample_logs" / "jog_0.5ms_realistic.mcap"


@pytest.fixture(scope="module")
def jog() -> tuple[SignalSet, object]:
    robot = load_model(ROOT / "robots" / "planar_biped")
    return read_signals(SAMPLE, robot, EstimateOptions(), []), robot


def test_a_log_in_si_units_gets_no_note(jog) -> None:  # type: ignore[no-untyped-def]
    signals, robot = jog
    assert unit_notes(signals, robot) == []
    notes: list[str] = []
    read_signals(SAMPLE, robot, EstimateOptions(), notes)
    assert not any("units" in n or "deg" in n for n in notes)


def test_accelerations_in_g_or_without_gravity(jog) -> None:  # type: ignore[no-untyped-def]
    signals, robot = jog
    median = np.median(np.linalg.norm(signals.imu_linear_acceleration[::10], axis=1))
    assert 7.0 < median < 9.0  # the jog in m/s^2: below g, for the flight phases
    in_g = dataclasses.replace(
        signals, imu_linear_acceleration=signals.imu_linear_acceleration / 9.80665
    )
    (note,) = unit_notes(in_g, robot)
    assert note.startswith(
        f"topic '/imu/data': linear acceleration has median magnitude {median / 9.80665:.3g}; "
    )
    assert note.endswith("is it in g, or with gravity removed? The forces are wrong if so")
    bob = read_signals(
        ROOT / "sample_logs" / "bob_double_stance.mcap", robot, EstimateOptions(), []
    )
    assert unit_notes(bob, robot) == []
    free = dataclasses.replace(
        bob, imu_linear_acceleration=bob.imu_linear_acceleration - [0, 0, 9.80665]
    )
    (note,) = unit_notes(free, robot)  # gravity removed: the planar body's axes are the world's
    median = np.median(np.linalg.norm(free.imu_linear_acceleration[::10], axis=1))
    assert median < 2.0 and f"median magnitude {median:.3g}; " in note


def test_angular_velocity_in_degrees_per_second(jog) -> None:  # type: ignore[no-untyped-def]
    signals, robot = jog  # the planar body does not turn: a sway of 3 rad/s peak is added
    t = signals.time_s[:, None]
    sway = 3.0 * np.sin(2 * np.pi * 1.5 * t) * np.array([[1.0, 0.5, 0.0]]) / np.sqrt(1.25)
    in_rad = dataclasses.replace(signals, imu_angular_velocity=sway)
    assert unit_notes(in_rad, robot) == []
    (note,) = unit_notes(dataclasses.replace(signals, imu_angular_velocity=np.degrees(sway)), robot)
    high = np.percentile(np.linalg.norm(np.degrees(sway)[::10], axis=1), 99)
    assert 170.0 < high < 172.0
    assert note == (
        f"topic '/imu/data': angular velocity reaches {high:.3g} (99th percentile); common "
        "gyroscopes stop at 35 rad/s (2000 deg/s): is it in deg/s?"
    )


def test_joint_positions_in_degrees(jog) -> None:  # type: ignore[no-untyped-def]
    signals, robot = jog
    in_deg = dataclasses.replace(signals, joint_position=np.degrees(signals.joint_position))
    notes = unit_notes(in_deg, robot)
    knee = in_deg.joint_position[::10, 1]
    outside = np.mean(np.abs(knee) > np.pi + 0.2)
    assert (
        f"joint 'left_knee': {outside:.0%} of its positions lie outside the URDF's limits [-3.14, 3.14] (extreme "
        in notes[1]
    )
    assert all(
        n.endswith("in degrees, or mapped to the wrong joint ([joint_map] in robot.toml)?")
        for n in notes
    )
    assert [n.split("'")[1] for n in notes] == [
        n
        for n in robot.joint_names
        if np.mean(np.abs(in_deg.joint_position[::10, robot.joint_names.index(n)]) > np.pi + 0.2)
        > 0.01
    ]
    assert len(notes) >= 2


def test_an_inertia_no_rigid_body_has(tmp_path: Path) -> None:
    """A principal moment above the sum of the other two (a CAD export's slip) is noted,
    naming the link; the bundled robots' inertias are not."""
    import re
    import shutil

    from cfest.units import inertia_notes

    for config in ("planar_biped", "solo12"):  # solo12's URDF: example-robot-data, a test extra
        assert inertia_notes(load_model(ROOT / "robots" / config)) == []
    folder = tmp_path / "robot"
    shutil.copytree(ROOT / "robots" / "planar_biped", folder)
    urdf = folder / "planar_biped.urdf"
    text = urdf.read_text()
    at = re.compile(r'ixx="[^"]+"').search(text, text.index('<link name="left_shank"'))
    urdf.write_text(text[: at.start()] + 'ixx="0.5"' + text[at.end() :])
    notes = inertia_notes(load_model(folder))
    assert len(notes) == 1
    assert notes[0].startswith("URDF: the inertia of link 'left_shank' (with what is fixed to it)")
    assert "which no rigid body has" in notes[0]


def test_an_imu_mounted_otherwise_than_configured(jog) -> None:  # type: ignore[no-untyped-def]
    """An IMU upside down, or turned on its side, against the config: its mean specific force
    points away from the base's up, and the note gives the angle."""
    signals, robot = jog
    acc = signals.imu_linear_acceleration
    flipped = dataclasses.replace(signals, imu_linear_acceleration=acc * [1.0, -1.0, -1.0])
    (note,) = unit_notes(flipped, robot)
    assert note.startswith("topic '/imu/data': its mean specific force points 180 deg from")
    assert note.endswith("is the IMU's mounting right ([imu] frame, xyz and rpy in robot.toml)?")
    side = dataclasses.replace(signals, imu_linear_acceleration=acc[:, [0, 2, 1]] * [1, -1, 1])
    (note,) = unit_notes(side, robot)
    assert "points 90 deg from the base's up (base-frame direction " in note
    tilted = np.radians(30.0)  # a slope, or a lean: within what a mostly upright robot shows
    turn = np.array(
        [[1, 0, 0], [0, np.cos(tilted), -np.sin(tilted)], [0, np.sin(tilted), np.cos(tilted)]]
    )
    assert (
        unit_notes(dataclasses.replace(signals, imu_linear_acceleration=acc @ turn.T), robot) == []
    )
