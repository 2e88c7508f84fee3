"""A joint-state topic that several nodes publish to, each naming its own joints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import BIPED

from cfest.align import align, alignment_notes
from cfest.align_merge import interpolate
from cfest.cli import main
from cfest.config import load_config
from cfest.logs import config_topics, read_log
from cfest.logs.mcap_log import write_mcap
from cfest.logs.rosbag1_log import write_ros1
from cfest.logs.rosbag2_log import write_ros2
from cfest.model import load_model
from cfest.pipeline import EstimateOptions, run_estimate
from cfest.signals import Stream


def _subset(stream: Stream, joints: list[int], rows: np.ndarray) -> Stream:
    """The messages `rows` of a joint-state stream, naming only the joints `joints`."""
    return Stream(
        stream.topic,
        stream.msgtype,
        stream.log_time_ns[rows],
        stream.header_stamp_ns[rows],
        {k: v[rows][:, joints] for k, v in stream.fields.items()},
        tuple(stream.names[j] for j in joints),
        stream.frame_id,
    )


def _write(path: Path, streams: list[Stream]) -> Path:
    """Streams in the format the path names; streams may share a topic (several publishers)."""
    if path.suffix == ".mcap":
        write_mcap(path, streams, overwrite=True)
    elif path.suffix == ".bag":
        write_ros1(path, streams, overwrite=True)
    else:
        write_ros2(path, streams, storage=path.name.rsplit("_", 1)[1], overwrite=True)
    return path


@pytest.fixture(scope="module")
def sample() -> tuple[Path, dict[str, Stream]]:
    path = Path(__file__).parents[1] / "sample_logs" / "jog_1.0ms_realistic.mcap"
    return path, read_log(path, list(read_log(path, ["/joint_states"]).topics)).streams


def _split_log(
    tmp_path: Path, streams: dict[str, Stream], legs: list[list[int]], rates=None, name="split.mcap"
) -> Path:
    """The log with /joint_states from one publisher per joint list (every `rate`-th message)."""
    js = streams["/joint_states"]
    n = len(js)
    parts = [
        _subset(js, joints, np.arange(0, n, step))
        for joints, step in zip(legs, rates or [1] * len(legs), strict=True)
    ]
    others = [s for t, s in streams.items() if t != "/joint_states"]
    return _write(tmp_path / name, [*parts, *others])


@pytest.mark.parametrize("name", ["split.mcap", "split.bag", "split_mcap", "split_sqlite3"])
def test_one_publisher_per_leg_estimates_as_one(tmp_path: Path, sample, name: str) -> None:
    """Left and right legs' joints from two publishers at the same instants: the same forces,
    in each log format."""
    path, streams = sample
    names = streams["/joint_states"].names
    left = [j for j, n in enumerate(names) if n.startswith("left")]
    right = [j for j, n in enumerate(names) if not n.startswith("left")]
    assert left and right
    split = _split_log(tmp_path, streams, [right, left], name=name)
    got = read_log(split, ["/joint_states"]).streams["/joint_states"]
    assert len(got.parts) == 1 and {*got.names, *got.parts[0].names} == set(names)

    robot = load_model(load_config(BIPED))
    options = EstimateOptions(references=False)
    want = run_estimate(path, robot, options).forces
    have = run_estimate(split, robot, options)
    assert np.array_equal(have.forces.stamp_ns, want.stamp_ns)
    assert np.allclose(have.forces.total_force_world, want.total_force_world, atol=1e-9)
    note = next(n for n in alignment_notes(have.signals) if "joint sets" in n)
    assert "topic '/joint_states': 2 joint sets (publishers): the largest, 2 joints in" in note
    assert f"{[names[j] for j in left]} in {len(got.parts[0])} messages" in note


def test_a_slower_publisher_is_interpolated(tmp_path: Path, sample) -> None:
    """One knee at a fifth of the rate: its position is interpolated between its messages
    (a tenth of holding its last value's error), and the timeline is the main set's."""
    _, streams = sample
    js = streams["/joint_states"]
    knee = js.names.index(next(n for n in js.names if "knee" in n))
    rest = [j for j in range(len(js.names)) if j != knee]
    split = _split_log(tmp_path, streams, [rest, [knee]], rates=[1, 5])
    config = load_config(BIPED)
    joints = load_model(config).joint_names
    signals = align(read_log(split, config_topics(config)), config, joints)
    assert len(js) - 5 < len(signals) <= len(js)  # only the knee's last samples are past its end
    want = js.fields["position"][:, knee]
    at = np.searchsorted(js.log_time_ns, signals.stamp_ns)
    got = signals.joint_position[:, joints.index(config.urdf_joint_name(js.names[knee]))]
    own = at % 5 == 0  # the knee's own messages: its values as logged
    assert np.array_equal(got[own], want[at[own]])
    error = got[~own] - want[at[~own]]
    held = want[at[~own] - at[~own] % 5] - want[at[~own]]  # the last value held instead
    rms = np.sqrt(np.mean(error**2))  # 0.35 mrad, the sensor noise's order; holding: 12 mrad
    assert 0 < rms < 1e-3 and rms < 0.1 * np.sqrt(np.mean(held**2))


def test_a_needed_joint_is_not_held_across_its_publishers_gap(tmp_path: Path, sample) -> None:
    """A 0.5 s silence of the publisher of a model joint drops those samples (the log splits),
    rather than hold the joint still."""
    _, streams = sample
    js = streams["/joint_states"]
    rows = np.arange(len(js))
    t = (js.log_time_ns - js.log_time_ns[0]) * 1e-9
    quiet = (t > 2.0) & (t < 2.5)
    split = _write(
        tmp_path / "gap.mcap",
        [
            _subset(js, list(range(1, len(js.names))), rows),
            _subset(js, [0], rows[~quiet]),
            *(s for k, s in streams.items() if k != "/joint_states"),
        ],
    )
    config = load_config(BIPED)
    signals = align(read_log(split, config_topics(config)), config, load_model(config).joint_names)
    kept = (signals.stamp_ns - js.log_time_ns[0]) * 1e-9
    assert not np.any((kept > 2.001) & (kept < 2.499))
    assert len(signals.segments) == 2


def test_a_missing_joint_still_names_the_sets(tmp_path: Path, sample, capsys) -> None:
    """A model joint no publisher names is the usual mismatch error, listing every set's joints."""
    _, streams = sample
    js = streams["/joint_states"]
    n = len(js)
    split = _write(
        tmp_path / "missing.mcap",
        [
            _subset(js, list(range(2, len(js.names))), np.arange(n)),
            _subset(js, [1], np.arange(0, n, 2)),
            *(s for k, s in streams.items() if k != "/joint_states"),
        ],
    )
    code = main(["estimate", str(split), "--robot", str(BIPED), "-o", str(tmp_path / "o.parquet")])
    err = capsys.readouterr().err
    assert code != 0 and err.startswith("error: ")
    assert js.names[1] in err and js.names[0] in err  # found in the second set; missing
    assert not (tmp_path / "o.parquet").exists()


def test_messages_in_another_order_are_one_set() -> None:
    """The same joints named in another order are the same publisher's set, reordered."""
    from conftest import make_stream
    from test_logs import _joint_state_bytes, _raw

    from cfest.logs.messages import decode_stream
    from cfest.signals import JOINT_STATE

    rows = [
        _joint_state_bytes(["a", "b"], [1.0, 2.0], [3.0, 4.0]),
        _joint_state_bytes(["b", "a"], [6.0, 5.0], [8.0, 7.0]),
    ]
    raw = _raw(make_stream("/js", JOINT_STATE, {}, np.array([1, 2])), "cdr", rows)
    got = decode_stream(raw)
    assert got.names == ("a", "b") and got.parts == ()
    assert np.array_equal(got.fields["position"], [[1.0, 2.0], [5.0, 6.0]])
    assert np.array_equal(got.fields["velocity"], [[3.0, 4.0], [7.0, 8.0]])


def test_interpolate_gaps_and_edges() -> None:
    times = np.array([0, 10, 20, 100], dtype=np.int64)
    values = np.array([0.0, 1.0, np.nan, 9.0])
    at = np.array([-5, 0, 5, 10, 15, 50, 100, 105], dtype=np.int64)
    held = interpolate(at, times, values, None)
    assert np.allclose(
        held, [0, 0, 0.5, 1, 1 + 8 * 5 / 90, 1 + 8 * 40 / 90, 9, 9]
    )  # NaN passed over
    cut = interpolate(at, times, values, 30)
    assert np.allclose(cut, [np.nan, 0, 0.5, 1, np.nan, np.nan, 9, np.nan], equal_nan=True)
    shuffled = interpolate(at, times[::-1], values[::-1], None)
    assert np.allclose(shuffled, held)
