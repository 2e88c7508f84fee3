"""Tests of the Rerun recording: written, read back, and checked against the estimate."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

from cfest import recording, recording_series
from cfest.config import load_config, parse_config
from cfest.errors import DataError, OutputError, UsageError
from cfest.forces import ForceEstimate
from cfest.model import RobotModel, load_model
from cfest.pipeline import EstimateResult
from cfest.recording import viewer_command, write_recording
from cfest.signals import SignalSet
from cfest.state import RobotState

T = 300
DT_NS = 1_000_000
T0_NS = 1_700_000_000_123_456_789

URDF = """<?xml version="1.0"?>
<robot name="tiny_biped">
  <link name="world"/>
  <link name="slider"><inertial><mass value="0.001"/>
    <inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="body">
    <inertial><mass value="8"/>
      <inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><box size="0.3 0.2 0.1"/></geometry></visual>
    <collision><geometry><box size="0.3 0.2 0.1"/></geometry></collision>
  </link>
  <link name="imu"/>
  <joint name="base_x" type="prismatic"><parent link="world"/><child link="slider"/>
    <axis xyz="1 0 0"/><limit lower="-100" upper="100" effort="0" velocity="10"/></joint>
  <joint name="base_z" type="prismatic"><parent link="slider"/><child link="body"/>
    <axis xyz="0 0 1"/><limit lower="-100" upper="100" effort="0" velocity="10"/></joint>
  <joint name="imu_joint" type="fixed"><parent link="body"/><child link="imu"/></joint>
  {legs}
</robot>
"""

LEG = """
  <link name="{s}_thigh"><inertial><origin xyz="0 0 -0.15"/><mass value="1"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 -0.15"/>
      <geometry><cylinder radius="0.02" length="0.3"/></geometry></visual></link>
  <link name="{s}_shin"><inertial><origin xyz="0 0 -0.15"/><mass value="0.5"/>
    <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 -0.15"/>
      <geometry><cylinder radius="0.02" length="0.3"/></geometry></visual></link>
  <link name="{s}_foot"><visual><geometry><sphere radius="0.03"/></geometry></visual></link>
  <joint name="{s}_hip" type="revolute"><parent link="body"/><child link="{s}_thigh"/>
    <origin xyz="0 {y} -0.05"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/></joint>
  <joint name="{s}_knee" type="revolute"><parent link="{s}_thigh"/><child link="{s}_shin"/>
    <origin xyz="0 0 -0.3"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="50" velocity="10"/></joint>
  <joint name="{s}_ankle" type="fixed"><parent link="{s}_shin"/><child link="{s}_foot"/>
    <origin xyz="0 0 -0.3"/></joint>
"""

TOML = """
name = "tiny_biped"
urdf = "tiny_biped.urdf"
[base]
kind = "planar"
link = "body"
joints = ["base_x", "base_z"]
[[contacts]]
name = "left_foot"
frame = "left_foot"
geometry = "ball"
radius = 0.03
[[contacts]]
name = "right_foot"
frame = "right_foot"
geometry = "ball"
radius = 0.03
[imu]
frame = "imu"
[topics]
joint_states = "/joint_states"
[[force_sensors]]
contact = "left_foot"
topic = "/force/left"
frame = "world"
[[force_sensors]]
contact = "right_foot"
topic = "/force/right"
frame = "right_shin"
"""


@pytest.fixture(scope="module")
def robot(tmp_path_factory: pytest.TempPathFactory) -> RobotModel:
    folder = tmp_path_factory.mktemp("tiny_biped")
    legs = LEG.format(s="left", y=0.1) + LEG.format(s="right", y=-0.1)
    (folder / "tiny_biped.urdf").write_text(URDF.replace("{legs}", legs))
    (folder / "robot.toml").write_text(TOML)
    return load_model(load_config(folder))


def make_result(robot: RobotModel) -> EstimateResult:
    """A made-up estimate: the body bobs, the legs swing, the feet alternate."""
    t = np.arange(T) * 1e-3
    stamp_ns = T0_NS + np.arange(T, dtype=np.int64) * DT_NS
    joints = np.stack([0.3 * np.sin(8 * t + k) for k in range(len(robot.joint_names))], axis=1)
    base = np.stack([0.5 * t, 0.6 + 0.02 * np.sin(20 * t)], axis=1)
    contact = np.zeros((T, 2), dtype=bool)
    contact[:180, 0] = True
    contact[120:, 1] = True
    touchdown = np.zeros((T, 2), dtype=bool)
    touchdown[:20, 0] = True
    touchdown[120:140, 1] = True
    split = np.zeros((T, 2, 3))
    split[:, :, 0] = 5.0 * np.sin(30 * t)[:, None]
    split[:, :, 2] = 40.0 + 10.0 * np.cos(10 * t)[:, None] * np.array([1.0, 2.0])
    split[~contact] = 0.0
    observable = contact & ~(contact[:, [1, 0]])  # single stance only
    estimated = np.where(observable[:, :, None], split, np.nan)
    sensor = np.zeros((T, 2, 6))
    sensor[:, :, :3] = split + 1.0
    desired = split - 1.0
    signals = SignalSet(
        stamp_ns=stamp_ns,
        joint_names=robot.joint_names,
        contact_names=robot.config.contact_names,
        joint_position=joints,
        command_position=joints + 0.01,
        force_sensor=sensor,
        desired_force=desired,
        truth={"base_position": np.stack([base[:, 0], np.zeros(T), base[:, 1] + 0.001], axis=1)},
    )
    q = robot.configuration(base, joints)
    zeros = np.zeros((T, robot.nv))
    state = RobotState(
        stamp_ns=stamp_ns,
        q=q,
        v=zeros,
        a=zeros,
        contact=contact,
        base_linear_acceleration_world=np.zeros((T, 3)),
        base_linear_velocity_world=np.zeros((T, 3)),
    )
    forces = ForceEstimate(
        stamp_ns=stamp_ns,
        contact_names=robot.config.contact_names,
        total_force_world=split.sum(axis=1),
        total_moment_world=np.zeros((T, 3)),
        contact_force_world=estimated,
        observable=observable,
        split_force_world=split,
        contact=contact,
        touchdown=touchdown,
    )
    return EstimateResult(
        path=Path("walk.mcap"), robot=robot, signals=signals, state=state, forces=forces
    )


@pytest.fixture(scope="module")
def result(robot: RobotModel) -> EstimateResult:
    return make_result(robot)


@pytest.fixture(scope="module")
def rrd(result: EstimateResult, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "walk.rrd"
    write_recording(path, result)
    return path


def read_entities(path: Path) -> dict[str, list[pa.RecordBatch]]:
    """Every entity's record batches, static and temporal, as the file holds them."""
    out: dict[str, list[pa.RecordBatch]] = {}
    for chunk in RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out


def temporal(path: Path, entity: str) -> pa.Table:
    """The entity's temporal rows, sorted by sample."""
    batches = [b for b in read_entities(path)[entity] if "sample" in b.schema.names]
    table = (
        pa.Table.from_batches(batches)
        if len(batches) == 1
        else pa.concat_tables(
            [pa.Table.from_batches([b]) for b in batches], promote_options="default"
        )
    )
    return table.sort_by("sample")


def scalars(path: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(sample numbers, values) of a scalar series; NaN for its empty rows."""
    table = temporal(path, entity)
    values = [v[0] if v else np.nan for v in table["Scalars:scalars"].to_pylist()]
    return np.array(table["sample"].to_pylist()), np.array(values)


def test_entity_paths(rrd: Path, result: EstimateResult) -> None:
    """The recording holds the robot, the arrows, the plots and the phases by their paths."""
    paths = set(read_entities(rrd))
    expected = {
        "/world",
        "/world/tiny_biped",
        "/world/robot_transforms/static",
        "/world/robot_transforms/base",
        "/world/forces/total",
        "/world/forces/total_moment",
        "/plots/body_height/estimated",
        "/plots/body_height/truth",
    }
    for joint in ("base_x", "base_z", *result.robot.joint_names):
        expected.add(f"/world/robot_transforms/{joint}")
    for contact in result.forces.contact_names:
        expected |= {f"/world/forces/{contact}/{s}" for s in ("estimated", "split", "measured")}
        expected |= {
            f"/plots/force/{contact}/{a}/{s}"
            for a in "xyz"
            for s in ("estimated", "split", "measured", "desired")
        }
        expected.add(f"/phases/{contact}")
    for joint in result.robot.joint_names:
        expected |= {f"/plots/joints/{joint}/measured", f"/plots/joints/{joint}/command"}
    assert expected <= paths
    assert any(p.startswith("/world/tiny_biped/visual_geometries/left_shin") for p in paths)
    # The blueprint hides this subtree by the name it has here.
    assert any(p.startswith("/world/tiny_biped/collision_geometries/") for p in paths)
    assert RrdReader(rrd).blueprints(), "the default blueprint is stored with the recording"


def test_timelines(rrd: Path, result: EstimateResult) -> None:
    """A full series has one row per sample, on log_time (datetime64 ns) and sample."""
    table = temporal(rrd, "/plots/body_height/estimated")
    assert table.num_rows == T
    assert pa.types.is_timestamp(table.schema.field("log_time").type)
    assert table.schema.field("log_time").type.unit == "ns"
    stamps = table["log_time"].to_numpy().astype("datetime64[ns]").astype(np.int64)
    np.testing.assert_array_equal(stamps, result.signals.stamp_ns)
    np.testing.assert_array_equal(table["sample"].to_numpy(), np.arange(T))


def test_body_height(rrd: Path, result: EstimateResult) -> None:
    """Body height is the base link's world z (the planar base_z here) and the truth's z."""
    _, height = scalars(rrd, "/plots/body_height/estimated")
    np.testing.assert_allclose(height, result.state.q[:, 1], atol=1e-12)
    _, truth = scalars(rrd, "/plots/body_height/truth")
    np.testing.assert_allclose(truth, result.signals.truth["base_position"][:, 2])


def test_estimated_force_series(rrd: Path, result: EstimateResult) -> None:
    """The estimated force is plotted where observable, with an empty row where each run ends."""
    k = 0
    z = result.forces.contact_force_world[:, k, 2]
    samples, values = scalars(rrd, "/plots/force/left_foot/z/estimated")
    valid = np.isfinite(z)
    ends = np.flatnonzero(valid[:-1] & ~valid[1:]) + 1
    np.testing.assert_array_equal(samples, np.sort(np.concatenate([np.flatnonzero(valid), ends])))
    np.testing.assert_allclose(values[np.isfinite(values)], z[valid])
    assert np.isnan(values[samples == ends[0]]).all()


def test_split_complements_estimate(rrd: Path, result: EstimateResult) -> None:
    """The split series fills exactly the samples where the estimate is not observable."""
    samples, values = scalars(rrd, "/plots/force/left_foot/x/split")
    unobservable = ~np.isfinite(result.forces.contact_force_world[:, 0, 0])
    shown = samples[np.isfinite(values)]
    np.testing.assert_array_equal(shown, np.flatnonzero(unobservable))
    np.testing.assert_allclose(
        values[np.isfinite(values)], result.forces.split_force_world[unobservable, 0, 0]
    )


def test_measured_force_in_sensor_frame(rrd: Path, result: EstimateResult) -> None:
    """A sensor in a URDF frame is rotated into the world: f_W = R_WB f_B, by pinocchio."""
    robot = result.robot
    frame = robot.model.getFrameId("right_shin")
    data = robot.data()
    expected = np.empty((T, 3))
    for t in range(T):
        pin.framesForwardKinematics(robot.model, data, result.state.q[t])
        expected[t] = data.oMf[frame].rotation @ result.signals.force_sensor[t, 1, :3]
    for a, axis in enumerate("xyz"):
        _, right = scalars(rrd, f"/plots/force/right_foot/{axis}/measured")
        np.testing.assert_allclose(right, expected[:, a], atol=1e-9)
    _, left = scalars(rrd, "/plots/force/left_foot/z/measured")
    np.testing.assert_allclose(left, result.signals.force_sensor[:, 0, 2])
    _, desired = scalars(rrd, "/plots/force/left_foot/z/desired")
    np.testing.assert_allclose(desired, result.signals.desired_force[:, 0, 2])


def test_force_arrows(rrd: Path, result: EstimateResult) -> None:
    """Arrows are drawn at 100 Hz at the ball's ground point, 1 m per body weight."""
    table = temporal(rrd, "/world/forces/left_foot/estimated")
    samples = np.array(table["sample"].to_pylist())
    assert np.all(samples % 10 == 0)
    vectors = table["Arrows3D:vectors"].to_pylist()
    origins = table["Arrows3D:origins"].to_pylist()
    full = [i for i, v in enumerate(vectors) if v]
    assert len(full) == np.isfinite(result.forces.contact_force_world[::10, 0, 0]).sum()
    robot = result.robot
    data = robot.data()
    for i in full[:5]:
        t = samples[i]
        np.testing.assert_allclose(
            vectors[i][0], result.forces.contact_force_world[t, 0] / robot.weight, rtol=1e-6
        )
        pin.framesForwardKinematics(robot.model, data, result.state.q[t])
        foot = data.oMf[robot.contact_frames[0]].translation - [0.0, 0.0, 0.03]
        np.testing.assert_allclose(origins[i][0], foot, atol=1e-6)
    assert any(not v for v in vectors), "the arrow is cleared where the estimate stops"


def test_joint_transforms(rrd: Path, result: EstimateResult) -> None:
    """Each moving URDF joint gets a transform per drawn sample between its link frames."""
    table = temporal(rrd, "/world/robot_transforms/left_knee")
    assert table.num_rows == T // 10
    assert table["Transform3D:parent_frame"].to_pylist()[0] == ["left_thigh"]
    assert table["Transform3D:child_frame"].to_pylist()[0] == ["left_shin"]
    angle = result.state.q[
        10, result.robot.joint_idx_q[result.robot.joint_names.index("left_knee")]
    ]
    x, y, z, w = table["Transform3D:quaternion"].to_pylist()[1][0]
    np.testing.assert_allclose(
        [x, y, z, w], [0.0, np.sin(angle / 2), 0.0, np.cos(angle / 2)], atol=1e-6
    )
    base = read_entities(rrd)["/world/robot_transforms/base"][0]
    assert base["Transform3D:parent_frame"].to_pylist() == [["tf#/world"]]
    assert base["Transform3D:child_frame"].to_pylist() == [["world"]]


def test_contact_phases(rrd: Path, result: EstimateResult) -> None:
    """Phases are one row per change: touchdown, stance, swing."""
    table = temporal(rrd, "/phases/right_foot")
    assert table["sample"].to_pylist() == [0, 120, 140]
    assert table["StateChange:state"].to_pylist() == [["swing"], ["touchdown"], ["stance"]]


def test_every_sample_when_asked(tmp_path: Path, result: EstimateResult) -> None:
    """scene_rate_hz=None draws the 3D scene at every sample."""
    path = tmp_path / "all.rrd"
    write_recording(path, result, scene_rate_hz=None)
    assert temporal(path, "/world/robot_transforms/left_hip").num_rows == T


@pytest.mark.parametrize("rate", [0.0, -50.0, float("nan")])
def test_a_scene_rate_that_is_no_rate_is_refused(
    tmp_path: Path, result: EstimateResult, rate: float
) -> None:
    """A NaN rate was a ValueError traceback; 0 and negative rates silently drew every sample."""
    with pytest.raises(UsageError, match=r"^scene_rate_hz .*: expected a rate > 0 in Hz, or None$"):
        write_recording(tmp_path / "x.rrd", result, scene_rate_hz=rate)
    assert list(tmp_path.iterdir()) == []


def test_failed_write_leaves_nothing(
    tmp_path: Path, result: EstimateResult, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A failure part-way leaves neither the .rrd nor a temporary file behind."""

    def broken(*args: object, **kwargs: object) -> None:
        raise ValueError("cannot log this")

    monkeypatch.setattr(recording, "log_force_plots", broken)
    with pytest.raises(OutputError, match=r"cannot write recording .*out\.rrd.*cannot log this"):
        write_recording(tmp_path / "out.rrd", result)
    assert list(tmp_path.iterdir()) == []


def test_overwrites_atomically(tmp_path: Path, result: EstimateResult) -> None:
    """An existing file is replaced by the new recording, and no temporary file stays."""
    path = tmp_path / "walk.rrd"
    path.write_bytes(b"old")
    write_recording(path, result)
    assert path.read_bytes()[:4] != b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["walk.rrd"]


def test_timelines_must_agree(tmp_path: Path, result: EstimateResult, robot: RobotModel) -> None:
    """Forces on another timeline than the signals are refused before anything is written."""
    other = make_result(robot)
    shifted = EstimateResult(
        path=result.path,
        robot=robot,
        signals=result.signals,
        state=result.state,
        forces=ForceEstimate(
            **{
                **{f: getattr(other.forces, f) for f in ForceEstimate.__dataclass_fields__},
                "stamp_ns": other.forces.stamp_ns + 1,
            }
        ),
    )
    with pytest.raises(DataError, match="share one timeline"):
        write_recording(tmp_path / "x.rrd", shifted)
    assert list(tmp_path.iterdir()) == []


def test_phase_codes() -> None:
    """Swing is 0, stance 1, and the touchdown window 2."""
    contact = np.array([False, True, True, False])
    touchdown = np.array([False, True, False, False])
    np.testing.assert_array_equal(recording_series.contact_phases(contact, touchdown), [0, 2, 1, 0])


def test_viewer_command(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The viewer is the rerun binary shipped with rerun-sdk; without it, None."""
    command = viewer_command(tmp_path / "a.rrd")
    assert command is not None
    assert Path(command[0]).is_file() and command[1] == str(tmp_path / "a.rrd")
    monkeypatch.setitem(sys.modules, "rerun_cli", None)
    assert viewer_command(tmp_path / "a.rrd") is None


SOLO12 = (
    Path(pin.__file__).parents[4]
    / "share"
    / "example-robot-data"
    / "robots"
    / "solo_description"
    / "robots"
    / "solo12.urdf"
)


def free_flyer_result(tmp_path: Path, n: int = 50) -> EstimateResult:
    """Solo12 turning about z while it rises: a free-flyer base, no force sensors."""
    feet = ("FL_FOOT", "FR_FOOT", "HL_FOOT", "HR_FOOT")
    config = parse_config(
        {
            "name": "solo12",
            "urdf": str(SOLO12),
            "base": {"kind": "free_flyer", "link": "base_link"},
            "contacts": [{"name": f.lower(), "frame": f} for f in feet],
            "topics": {"joint_states": "/joint_states"},
        },
        tmp_path / "robot.toml",
    )
    robot = load_model(config)
    yaw = np.linspace(0.0, 1.0, n)
    base = np.zeros((n, 7))
    base[:, 2] = np.linspace(0.2, 0.3, n)
    base[:, 5], base[:, 6] = np.sin(yaw / 2), np.cos(yaw / 2)
    joints = np.zeros((n, len(robot.joint_names)))
    stamp_ns = T0_NS + np.arange(n, dtype=np.int64) * DT_NS
    contact = np.ones((n, 4), dtype=bool)
    signals = SignalSet(
        stamp_ns=stamp_ns,
        joint_names=robot.joint_names,
        contact_names=config.contact_names,
        joint_position=joints,
    )
    zeros = np.zeros((n, robot.nv))
    state = RobotState(
        stamp_ns=stamp_ns,
        q=robot.configuration(base, joints),
        v=zeros,
        a=zeros,
        contact=contact,
        base_linear_acceleration_world=np.zeros((n, 3)),
        base_linear_velocity_world=np.zeros((n, 3)),
    )
    forces = ForceEstimate(
        stamp_ns=stamp_ns,
        contact_names=config.contact_names,
        total_force_world=np.tile([0.0, 0.0, robot.weight], (n, 1)),
        total_moment_world=np.zeros((n, 3)),
        contact_force_world=np.full((n, 4, 3), np.nan),
        observable=np.zeros((n, 4), dtype=bool),
        split_force_world=np.tile([0.0, 0.0, robot.weight / 4], (n, 4, 1)),
        contact=contact,
        touchdown=np.zeros((n, 4), dtype=bool),
    )
    return EstimateResult(
        path=Path("solo.mcap"), robot=robot, signals=signals, state=state, forces=forces
    )


@pytest.mark.skipif(not SOLO12.is_file(), reason="example-robot-data is not installed")
def test_free_flyer_base_pose(tmp_path: Path) -> None:
    """A free-flyer base is posed per drawn sample by q[:7], world to the URDF root link."""
    result = free_flyer_result(tmp_path)
    path = tmp_path / "solo.rrd"
    write_recording(path, result, scene_rate_hz=None)
    table = temporal(path, "/world/robot_transforms/base")
    assert table.num_rows == 50
    assert table["Transform3D:parent_frame"].to_pylist()[0] == ["tf#/world"]
    assert table["Transform3D:child_frame"].to_pylist()[0] == ["base_link"]
    q = result.state.q
    np.testing.assert_allclose(
        [r[0] for r in table["Transform3D:translation"].to_pylist()], q[:, :3], atol=1e-6
    )
    np.testing.assert_allclose(
        [r[0] for r in table["Transform3D:quaternion"].to_pylist()], q[:, 3:7], atol=1e-6
    )
    height = scalars(path, "/plots/body_height/estimated")[1]
    np.testing.assert_allclose(height, q[:, 2])
    entities = read_entities(path)
    assert "/world/forces/fl_foot/measured" not in entities
    meshes = [p for p in entities if p.startswith("/world/solo/visual_geometries/")]
    assert meshes and any("Asset3D:blob" in b.schema.names for p in meshes for b in entities[p]), (
        "package:// meshes are found"
    )


def test_blueprint_layout(rrd: Path) -> None:
    """The default layout has body height, F_x and F_z of a foot, the phases and the 3D view."""
    reader = RrdReader(rrd)
    views = {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in batch.schema.names:
            origin = batch["ViewBlueprint:space_origin"].to_pylist()[0][0]
            views[origin] = batch["ViewBlueprint:class_identifier"].to_pylist()[0][0]
    assert views["plots/body_height"] == "TimeSeries"
    assert views["plots/force/left_foot/x"] == "TimeSeries"
    assert views["plots/force/left_foot/z"] == "TimeSeries"
    assert views["phases"] == "StateTimeline"
    assert views["world"] == "3D"


BUNDLED = Path(__file__).resolve().parents[1] / "robots" / "planar_biped"


@pytest.mark.skipif(
    not (BUNDLED / "planar_biped.urdf").is_file(), reason="the bundled URDF is not there yet"
)
def test_bundled_planar_biped(tmp_path: Path) -> None:
    """The bundled planar biped records: every moving joint animated, forces plotted per foot."""
    robot = load_model(load_config(BUNDLED))
    result = make_result(robot)
    path = tmp_path / "biped.rrd"
    write_recording(path, result)
    entities = read_entities(path)
    for joint in (*robot.config.base.joints, *robot.joint_names):
        assert temporal(path, f"/world/robot_transforms/{joint}").num_rows == T // 10
    for contact in robot.config.contact_names:
        assert temporal(path, f"/plots/force/{contact}/z/measured").num_rows == T
        assert f"/world/forces/{contact}/estimated" in entities
