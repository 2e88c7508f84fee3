"""Tests of cfest.logs: round trips of every format, both decode paths, errors, inspect."""

from __future__ import annotations

import io
import struct
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    LOG_JOINTS,
    MODEL_JOINTS,
    clock,
    make_stream,
    raw_log,
    robot_config,
    robot_streams,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rich.console import Console

from cfest.align import align
from cfest.errors import DataError, LogFormatError, OutputError, TopicNotFound
from cfest.logs import (
    McapRos2Writer,
    config_topics,
    inspect_log,
    read_log,
    render_inspect,
    write_log,
)
from cfest.logs.chunk_kernel import _float, _int
from cfest.logs.encode import encode_stream, message_order
from cfest.logs.fixed_plan import FLOAT, SIGNED, UNSIGNED
from cfest.logs.mcap_direct import read_mcap_direct
from cfest.logs.mcap_log import scan_mcap
from cfest.logs.messages import SPECS, _decode_by_layout, _decode_fixed, decode_stream
from cfest.logs.records import RawMessages
from cfest.logs.typestores import builtin_typestore
from cfest.signals import IMU, JOINT_STATE, WRENCH_STAMPED, SignalSet, Stream

FORMATS = {
    "mcap": ("log.mcap", {}),
    "ros1": ("log.bag", {}),
    "ros2-sqlite3": ("bag_sqlite3", {"storage": "sqlite3"}),
    "ros2-mcap": ("bag_mcap", {"storage": "mcap"}),
    "csv": ("log.csv", {}),
}


def assert_streams_equal(got: Stream, want: Stream) -> None:
    assert got.msgtype == want.msgtype
    assert np.array_equal(got.log_time_ns, want.log_time_ns)
    if want.header_stamp_ns is not None:
        assert np.array_equal(got.header_stamp_ns, want.header_stamp_ns)
    assert got.fields.keys() == want.fields.keys()
    for name, values in want.fields.items():
        assert np.array_equal(got.fields[name], values, equal_nan=True), name
    assert got.names == want.names
    assert got.frame_id == want.frame_id


def assert_signals_equal(got: SignalSet, want: SignalSet) -> None:
    for name in SignalSet.__dataclass_fields__:
        a, b = getattr(got, name), getattr(want, name)
        if name == "truth":
            assert a.keys() == b.keys()
            for key in b:
                assert np.array_equal(a[key], b[key], equal_nan=True), key
        elif name == "reports":
            assert [(r.topic, r.count, r.duplicates) for r in a] == [
                (r.topic, r.count, r.duplicates) for r in b
            ]
        elif isinstance(b, np.ndarray):
            assert np.array_equal(a, b, equal_nan=True), name
        else:
            assert a == b, name


@pytest.fixture(scope="module")
def written(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The synthetic robot log written once in every format."""
    folder = tmp_path_factory.mktemp("logs")
    streams = robot_streams()
    paths = {}
    for fmt, (name, kwargs) in FORMATS.items():
        write_log(folder / name, streams, **kwargs)
        paths[fmt] = folder / name
    return paths


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_streams(written: dict[str, Path], fmt: str) -> None:
    """Every stream written in a format reads back with identical arrays, names and stamps."""
    log = read_log(written[fmt])
    assert log.format == fmt
    for stream in robot_streams():
        assert_streams_equal(log.streams[stream.topic], stream)
        assert log.topics[stream.topic].count == len(stream)


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_aligned(written: dict[str, Path], fmt: str) -> None:
    """The same content in any format aligns to exactly the same signal set."""
    config = robot_config()
    want = align(raw_log(robot_streams()), config, MODEL_JOINTS)
    got = align(read_log(written[fmt], config_topics(config)), config, MODEL_JOINTS)
    assert_signals_equal(got, want)


@pytest.mark.parametrize("fmt", ["ros2-sqlite3", "ros2-mcap"])
def test_a_bag_file_stands_for_its_bag(written: dict[str, Path], fmt: str) -> None:
    """A ROS 2 bag's metadata.yaml (or .db3) reads as the bag; metadata.yaml was an
    'unknown log format' error."""
    bag = written[fmt]
    want = read_log(bag).streams
    for file in [bag / "metadata.yaml", *bag.glob("*.db3")]:
        got = read_log(file)
        assert got.path == bag and got.streams.keys() == want.keys()
        for topic, stream in want.items():
            assert_streams_equal(got.streams[topic], stream)


def test_missing_topics_name_their_close_matches(written: dict[str, Path]) -> None:
    """A misspelt topic gets the log's close topic, each of several its own; a topic also
    requested is no alternative, and a far one is not offered."""
    with pytest.raises(
        TopicNotFound, match=r"topic '/imu/dta' not in log .*; did you mean '/imu/data'\?; topics: "
    ):
        read_log(written["mcap"], ["/joint_states", "/imu/dta"])
    with pytest.raises(
        TopicNotFound,
        match=r"topics '/imu/dta', '/joint_state' not in log .*; did you mean '/imu/data' for '/imu/dta', '/joint_states' for '/joint_state'\?; topics: ",
    ):
        read_log(written["mcap"], ["/imu/dta", "/joint_state"])
    with pytest.raises(TopicNotFound, match=r"topic '/imu/dta' not in log [^;]*; topics: "):
        read_log(written["mcap"], ["/imu/data", "/imu/dta"])
    with pytest.raises(TopicNotFound, match=r"topic '/odom' not in log [^;]*; topics: "):
        read_log(written["mcap"], ["/odom"])


def test_read_requested_topics_only(written: dict[str, Path]) -> None:
    """With topics given, only those are decoded, yet every topic is listed."""
    log = read_log(written["mcap"], ["/imu/data"])
    assert list(log.streams) == ["/imu/data"]
    assert "/joint_states" in log.topics
    # A string is one topic, not one per character.
    assert list(read_log(written["mcap"], "/imu/data", optional="/joint_states").streams) == [
        "/imu/data",
        "/joint_states",
    ]


def _raw(stream: Stream, encoding: str, rows: Sequence[np.ndarray] | None = None) -> RawMessages:
    rows = encode_stream(stream, encoding) if rows is None else rows
    raw = RawMessages(
        stream.topic, stream.msgtype, encoding, builtin_typestore(encoding == "ros1"), "test"
    )
    extend, size, time = raw.sink()
    for i, row in enumerate(rows):
        extend(row.tobytes())
        size(row.size)
        time(int(stream.log_time_ns[i]))
    return raw


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
@pytest.mark.parametrize("index", range(len(robot_streams())))
def test_vectorized_and_fallback_agree(encoding: str, index: int) -> None:
    """The fixed-layout decode is taken and gives the same arrays as rosbags per message."""
    stream = robot_streams()[index]
    raw = _raw(stream, encoding)
    assert _decode_fixed(raw, SPECS[stream.msgtype]) is not None
    fast, slow = decode_stream(raw), decode_stream(raw, vectorized=False)
    assert_streams_equal(fast, stream)
    assert_streams_equal(slow, stream)


def test_imu_without_orientation_rep145() -> None:
    """Orientation covariance[0] = -1 marks orientation absent: NaN rows, or no field at all."""
    t = clock(6, 100)
    rng = np.random.default_rng(1)
    base = {
        "angular_velocity": rng.normal(size=(6, 3)),
        "linear_acceleration": rng.normal(size=(6, 3)),
    }
    none = make_stream("/imu", IMU, base, t)
    assert "orientation" not in decode_stream(_raw(none, "cdr")).fields
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (6, 1))
    quat[2] = np.nan
    some = make_stream("/imu", IMU, {**base, "orientation": quat}, t)
    for vectorized in (True, False):
        got = decode_stream(_raw(some, "cdr"), vectorized=vectorized).fields["orientation"]
        assert np.isnan(got[2]).all() and np.array_equal(
            got[[0, 1, 3, 4, 5]], quat[[0, 1, 3, 4, 5]]
        )


def _joint_state_bytes(
    names: list[str], position: list[float], velocity: list[float]
) -> np.ndarray:
    store = builtin_typestore(False)
    types = store.types
    msg = types[JOINT_STATE](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=1, nanosec=5), frame_id=""
        ),
        name=names,
        position=np.array(position),
        velocity=np.array(velocity),
        effort=np.zeros(0),
    )
    return np.frombuffer(bytes(store.serialize_cdr(msg, JOINT_STATE)), dtype=np.uint8)


def test_fallback_fills_missing_values_with_nan() -> None:
    """Messages of different layouts decode per message; a field a message lacks is NaN there."""
    rows = [
        _joint_state_bytes(["a", "b"], [1.0, 2.0], [3.0, 4.0]),
        _joint_state_bytes(["a", "b"], [5.0, 6.0], []),
    ]
    stream = make_stream("/js", JOINT_STATE, {}, np.array([1, 2]), names=("a", "b"))
    raw = _raw(stream, "cdr", rows)
    got = decode_stream(raw)
    assert np.array_equal(got.fields["position"], [[1.0, 2.0], [5.0, 6.0]])
    assert np.array_equal(got.fields["velocity"], [[3.0, 4.0], [np.nan, np.nan]], equal_nan=True)
    assert got.header_stamp_ns.tolist() == [1_000_000_005, 1_000_000_005]


def test_changing_joint_names_are_publishers_joint_sets() -> None:
    """Messages naming other joints are another joint set, kept as a part of the stream
    (`cfest.align_merge` makes them one); the set with the most messages leads."""
    rows = [
        _joint_state_bytes(["a", "c"], [5.0, 6.0], []),
        _joint_state_bytes(["a", "b"], [1.0, 2.0], []),
        _joint_state_bytes(["b", "a"], [4.0, 3.0], []),
    ]
    raw = _raw(make_stream("/js", JOINT_STATE, {}, np.array([1, 2, 3])), "cdr", rows)
    got = decode_stream(raw)
    assert got.names == ("a", "b") and got.log_time_ns.tolist() == [2, 3]
    assert np.array_equal(got.fields["position"], [[1.0, 2.0], [3.0, 4.0]])
    (part,) = got.parts
    assert part.names == ("a", "c") and part.log_time_ns.tolist() == [1]
    assert np.array_equal(part.fields["position"], [[5.0, 6.0]])
    assert got.every_name() == ("a", "b", "c")


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
def test_joint_sets_decode_by_layout_as_message_by_message(encoding: str) -> None:
    """Messages of several layouts (two publishers; one with and without velocities, in two
    joint orders) decode layout by layout to the same streams as rosbags message by message."""
    store = builtin_typestore(encoding == "ros1")
    serialize = store.serialize_ros1 if encoding == "ros1" else store.serialize_cdr
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    rng = np.random.default_rng(3)
    rows, stamps = [], []
    for i in range(60):
        names = [["hip", "knee"], ["arm_joint_1"], ["knee", "hip"]][i % 3]
        velocity = rng.normal(size=len(names)) if i % 4 else []
        header = {"stamp": Time(sec=i, nanosec=7)} | ({"seq": i} if encoding == "ros1" else {})
        msg = store.types[JOINT_STATE](
            header=Header(frame_id="", **header),
            name=names,
            position=rng.normal(size=len(names)),
            velocity=np.array(velocity, dtype=float),
            effort=np.zeros(0),
        )
        rows.append(np.frombuffer(bytes(serialize(msg, JOINT_STATE)), dtype=np.uint8))
        stamps.append(i)
    raw = _raw(make_stream("/js", JOINT_STATE, {}, np.array(stamps)), encoding, rows)
    assert _decode_fixed(raw, SPECS[JOINT_STATE]) is None  # the layouts differ
    assert _decode_by_layout(raw, SPECS[JOINT_STATE]) is not None  # each size is one layout
    fast, slow = decode_stream(raw), decode_stream(raw, vectorized=False)
    assert fast.names == ("hip", "knee") and len(fast) == 40 and len(fast.parts) == 1
    for got, want in [(fast, slow), (fast.parts[0], slow.parts[0])]:
        assert got.names == want.names
        assert np.array_equal(got.log_time_ns, want.log_time_ns)
        assert np.array_equal(got.header_stamp_ns, want.header_stamp_ns)
        assert got.fields.keys() == want.fields.keys()
        for name in got.fields:
            assert np.array_equal(got.fields[name], want.fields[name], equal_nan=True), name
    assert np.isnan(fast.fields["velocity"][0]).all()  # message 0 has no velocities


def test_mcap_ros1_channels_and_embedded_schemas(tmp_path: Path) -> None:
    """An MCAP with ROS 1 channels decodes through the ros1msg schema embedded in the file."""
    stream = robot_streams()[0]
    store = builtin_typestore(True)
    text, _ = store.generate_msgdef("sensor_msgs/msg/JointState")
    rows = encode_stream(stream, "ros1")
    with (tmp_path / "ros1.mcap").open("wb") as f:
        writer = Writer(f)
        writer.start("ros1", "test")
        schema = writer.register_schema("sensor_msgs/JointState", "ros1msg", text.encode())
        channel = writer.register_channel(stream.topic, "ros1", schema)
        for i, row in enumerate(rows):
            t = int(stream.log_time_ns[i])
            writer.add_message(channel, t, row.tobytes(), t)
        writer.finish()
    assert_streams_equal(read_log(tmp_path / "ros1.mcap").streams[stream.topic], stream)


def test_mcap_without_summary(tmp_path: Path) -> None:
    """An MCAP without statistics is counted while read and decodes the same."""
    stream = robot_streams()[1]
    rows = encode_stream(stream, "cdr")
    store = builtin_typestore(False)
    with (tmp_path / "bare.mcap").open("wb") as f:
        writer = Writer(f, use_statistics=False, use_summary_offsets=False)
        writer.start("ros2", "test")
        text, _ = store.generate_msgdef(IMU, ros_version=2)
        channel = writer.register_channel(
            stream.topic, "cdr", writer.register_schema(IMU, "ros2msg", text.encode())
        )
        for i, row in enumerate(rows):
            writer.add_message(channel, int(stream.log_time_ns[i]), row.tobytes(), 0)
        writer.finish()
    log = read_log(tmp_path / "bare.mcap")
    assert log.topics[stream.topic].count == len(stream)
    assert_streams_equal(log.streams[stream.topic], stream)


def test_mcap_writer_custom_types(tmp_path: Path) -> None:
    """McapRos2Writer writes MarkerArray; read_log lists it without decoding it."""
    path = tmp_path / "markers.mcap"
    with McapRos2Writer(path) as writer:
        types = writer.typestore.types
        marker = types["visualization_msgs/msg/MarkerArray"](markers=[])
        writer.add_message("/markers", "visualization_msgs/msg/MarkerArray", 10, 10, marker)
        writer.add_message("/markers", "visualization_msgs/msg/MarkerArray", 20, 20, marker)
    log = read_log(path)
    assert log.topics["/markers"].msgtype == "visualization_msgs/msg/MarkerArray"
    assert log.topics["/markers"].count == 2 and log.streams == {}
    with path.open("rb") as f:
        schema, channel, message = next(make_reader(f).iter_messages())
    assert (
        schema.encoding == "ros2msg"
        and channel.message_encoding == "cdr"
        and message.log_time == 10
    )


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    """An exception inside a write removes the temporary output; the folder stays empty."""
    with pytest.raises(RuntimeError), McapRos2Writer(tmp_path / "x.mcap") as writer:
        writer.add_serialized("/a", "std_msgs/msg/Bool", 1, 1, b"\x00\x01\x00\x00\x01")
        raise RuntimeError("boom")
    bad = make_stream(
        "/js", JOINT_STATE, {"position": np.zeros((2, 1))}, np.array([-5, 1]), names=("a",)
    )
    with pytest.raises(OutputError, match="cannot write ROS 1 bag"):
        write_log(tmp_path / "x.bag", [bad])
    assert list(tmp_path.iterdir()) == []


def test_overwrite_is_refused_unless_asked(tmp_path: Path) -> None:
    """An existing output is refused, and replaced with overwrite=True."""
    streams = robot_streams()[:2]
    for name in ("a.mcap", "bag", "a.csv"):
        write_log(tmp_path / name, streams)
        with pytest.raises(OutputError, match=r"exists; pass --force to overwrite it"):
            write_log(tmp_path / name, streams)
        write_log(tmp_path / name, streams, overwrite=True)
        assert set(read_log(tmp_path / name).streams) == {s.topic for s in streams}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "a.mcap", "bag"]


def test_a_bag_replaces_only_a_bag_or_an_empty_folder(tmp_path: Path) -> None:
    """With overwrite, a ROS 2 bag replaces a bag or an empty folder, never other files."""
    streams = robot_streams()[:2]
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "keep.txt").write_text("precious")
    with pytest.raises(OutputError, match=r"'.*data' is a folder that is not a ROS 2 bag"):
        write_log(tmp_path / "data", streams, overwrite=True)
    assert [p.name for p in (tmp_path / "data").iterdir()] == ["keep.txt"]
    (tmp_path / "empty").mkdir()
    write_log(tmp_path / "empty", streams, overwrite=True)
    write_log(tmp_path / "empty", streams, overwrite=True)  # now a bag
    assert set(read_log(tmp_path / "empty").streams) == {s.topic for s in streams}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "empty"]  # no temporaries


def test_missing_topic_lists_topics(written: dict[str, Path]) -> None:
    """A requested topic that is absent raises TopicNotFound listing the topics present."""
    for fmt in ("mcap", "ros1", "ros2-sqlite3"):
        with pytest.raises(
            TopicNotFound, match=r"topic '/nope' not in log .*; topics: /contact/left_foot, "
        ):
            read_log(written[fmt], ["/joint_states", "/nope"])
    with pytest.raises(
        TopicNotFound, match=r"topic '/nope' not in CSV .*no column starts with '/nope/'"
    ):
        read_log(written["csv"], ["/nope"])


@pytest.mark.parametrize("name", ["empty.mcap", "empty.bag", "empty.csv"])
def test_empty_file(tmp_path: Path, name: str) -> None:
    """An empty file is a LogFormatError naming the file and what was expected."""
    (tmp_path / name).write_bytes(b"")
    with pytest.raises(LogFormatError, match=rf"{name}: empty file \(0 bytes\); expected a"):
        read_log(tmp_path / name)


def test_truncated_files(written: dict[str, Path], tmp_path: Path) -> None:
    """Truncated MCAP, ROS 1 and CSV files raise LogFormatError; salvage keeps an MCAP prefix."""
    for fmt, name, pattern in (
        ("mcap", "cut.mcap", "truncated or corrupt MCAP file"),
        ("ros1", "cut.bag", "not a readable ROS 1 bag"),
        ("csv", "cut.csv", "truncated or malformed CSV"),
    ):
        data = written[fmt].read_bytes()
        (tmp_path / name).write_bytes(data[: len(data) * 2 // 3])
        with pytest.raises(LogFormatError, match=rf"cut\.{name[4:]}: {pattern}"):
            read_log(tmp_path / name)
    log = read_log(tmp_path / "cut.mcap", salvage=True)
    assert log.salvaged is not None and "read" in log.salvaged


def test_directory_without_metadata(tmp_path: Path) -> None:
    """A directory without metadata.yaml says what a ROS 2 bag needs and what it found."""
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "data.db3").write_bytes(b"x")
    with pytest.raises(
        LogFormatError,
        match=r"bag: directory without metadata.yaml; expected a ROS 2 bag .* found: data.db3",
    ):
        read_log(tmp_path / "bag")


def test_unknown_suffix(tmp_path: Path) -> None:
    """An unknown suffix lists the supported formats, when reading and writing."""
    (tmp_path / "log.txt").write_text("x")
    with pytest.raises(
        LogFormatError, match=r"unknown log format '.txt'; supported: .mcap \(MCAP\), .bag"
    ):
        read_log(tmp_path / "log.txt")
    with pytest.raises(
        OutputError, match=r"unknown output format '.txt'; supported: .mcap, .bag, .csv"
    ):
        write_log(tmp_path / "out.txt", robot_streams()[:1])


def test_csv_plotjuggler_naming(tmp_path: Path) -> None:
    """PlotJuggler-style CSV: float __time, alternate JointState naming, REP 145 flag, blanks."""
    text = (
        "__time,/js/position/a,/js/position/b,/js/header/stamp,/imu/angular_velocity/x,"
        "/imu/angular_velocity/y,/imu/angular_velocity/z,/imu/linear_acceleration/x,"
        "/imu/linear_acceleration/y,/imu/linear_acceleration/z,/imu/orientation/x,/imu/orientation/y,"
        "/imu/orientation/z,/imu/orientation/w,/imu/orientation_covariance[0;0],/sw/data\n"
        "10.5,1,2,10.499,,,,,,,,,,,,1\n"
        "10.75,,,,1,2,3,4,5,6,0,0,0,1,-1,\n"
        "11,3,nan,10.999,,,,,,,,,,,,0\n"
    )
    (tmp_path / "pj.csv").write_text(text)
    log = read_log(tmp_path / "pj.csv")
    js = log.streams["/js"]
    assert js.names == ("a", "b") and js.log_time_ns.tolist() == [10_500_000_000, 11_000_000_000]
    assert js.header_stamp_ns.tolist() == [10_499_000_000, 10_999_000_000]
    assert np.array_equal(js.fields["position"], [[1, 2], [3, np.nan]], equal_nan=True)
    assert "orientation" not in log.streams["/imu"].fields
    assert log.streams["/sw"].fields["data"].tolist() == [1.0, 0.0]
    assert {t: i.msgtype for t, i in log.topics.items()} == {
        "/js": JOINT_STATE, "/imu": IMU, "/sw": "std_msgs/msg/Bool"
    }  # fmt: skip


def test_csv_missing_column(written: dict[str, Path], tmp_path: Path) -> None:
    """A CSV lacking one column of a mapped topic names the column and the columns found."""
    lines = written["csv"].read_text().splitlines()
    header = lines[0].split(",")
    drop = header.index("/imu/data/linear_acceleration/z")
    cut = "\n".join(
        ",".join(c for i, c in enumerate(line.split(",")) if i != drop) for line in lines
    )
    (tmp_path / "cut.csv").write_text(cut + "\n")
    with pytest.raises(
        DataError,
        match=r"'/imu/data' lacks column\(s\) /imu/data/linear_acceleration/z; its columns: .*",
    ):
        read_log(tmp_path / "cut.csv", ["/imu/data"])


def test_inspect(written: dict[str, Path], tmp_path: Path) -> None:
    """inspect_log reports counts, rates and gaps; with a config, missing topics and joints."""
    urdf = tmp_path / "robot.urdf"
    joints = "".join(f'<joint name="{j}" type="revolute"/>' for j in (*MODEL_JOINTS, "ankle"))
    urdf.write_text(f'<robot name="r">{joints}<joint name="base_x" type="prismatic"/></robot>')
    base = robot_config(imu="/imu/missing")
    config = type(base)(
        **{**{f: getattr(base, f) for f in base.__dataclass_fields__}, "urdf": urdf}
    )
    for fmt in ("mcap", "ros2-mcap", "csv"):
        report = inspect_log(written[fmt], config)
        stats = {t.topic: t for t in report.topics}
        assert stats["/imu/data"].count == len(robot_streams()[1])
        assert stats["/imu/data"].rate_hz == pytest.approx(1000, rel=1e-3)
        assert 0.4 < report.duration_s < 0.42
        missing = [m.topic for m in report.mapped if not m.ok]
        assert missing == ["/imu/missing"]
        assert report.joints_missing == ("ankle",) and report.joints_extra == ()
        assert sorted(report.joints_found) == sorted(MODEL_JOINTS)
    console = Console(file=io.StringIO(), width=60, record=True)  # a pipe, not a terminal
    render_inspect(report, console)
    out = console.export_text()
    assert "/joint_states" in out and "missing" in out and "ankle" in out
    assert "largest gap [s]" in out  # not taken for rich's strike-through markup
    rows = [line for line in out.splitlines() if "/joint_states" in line]
    assert rows and "sensor_msgs/msg/JointState" in rows[0]
    assert max(len(line) for line in out.splitlines()) > 60  # off a terminal, rows do not wrap
    assert [m.suggestion for m in report.mapped if not m.ok] == [None]  # nothing close


def test_inspect_suggests_the_topic_a_typo_meant(written: dict[str, Path]) -> None:
    """A mapped topic the log lacks gets the log's close topic that nothing else maps."""
    config = robot_config(imu="/imu/dta")
    report = inspect_log(written["mcap"], config)
    assert [(m.topic, m.suggestion) for m in report.mapped if not m.ok] == [
        ("/imu/dta", "/imu/data")
    ]
    console = Console(file=io.StringIO(), width=200, record=True)
    render_inspect(report, console)
    assert "missing; did you mean '/imu/data'?" in console.export_text()


def test_log_names_are_kept(written: dict[str, Path]) -> None:
    """Readers keep the log's joint names; mapping to URDF names happens in align."""
    assert read_log(written["ros1"], ["/joint_states"]).streams["/joint_states"].names == LOG_JOINTS


@settings(max_examples=40, deadline=None)
@given(
    names=st.lists(st.text(min_size=1, max_size=9), min_size=1, max_size=5, unique=True),
    frame=st.text(max_size=7),
    n=st.integers(1, 6),
    seed=st.integers(0, 2**16),
    velocity=st.booleans(),
)
def test_joint_state_layouts(
    names: list[str], frame: str, n: int, seed: int, velocity: bool
) -> None:
    """Any joint names and frame_id (any lengths, so any CDR padding) decode the same both ways."""
    rng = np.random.default_rng(seed)
    values = rng.normal(size=(n, len(names))) * 10.0 ** rng.integers(
        -300, 300, size=(n, len(names))
    )
    values[0, 0] = np.nan
    fields = {"position": values} | ({"velocity": -values} if velocity else {})
    stream = make_stream(
        "/js", JOINT_STATE, fields, clock(n, 100), names=tuple(names), frame_id=frame
    )
    for encoding in ("cdr", "ros1"):
        raw = _raw(stream, encoding)
        assert_streams_equal(decode_stream(raw), stream)
        assert_streams_equal(decode_stream(raw, vectorized=False), stream)


def test_csv_awkward_joint_names(tmp_path: Path) -> None:
    """Joint names with commas, quotes, slashes and non-ASCII survive a CSV round trip."""
    names = ("a,b", 'q"uote', "leg/hip", "genou_é")
    t = clock(3, 100)
    stream = make_stream(
        "/js", JOINT_STATE, {"position": np.arange(12.0).reshape(3, 4)}, t, names=names
    )
    write_log(tmp_path / "w.csv", [stream])
    assert_streams_equal(read_log(tmp_path / "w.csv", ["/js"]).streams["/js"], stream)


def _write_chunked(
    path: Path,
    parts: Sequence[Stream | tuple[Stream, list[bytes]]],
    *,
    chunk_size: int = 3000,
    compression: CompressionType = CompressionType.ZSTD,
    split: Sequence[str] = (),
) -> Path:
    """An MCAP of small chunks; a part is a stream, or a stream and its serialized
    messages; parts may share a topic (one channel), topics in `split` alternate
    between two channels."""
    streams = [p if isinstance(p, Stream) else p[0] for p in parts]
    rows = [
        [r.tobytes() for r in encode_stream(p, "cdr")] if isinstance(p, Stream) else p[1]
        for p in parts
    ]
    store = builtin_typestore(False)
    with path.open("wb") as f:
        writer = Writer(f, chunk_size=chunk_size, compression=compression)
        writer.start("ros2", "test")
        channels: dict[str, list[int]] = {}
        for stream in streams:
            if stream.topic not in channels:
                text, _ = store.generate_msgdef(stream.msgtype, ros_version=2)
                schema = writer.register_schema(stream.msgtype, "ros2msg", text.encode())
                count = 2 if stream.topic in split else 1
                channels[stream.topic] = [
                    writer.register_channel(stream.topic, "cdr", schema) for _ in range(count)
                ]
        for k, i in message_order(streams):
            ids, t = channels[streams[k].topic], int(streams[k].log_time_ns[i])
            writer.add_message(ids[i % len(ids)], t, rows[k][i], t)
        writer.finish()
    return path


def _record_by_record(path: Path) -> dict[str, Stream]:
    """The streams of the path that gathers serialized messages, then decodes them."""
    return {topic: decode_stream(raw) for topic, raw in scan_mcap(path, None).raws.items()}


def assert_same_arrays(got: Stream, want: Stream) -> None:
    """Equal streams, with equal dtypes and shapes too."""
    assert_streams_equal(got, want)
    assert got.log_time_ns.dtype == want.log_time_ns.dtype == np.int64
    for name, values in want.fields.items():
        assert got.fields[name].dtype == values.dtype and got.fields[name].shape == values.shape


@pytest.mark.parametrize("compression", list(CompressionType))
def test_mcap_decodes_chunks_into_arrays(tmp_path: Path, compression: CompressionType) -> None:
    """An indexed MCAP of many chunks (any compression) decodes straight into arrays,
    exactly as the written streams and as the gather-then-decode path."""
    path = _write_chunked(tmp_path / "log.mcap", robot_streams(), compression=compression)
    direct = read_mcap_direct(path, None)
    assert direct is not None
    scan, streams = direct
    assert len(make_reader(path.open("rb")).get_summary().chunk_indexes) > 20
    slow = _record_by_record(path)
    assert list(streams) == list(slow) == sorted(s.topic for s in robot_streams())
    for stream in robot_streams():
        assert_same_arrays(streams[stream.topic], slow[stream.topic])
        assert_streams_equal(streams[stream.topic], stream)
        assert scan.topics[stream.topic].count == len(stream)


def _wrench(topic: str, t: np.ndarray, rng: np.random.Generator, **kwargs: object) -> Stream:
    values = rng.normal(size=(len(t), 6))
    fields = {"force": values[:, :3], "torque": values[:, 3:]}
    return make_stream(topic, WRENCH_STAMPED, fields, t, **kwargs)  # type: ignore[arg-type]


def test_mcap_layout_changes_and_irregular_topics(tmp_path: Path) -> None:
    """A topic whose layout changes mid-log, REP 145 flags on some or all rows, a topic on
    two channels, one that starts late and pre-1970 stamps decode as record by record."""
    t = clock(120, 500)
    rng = np.random.default_rng(2)
    first = {"position": rng.normal(size=(60, 3)), "velocity": rng.normal(size=(60, 3))}
    then = {"position": rng.normal(size=(60, 3))}
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (120, 1))
    quat[[3, 50, 51, 119]] = np.nan
    imu = {"angular_velocity": rng.normal(size=(120, 3))}
    imu["linear_acceleration"] = rng.normal(size=(120, 3))
    before_1970 = np.arange(30) * 400_000_000 - 7_000_000_000
    parts = [
        make_stream("/js", JOINT_STATE, first, t[:60], names=("a", "b", "c")),
        make_stream("/js", JOINT_STATE, then, t[60:], names=("a", "b", "c")),
        make_stream("/imu", IMU, {**imu, "orientation": quat}, t, frame_id="imu"),
        make_stream("/imu_no_q", IMU, imu, t),
        _wrench("/split", t, rng),
        _wrench("/late", clock(30, 500, offset_s=0.18), rng, header_ns=before_1970),
    ]
    path = _write_chunked(tmp_path / "log.mcap", parts, chunk_size=1500, split=("/split",))
    direct = read_mcap_direct(path, None)
    assert direct is not None
    streams, slow = direct[1], _record_by_record(path)
    for topic in slow:
        assert_same_arrays(streams[topic], slow[topic])
    assert np.isnan(streams["/js"].fields["velocity"][60:]).all()
    assert "orientation" not in streams["/imu_no_q"].fields
    assert np.isnan(streams["/imu"].fields["orientation"][[3, 50, 51, 119]]).all()
    assert streams["/late"].header_stamp_ns[0] == -7_000_000_000
    assert_streams_equal(read_log(path).streams["/split"], parts[4])


def _big_endian_wrench(sec: int, nanosec: int, values: np.ndarray) -> bytes:
    frame = b"odom\x00"
    body = struct.pack(">iI", sec, nanosec)
    body += struct.pack(">I", len(frame)) + frame
    body += b"\x00" * (-len(body) % 8) + struct.pack(">6d", *values)
    return bytes([0, 0, 0, 0]) + body  # CDR_BE encapsulation


def test_mcap_big_endian_cdr(tmp_path: Path) -> None:
    """Big-endian CDR messages decode to the values rosbags reads from them."""
    stream = _wrench("/w", clock(80, 500), np.random.default_rng(3), frame_id="odom")
    sec, nsec = np.divmod(stream.header_stamp_ns, 1_000_000_000)
    values = np.hstack([stream.fields["force"], stream.fields["torque"]])
    rows = [
        _big_endian_wrench(int(s), int(n), v) for s, n, v in zip(sec, nsec, values, strict=True)
    ]
    path = _write_chunked(tmp_path / "be.mcap", [(stream, rows)], chunk_size=1000)
    direct = read_mcap_direct(path, None)
    assert direct is not None
    raw = scan_mcap(path, None).raws["/w"]
    assert_same_arrays(direct[1]["/w"], decode_stream(raw, vectorized=False))
    assert_streams_equal(direct[1]["/w"], stream)


def test_mcap_bad_chunk_crc_reads_record_by_record(tmp_path: Path) -> None:
    """A chunk whose CRC does not match is left to the record-by-record read, which
    reports the damage as before."""
    path = _write_chunked(tmp_path / "log.mcap", robot_streams()[:2])
    chunk = make_reader(path.open("rb")).get_summary().chunk_indexes[3]
    data = bytearray(path.read_bytes())
    data[chunk.chunk_start_offset + 33] ^= 0xFF  # the CRC field of the chunk record
    path.write_bytes(bytes(data))
    assert read_mcap_direct(path, None) is None
    with pytest.raises(LogFormatError, match=r"truncated or corrupt MCAP file \(CRCValidation"):
        read_log(path)


def test_compiled_number_conversions_are_numpys() -> None:
    """Every element kind, size and byte order converts as numpy's view(dtype).astype."""
    buf = np.random.default_rng(6).integers(0, 256, size=2048).astype(np.uint8)
    scratch = np.zeros(8, dtype=np.uint8)
    for kind, code, sizes in (
        (FLOAT, "f", (4, 8)),
        (SIGNED, "i", (1, 2, 4, 8)),
        (UNSIGNED, "u", (1, 2, 4, 8)),
    ):
        for size in sizes:
            for big in (False, True):
                dtype = np.dtype(f"{'>' if big else '<'}{code}{size}")
                for p in range(0, 2000, 29):
                    value = buf[p : p + size].view(dtype)
                    got = _float(buf, p, kind, size, big, scratch)
                    assert np.array_equal(value.astype(np.float64), [got], equal_nan=True)
                    if kind != FLOAT:
                        assert _int(buf, p, kind, size, big, scratch) == value.astype(np.int64)[0]


@pytest.mark.parametrize("encoding", ["json", "protobuf"])
def test_a_topic_in_another_encoding_is_named(tmp_path: Path, encoding: str) -> None:
    """A JointState channel in JSON (as Foxglove records) is refused by its encoding; it was
    taken for CDR and failed as 'Invalid or unsupported CDR encapsulation'. inspect lists it
    as not decoded (it had listed it as a JointState cfest reads)."""
    path = tmp_path / "other.mcap"
    with path.open("wb") as f:
        writer = Writer(f)
        writer.start()
        schema = writer.register_schema(JOINT_STATE, "jsonschema", b'{"type": "object"}')
        channel = writer.register_channel("/joint_states", encoding, schema)
        for i in range(3):
            writer.add_message(channel, i * 1_000_000, b'{"name": ["a"], "position": [0.1]}', i)
        writer.finish()
    with pytest.raises(
        LogFormatError,
        match=f"^{path}: topic '/joint_states' uses message encoding '{encoding}'; cfest decodes cdr, ros1$",
    ):
        read_log(path, ["/joint_states"])
    (stats,) = inspect_log(path).topics
    assert (stats.msgtype, stats.count, stats.decoded, stats.encoding) == (
        JOINT_STATE,
        3,
        False,
        encoding,
    )
    console = Console(file=io.StringIO(), width=200, record=True)
    render_inspect(inspect_log(path), console)
    assert f"sensor_msgs/msg/JointState ({encoding}, not decoded)" in console.export_text()


def test_mcap_bag_is_read_as_its_mcap_file(
    written: dict[str, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A ROS 2 bag in one MCAP file is read by the MCAP reader (the same streams as through
    rosbags); a bag whose messages rosbag2 compressed goes through rosbags."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, Writer

    import cfest.logs.formats as formats
    from cfest.logs.rosbag2_log import STORAGES

    bag = written["ros2-mcap"]
    reference = formats.scan_log(bag)
    with monkeypatch.context() as patch:
        patch.setattr(formats, "scan_log", lambda *a, **k: pytest.fail("read through rosbags"))
        log = read_log(bag)
    assert log.format == "ros2-mcap" and log.path == bag and log.topics == reference.topics
    assert set(log.streams) == set(reference.raws)
    for topic, raw in reference.raws.items():
        assert_streams_equal(log.streams[topic], decode_stream(raw))

    compressed = tmp_path / "compressed"
    with Reader(bag) as reader:
        writer = Writer(compressed, version=8, storage_plugin=STORAGES["mcap"])
        writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
        with writer:
            out = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                               rihs01=c.digest) for c in reader.connections}  # fmt: skip
            for c, stamp, data in reader.messages():
                writer.write(out[c.id], stamp, data)
    assert formats._read_mcap_bag(compressed, None) is None
    log = read_log(compressed)
    for topic, raw in reference.raws.items():
        assert_streams_equal(log.streams[topic], decode_stream(raw))


_TIME_TEXT = st.one_of(
    st.text(alphabet="0123456789.+- e\t", min_size=0, max_size=24),
    st.builds(
        lambda s, w, f: f"{s}{w}.{f}",
        st.sampled_from(["", "-", "+", " ", "- "]),
        st.integers(0, 10**11).map(str),
        st.text(alphabet="0123456789", max_size=14),
    ),
    st.sampled_from(["1e9", "\u00a01.5", "\u0661.5", "9223372036.854775807", "9223372037.0"]),
)


@settings(max_examples=300, deadline=None)
@given(st.lists(_TIME_TEXT, min_size=1, max_size=6))
def test_csv_times_parse_as_the_exact_reader_does(texts: list[str]) -> None:
    """The vectorized column parser gives parse_ns's numbers, or its error."""
    import pyarrow as pa

    from cfest.logs.csv_columns import parse_ns, parse_ns_array

    try:
        want: np.ndarray | str = parse_ns(texts, "x.csv")
    except LogFormatError as err:
        want = str(err)
    try:
        got: np.ndarray | str = parse_ns_array(pa.array(texts, type=pa.string()), "x.csv")
    except LogFormatError as err:
        got = str(err)
    if isinstance(want, str):
        assert got == want
    else:
        assert isinstance(got, np.ndarray) and got.dtype == np.int64
        assert got.tolist() == want.tolist()


def test_csv_decimal_times_take_the_vectorized_path(monkeypatch: pytest.MonkeyPatch) -> None:
    import pyarrow as pa

    from cfest.logs import csv_columns

    monkeypatch.setattr(csv_columns, "parse_ns", lambda *a: pytest.fail("per-row parse"))
    texts = pa.array(["1700000000.123456789", "-0.5", " 2. ", ".0000000015", "3"])
    want = [1700000000123456789, -500000000, 2000000000, 2, 3000000000]
    assert csv_columns.parse_ns_array(texts, "x.csv").tolist() == want
    # Arrow's other layouts: 64-bit offsets, a slice, several chunks.
    large = pa.array(["x", *texts.to_pylist()], type=pa.large_string()).slice(1)
    assert csv_columns.parse_ns_array(large, "x.csv").tolist() == want
    chunked = pa.chunked_array([texts.slice(0, 2), texts.slice(2)])
    assert csv_columns.parse_ns_array(chunked, "x.csv").tolist() == want


def test_inspect_does_not_count_ignored_joints_as_extra(
    written: dict[str, Path], tmp_path: Path
) -> None:
    urdf = tmp_path / "robot.urdf"
    joints = "".join(f'<joint name="{j}" type="revolute"/>' for j in MODEL_JOINTS[:3])
    urdf.write_text(f'<robot name="r">{joints}<joint name="base_x" type="prismatic"/></robot>')
    base = robot_config()
    fields = {f: getattr(base, f) for f in base.__dataclass_fields__}
    plain = type(base)(**{**fields, "urdf": urdf})
    assert inspect_log(written["mcap"], plain).joints_extra == ("right_knee",)
    ignoring = type(base)(**{**fields, "urdf": urdf, "ignore_joints": ("right_knee",)})
    assert inspect_log(written["mcap"], ignoring).joints_extra == ()
