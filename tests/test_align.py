"""Tests of cfest.align: the alignment policies of its module docstring."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest
from conftest import (
    LOG_JOINTS,
    MODEL_JOINTS,
    T0_NS,
    clock,
    make_stream,
    raw_log,
    robot_config,
)

from cfest.align import MIN_DEJITTER_RUN, TimelineReport, align, alignment_notes, dejitter
from cfest.align_clean import _all_finite, _fit, clean_stream, medians
from cfest.align_resample import Resampler
from cfest.errors import ConfigError, DataError, ModelMismatch, TopicNotFound
from cfest.signals import BOOL, FLOAT64_MULTI_ARRAY, IMU, JOINT_STATE, SignalSet, Stream

MS = 1_000_000


def minimal_config(**topics: object):  # type: ignore[no-untyped-def]
    """Only joint states (plus what is given); no force sensors, no switches."""
    base = {
        "imu": None,
        "joint_commands": None,
        "joint_efforts": None,
        "contact_switches": {},
        "desired_forces": {},
        "base_pose": None,
        "base_twist": None,
        "base_accel": None,
        "true_joint_states": None,
    }
    config = robot_config(**{**base, **topics})
    fields = {f: getattr(config, f) for f in config.__dataclass_fields__}
    return type(config)(**{**fields, "force_sensors": ()})


def joint_states(
    t_ms: list[float], position: np.ndarray | None = None, topic: str = "/joint_states"
) -> Stream:
    t = T0_NS + np.round(np.asarray(t_ms) * MS).astype(np.int64)
    if position is None:
        position = np.arange(len(t) * 4, dtype=float).reshape(len(t), 4)
    return make_stream(topic, JOINT_STATE, {"position": position}, t, header_ns=t, names=LOG_JOINTS)


def aligned(streams: list[Stream], **topics: object) -> SignalSet:
    return align(raw_log(streams), minimal_config(**topics), MODEL_JOINTS)


def test_full_config_shapes(streams: list[Stream], config) -> None:  # type: ignore[no-untyped-def]
    """Every mapped signal lands on the joint-state clock with the documented shapes."""
    s = align(raw_log(streams), config, MODEL_JOINTS)
    t, j, c = len(s), len(MODEL_JOINTS), 2
    assert s.joint_position.shape == (t, j) and s.joint_effort.shape == (t, j)
    assert s.imu_orientation.shape == (t, 4) and s.command_acceleration.shape == (t, j)
    assert s.contact_switch.shape == (t, c) and s.contact_switch.dtype == bool
    assert s.force_sensor.shape == (t, c, 6) and np.isnan(s.force_sensor[:, 1]).all()
    assert s.desired_force.shape == (t, c, 3) and np.isnan(s.desired_force[:, 1]).all()
    assert set(s.truth) == {
        "base_position", "base_orientation", "base_linear_velocity", "base_angular_velocity",
        "base_linear_acceleration", "joint_position", "joint_velocity",
    }  # fmt: skip
    assert np.allclose(np.linalg.norm(s.imu_orientation, axis=1), 1.0)
    assert s.segments.tolist() == [[0, t]]
    assert s.reports[0].topic == "/joint_states"


def test_joints_reordered_and_mapped(streams: list[Stream], config) -> None:  # type: ignore[no-untyped-def]
    """Log joint columns are renamed by joint_map and reordered into model order."""
    s = align(raw_log(streams), config, MODEL_JOINTS)
    js = streams[0]
    perm = [LOG_JOINTS.index(n) for n in ("l_hip", "left_knee", "right_hip", "right_knee")]
    assert np.array_equal(s.joint_position, js.fields["position"][:, perm])
    assert np.array_equal(s.stamp_ns, dejitter(js.header_stamp_ns)[0])
    # A string names one model joint, not one per character.
    with pytest.raises(
        ModelMismatch,
        match=r"model joints missing from the log: none; .*model joints: \['left_hip'\]; to leave",
    ):
        align(raw_log(streams), config, "left_hip")


def test_dejitter_puts_jittery_stamps_on_their_clock() -> None:
    """Stamps jittered around a regular 1 kHz clock come back on it, to the nanosecond."""
    rng = np.random.default_rng(0)
    clock = 1_767_225_600_000_000_000 + np.arange(5000, dtype=np.int64) * 1_000_000
    jittered = clock + rng.integers(-50_000, 50_000, size=len(clock))
    regular, changed = dejitter(jittered)
    assert changed
    assert np.max(np.abs(regular - clock)) < 3_000  # 3 us: the fit's own error on 5000 samples
    assert np.all(np.diff(regular) > 0)


def test_dejitter_leaves_gaps_and_irregular_clocks_alone() -> None:
    """A run broken by a gap is fitted run by run; stamps that fit no line stay as logged."""
    clock = np.arange(200, dtype=np.int64) * 1_000_000
    clock[100:] += 80_000_000  # an 80 ms gap
    jittered = clock + np.tile([20_000, -20_000], 100)
    regular, changed = dejitter(jittered)
    assert changed and np.max(np.abs(regular - clock)) < 1_000
    steps = np.random.default_rng(1).integers(600_000, 1_400_000, size=500)
    irregular = np.cumsum(np.r_[0, steps]).astype(np.int64)  # a random walk off any line
    regular, changed = dejitter(irregular)
    assert not changed and np.array_equal(regular, irregular)


def test_force_sensor_sign(streams: list[Stream], config) -> None:  # type: ignore[no-untyped-def]
    """The sensor's sign (-1 here) is applied to force and torque."""
    s = align(raw_log(streams), config, MODEL_JOINTS)
    sensor = next(x for x in streams if x.topic == "/ground_truth/force/left_foot")
    expected = -np.interp(
        s.stamp_ns - T0_NS, sensor.header_stamp_ns - T0_NS, sensor.fields["force"][:, 0]
    )
    assert np.allclose(s.force_sensor[:, 0, 0], expected, rtol=0, atol=1e-12)


def test_duplicates_keep_first() -> None:
    """Duplicate stamps keep the first message and are counted."""
    position = np.arange(5 * 4, dtype=float).reshape(5, 4)
    s = aligned([joint_states([0, 2, 2, 4, 6], position)])
    assert s.stamp_ns.tolist() == [T0_NS + k * MS for k in (0, 2, 4, 6)]
    assert s.joint_position[1, 3] == position[1, LOG_JOINTS.index("right_knee")]
    assert s.reports[0].duplicates == 1


def test_clock_reset_remedy_follows_the_stamps() -> None:
    """The error suggests the other time source only where the stream has one."""
    t = T0_NS + np.array([0, 2, 4, 6, -2994, -2992, -2990], dtype=np.int64) * MS
    ones = {"data": np.ones(len(t))}
    stamped = make_stream("/s", IMU, {"angular_velocity": np.ones((len(t), 3))}, t)
    with pytest.raises(
        DataError, match=r"its log times jump back .*: time_source = \"header\" in robot"
    ):
        clean_stream(stamped, "log", max_back_s=0.05)
    with pytest.raises(DataError, match=r"its log times jump back .*\. Split the log at the reset"):
        clean_stream(make_stream("/b", BOOL, ones, t), "header", max_back_s=0.05)
    assert clean_stream(make_stream("/b", BOOL, ones, t), "header").report.out_of_order == 3


def test_out_of_order_sorted() -> None:
    """Out-of-order stamps are stably sorted and counted."""
    position = np.arange(5 * 4, dtype=float).reshape(5, 4)
    s = aligned([joint_states([0, 4, 2, 6, 8], position)])
    assert np.all(np.diff(s.stamp_ns) > 0)
    assert s.joint_position[:, 2].tolist() == position[[0, 2, 1, 3, 4], 0].tolist()
    assert s.reports[0].out_of_order == 1


def test_clock_reset_is_an_error_and_wild_stamps_are_not() -> None:
    """Stamps that jump back and go on from there are a reset; one that jumps away and back
    is a wild stamp (dropped by rule 6); small reorders are sorted."""
    ms = [0.0, 2, 4, 6, 8, 10, 12, 14]
    reset = ms[:4] + [m - 3000.0 for m in ms[4:]]  # set back 3 s after the 4th message
    with pytest.raises(
        DataError,
        match=r"^topic '/joint_states': its header stamps jump back 2\.998 s at message 5 of 8 "
        r"and go on from there: the clock was reset \(a simulation restarted\?\); sorting would "
        r"interleave two stretches of the log\. Stamp by the log times if they run on: "
        r'time_source = "log" in robot.toml$',
    ):
        aligned([joint_states(reset)])
    for wild in (1e6, -1e6):  # far ahead of, or behind, its neighbours
        s = aligned([joint_states([*ms[:4], wild, *ms[5:]])])
        assert len(s) == 7 and s.reports[0].isolated == 1
    for alone in ([1e6, *ms[1:]], [*ms[:-1], -1e6]):  # the first or last message alone
        assert len(aligned([joint_states(alone)])) == 7
    late = [0, 2, 4, 6, 8 - 40, 10, 12, 14]  # 40 ms late: within windows.max_gap_s, sorted
    assert aligned([joint_states(late)]).reports[0].out_of_order == 1


def test_non_finite_rows_dropped() -> None:
    """Rows with NaN or Inf joint positions leave the timeline and are counted."""
    position = np.ones((6, 4))
    position[1, 0] = np.nan
    position[4, 2] = np.inf
    s = aligned([joint_states([0, 2, 4, 6, 8, 10], position)])
    assert (s.stamp_ns - T0_NS).tolist() == [0, 4 * MS, 6 * MS, 10 * MS]
    assert isinstance(s.reports[0], TimelineReport) and s.reports[0].non_finite == 2
    assert s.segments.tolist() == [[0, 4]]


def test_too_few_samples() -> None:
    """A timeline left with fewer than 2 finite samples is a DataError saying why."""
    position = np.full((3, 4), np.nan)
    position[0] = 0.0
    with pytest.raises(
        DataError, match=r"'/joint_states' has 1 usable samples of 3 \(2 with NaN/Inf"
    ):
        aligned([joint_states([0, 2, 4], position)])


def test_gaps_split_segments() -> None:
    """A joint-state gap longer than max_gap_s (50 ms) splits the timeline."""
    s = aligned([joint_states([0, 2, 4, 100, 102, 300, 302])])
    assert s.segments.tolist() == [[0, 3], [3, 5], [5, 7]]


def test_gap_of_another_stream_splits_and_drops() -> None:
    """Timeline samples inside another stream's long gap are dropped; the timeline splits there."""
    js = joint_states(list(range(0, 202, 2)))
    imu_ms = [*range(0, 61, 2), *range(140, 203, 2)]
    t = T0_NS + np.asarray(imu_ms, dtype=np.int64) * MS
    n = len(t)
    imu = make_stream(
        "/imu",
        IMU,
        {"angular_velocity": np.ones((n, 3)), "linear_acceleration": np.ones((n, 3))},
        t,
        header_ns=t,
    )
    s = aligned([js, imu], imu="/imu")
    ms = (s.stamp_ns - T0_NS) // MS
    assert not np.any((ms > 60) & (ms < 140))
    assert s.segments.tolist() == [[0, 31], [31, len(s)]]


def test_zero_orientations_are_absent() -> None:
    """An IMU orientation of (0, 0, 0, 0) is no orientation: in every message, the IMU has
    none (the gyro and accelerometer are kept); in some, those messages are dropped."""
    js = joint_states(list(range(0, 41, 2)))
    t = T0_NS + np.arange(-2, 43, 1, dtype=np.int64) * MS
    ramp = ((t - T0_NS) / MS)[:, None] * np.array([1.0, -2.0, 0.5])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (len(t), 1))
    fields = {"angular_velocity": ramp, "linear_acceleration": ramp}
    none = make_stream("/imu", IMU, {**fields, "orientation": 0 * quat}, t, header_ns=t)
    s = aligned([js, none], imu="/imu")
    assert s.imu_orientation is None
    assert np.array_equal(
        s.imu_angular_velocity,
        aligned(
            [js, make_stream("/imu", IMU, fields, t, header_ns=t)], imu="/imu"
        ).imu_angular_velocity,
    )
    assert alignment_notes(s) == [
        "topic '/imu': orientation (0, 0, 0, 0) in every message: taken as not logged "
        "(REP 145 marks that with orientation_covariance[0] = -1)"
    ]
    quat[20:23] = 0.0  # three messages at 18-20 ms
    some = make_stream("/imu", IMU, {**fields, "orientation": quat}, t, header_ns=t)
    s = aligned([js, some], imu="/imu")
    assert np.array_equal(s.imu_orientation, np.tile([0.0, 0.0, 0.0, 1.0], (len(s), 1)))
    assert alignment_notes(s) == ["topic '/imu': 3 messages with orientation (0, 0, 0, 0) dropped"]
    assert s.reports[1].non_finite == 3 and s.reports[1].zero_orientation == 3


def test_linear_interpolation_exact_on_ramps() -> None:
    """Continuous signals are interpolated linearly: a ramp sampled elsewhere is reproduced."""
    js = joint_states(list(range(0, 41, 2)))
    t = T0_NS + np.arange(-3, 46, 3, dtype=np.int64) * MS
    ramp = ((t - T0_NS) / MS)[:, None] * np.array([1.0, -2.0, 0.5])
    imu = make_stream(
        "/imu", IMU, {"angular_velocity": ramp, "linear_acceleration": ramp}, t, header_ns=t
    )
    s = aligned([js, imu], imu="/imu")
    want = ((s.stamp_ns - T0_NS) / MS)[:, None] * np.array([1.0, -2.0, 0.5])
    assert np.allclose(s.imu_angular_velocity, want, rtol=0, atol=1e-9)
    assert s.imu_orientation is None


def test_bool_switches_hold_previous_value() -> None:
    """Contact switches take the previous value (zero-order hold), never an interpolated one."""
    js = joint_states([0, 2, 4, 6, 8, 10])
    t = T0_NS + np.array([0, 5, 9], dtype=np.int64) * MS
    left = make_stream("/l", BOOL, {"data": np.array([1.0, 0.0, 1.0])}, t)
    right = make_stream("/r", BOOL, {"data": np.array([0.0, 1.0, 1.0])}, t)
    s = aligned([js, left, right], contact_switches={"left_foot": "/l", "right_foot": "/r"})
    assert s.contact_switch[:, 0].tolist() == [True, True, True, False, False, True]
    assert s.contact_switch[:, 1].tolist() == [False, False, False, True, True, True]


def _sim_clock_log(delay_ms: float) -> list[Stream]:
    """Joint states stamped by a clock `delay_ms` behind the recorder's; headerless switches."""
    log_ms = [0, 2, 4, 6, 8, 10]
    js = joint_states(log_ms)
    js = Stream(js.topic, js.msgtype, js.log_time_ns, js.log_time_ns - round(delay_ms * MS),
                js.fields, js.names)  # fmt: skip
    t = T0_NS + np.array([0, 5, 9], dtype=np.int64) * MS
    left = make_stream("/l", BOOL, {"data": np.array([1.0, 0.0, 1.0])}, t)
    right = make_stream("/r", BOOL, {"data": np.array([0.0, 1.0, 1.0])}, t)
    return [js, left, right]


def test_log_times_moved_onto_another_header_clock() -> None:
    """Switches stamped by the recorder line up with joint states stamped in simulated time."""
    switches = {"contact_switches": {"left_foot": "/l", "right_foot": "/r"}}
    behind_ms = 1.7e12 - 0.2  # simulated time starts near 0; the recorder adds 0.2 ms
    s = aligned(_sim_clock_log(behind_ms), **switches)
    assert s.contact_switch[:, 0].tolist() == [True, True, True, False, False, True]
    reports = {r.topic: r for r in s.reports}
    assert reports["/l"].clock_shift_s == pytest.approx(-behind_ms * 1e-3, abs=1e-6)
    assert reports["/joint_states"].clock_shift_s == 0.0
    assert alignment_notes(s)[0] == (
        "topic '/l': no header stamps; its log times were moved onto the header clock by "
        "-1700000000.000 s (the joint states' median header-minus-log offset)"
    )
    # The recorder's own delay (within windows.max_gap_s) is left alone...
    near = aligned(_sim_clock_log(1.0), **switches)
    assert [r.clock_shift_s for r in near.reports] == [0.0, 0.0, 0.0] and not alignment_notes(near)
    assert near.contact_switch[:, 0].tolist() == [True, True, True, False, False, True]
    # ...and so is everything under time_source = "log".
    config = minimal_config(**switches)
    fields = {f: getattr(config, f) for f in config.__dataclass_fields__}
    by_log = type(config)(**{**fields, "time_source": "log"})
    s = align(raw_log(_sim_clock_log(behind_ms)), by_log, MODEL_JOINTS)
    assert s.contact_switch[:, 0].tolist() == [True, True, True, False, False, True]
    assert not alignment_notes(s)


def test_streams_on_other_clocks_are_named_as_such() -> None:
    """A stamped stream on another clock than the timeline's fails with a hint at the clocks."""
    js = joint_states(list(range(0, 41, 2)))
    t = T0_NS + np.arange(0, 44, 2, dtype=np.int64) * MS
    ones = np.ones((len(t), 3))
    fields = {"angular_velocity": ones, "linear_acceleration": ones}
    imu = make_stream("/imu", IMU, fields, t, header_ns=t - 3600 * 10**9)  # an hour behind
    with pytest.raises(DataError, match=r"spans -3600\.000 to -3599\.958 s .*do not overlap at all: "
                       r"are they stamped by different clocks\? time_source = \"log\""):  # fmt: skip
        aligned([js, imu], imu="/imu")
    late = make_stream("/imu", IMU, fields, t + 10 * MS, header_ns=t + 10 * MS)
    with pytest.raises(DataError, match=r"past a stream's ends$"):  # overlapping: no clock hint
        aligned([js, late], imu="/imu")


def test_edges_hold_within_two_periods_else_error() -> None:
    """A stream starting within 2 sample periods is held; one starting later is a DataError."""
    js = joint_states(list(range(0, 41, 2)))

    def imu(start_ms: int) -> Stream:
        t = T0_NS + np.arange(start_ms, 44, 2, dtype=np.int64) * MS
        ones = np.ones((len(t), 3))
        return make_stream(
            "/imu", IMU, {"angular_velocity": ones, "linear_acceleration": ones}, t, header_ns=t
        )

    assert aligned([js, imu(3)], imu="/imu").imu_angular_velocity.shape == (21, 3)
    with pytest.raises(
        DataError,
        match=r"'/imu' spans 0.010 to 0.042 s but the joint-state timeline spans 0.000 to 0.040 s",
    ):
        aligned([js, imu(10)], imu="/imu")


def test_zero_header_stamps_use_log_time() -> None:
    """A stream whose header stamps are all zero is placed by its log times."""
    js = joint_states(list(range(0, 21, 2)))
    t = js.log_time_ns
    cmd = make_stream(
        "/cmd", FLOAT64_MULTI_ARRAY, {"data": np.tile(np.arange(4.0), (len(t), 1))}, t
    )
    s = aligned([js, cmd], joint_commands="/cmd", command_joints=LOG_JOINTS)
    assert np.array_equal(s.command_position[0], [2.0, 3.0, 0.0, 1.0])


def test_float64_array_command_needs_joint_order() -> None:
    """A Float64MultiArray command without topics.command_joints is a ConfigError."""
    js = joint_states([0, 2, 4])
    cmd = make_stream("/cmd", FLOAT64_MULTI_ARRAY, {"data": np.zeros((3, 4))}, js.log_time_ns)
    with pytest.raises(
        ConfigError, match=r"'/cmd' is std_msgs/msg/Float64MultiArray, which names no joints"
    ):
        aligned([js, cmd], joint_commands="/cmd")
    with pytest.raises(
        ModelMismatch, match=r"'/cmd' has 4 values per message but topics.command_joints names 2"
    ):
        aligned([js, cmd], joint_commands="/cmd", command_joints=("l_hip", "left_knee"))


def test_joint_mismatch_lists_both_sides() -> None:
    """A model joint missing from the log, or an extra log joint, names both sides."""
    with pytest.raises(
        ModelMismatch,
        match=r"model joints missing from the log: \['ankle'\]; log joints not in the model: none",
    ):
        align(raw_log([joint_states([0, 2])]), minimal_config(), (*MODEL_JOINTS, "ankle"))
    with pytest.raises(
        ModelMismatch,
        match=r"log joints not in the model: \['right_knee'\]; log joints \(URDF names",
    ):
        align(raw_log([joint_states([0, 2])]), minimal_config(), MODEL_JOINTS[:3])


def test_ignore_joints_leaves_out_log_joints_the_urdf_lacks() -> None:
    """An extra log joint is refused with a hint at ignore_joints, and left out when listed."""
    position = np.arange(2 * 4, dtype=float).reshape(2, 4)
    log = raw_log([joint_states([0, 2], position)])
    model = MODEL_JOINTS[:3]  # the log's fourth joint, right_knee, is the extra one
    with pytest.raises(
        ModelMismatch,
        match=r"log joints not in the model: \['right_knee'\]; .*; to leave out log joints the "
        r"URDF lacks, list them in ignore_joints$",
    ):
        align(log, minimal_config(), model)
    config = minimal_config()
    fields = {f: getattr(config, f) for f in config.__dataclass_fields__}
    ignoring = type(config)(**{**fields, "ignore_joints": ("right_knee",)})
    s = align(log, ignoring, model)
    assert s.joint_names == model
    mapped = [config.urdf_joint_name(j) for j in LOG_JOINTS]  # l_hip is left_hip
    np.testing.assert_array_equal(s.joint_position, position[:, [mapped.index(j) for j in model]])
    with pytest.raises(ModelMismatch, match=r"model joints missing from the log: \['ankle'\]"):
        align(log, ignoring, (*MODEL_JOINTS, "ankle"))  # it does not excuse a missing joint


def test_missing_mapped_topic() -> None:
    """A mapped topic absent from the log is TopicNotFound naming its role and the topics."""
    with pytest.raises(
        TopicNotFound,
        match=r"topic '/imu' \(topics.imu\) not in log memory.mcap; topics: /joint_states",
    ):
        aligned([joint_states([0, 2])], imu="/imu")


def test_jitter_reported() -> None:
    """Jitter of a stream's stamps is reported in its StreamReport."""
    t = clock(200, 500, jitter_s=1e-4, seed=3)
    js = make_stream(
        "/joint_states",
        JOINT_STATE,
        {"position": np.zeros((200, 4))},
        t,
        header_ns=t,
        names=LOG_JOINTS,
    )
    report = aligned([js]).reports[0]
    assert report.count == 200 and report.rate_hz == pytest.approx(500, rel=0.02)
    assert 5e-5 < report.jitter_s < 1.5e-4


def _numpy_linear(
    src: np.ndarray, t: np.ndarray, values: np.ndarray, quaternion: bool
) -> np.ndarray:
    """Linear interpolation as array expressions (`cfest.align_resample` docstring)."""
    i = np.clip(np.searchsorted(src, t, side="right") - 1, 0, len(src) - 2)
    w = np.clip((t - src[i]) / (src[i + 1] - src[i]), 0.0, 1.0)
    v0, v1 = values[i], values[np.minimum(i + 1, len(values) - 1)]
    if quaternion:
        v1 = np.where(np.sum(v0 * v1, axis=1, keepdims=True) < 0, -v1, v1)
    ww = w[:, None]
    out = np.where(ww == 0.0, v0, np.where(ww == 1.0, v1, v0 + ww * (v1 - v0)))
    if quaternion:
        inner = (w > 0) & (w < 1)
        out[inner] /= np.linalg.norm(out[inner], axis=1, keepdims=True)
    return out


def test_resampling_gives_numpys_bits() -> None:
    """The compiled interpolation equals the array expressions bit for bit: ramps, held
    edges, samples on source stamps, quaternion sign flips, column order and sign."""
    rng = np.random.default_rng(4)
    src = T0_NS + np.cumsum(rng.integers(700_000, 1_300_000, size=3000))
    t = rng.integers(src[0] - 900_000, src[-1] + 900_000, size=2500)
    t = np.unique(np.concatenate([t, src[::60]]))  # some samples on source stamps
    values = rng.normal(size=(len(src), 4)) * 10.0 ** rng.integers(-6, 6, size=(len(src), 4))
    quat = rng.normal(size=(len(src), 4))
    stream = make_stream("/s", IMU, {"angular_velocity": values, "orientation": quat}, src)
    clean = clean_stream(stream, "log", regularize=False)
    rs = Resampler(t)
    for name, q in (("angular_velocity", False), ("orientation", True)):
        want = _numpy_linear(src, t, stream.fields[name], q)
        assert np.array_equal(rs.linear(clean, name, q).view(np.uint64), want.view(np.uint64))
    order = np.array([2, 0, 3])
    out = np.full((len(t), 5), np.nan)
    rs.linear(clean, "angular_velocity", cols=order, out=out[:, 1:4], sign=-1.0)
    want = -_numpy_linear(src, t, values, False)[:, order]
    assert np.array_equal(out[:, 1:4], want) and np.isnan(out[:, [0, 4]]).all()


@pytest.mark.parametrize("n", [1, 2, 7, 1000, 1001])
def test_medians_are_numpys(n: int) -> None:
    """Both medians of the stamp steps (ns and s) equal np.median's, bit for bit."""
    steps = np.random.default_rng(n).integers(1, 3_000_000, size=n)
    assert medians(steps) == (float(np.median(steps)), float(np.median(steps * 1e-9)))


def _fitted_per_run(t: np.ndarray) -> tuple[np.ndarray, bool]:
    """Rule 7 written out: every long regular run fitted by np.polyfit."""
    steps = np.diff(t)
    median = float(np.median(steps))
    breaks = np.flatnonzero((steps > 1.5 * median) | (steps < 0.5 * median)) + 1
    out, changed = t.copy(), False
    for start, stop in zip(np.r_[0, breaks], np.r_[breaks, len(t)], strict=True):
        if stop - start < MIN_DEJITTER_RUN:
            continue
        index = np.arange(stop - start, dtype=np.float64)
        local = (t[start:stop] - t[start]).astype(np.float64)
        slope, offset = np.polyfit(index, local, 1)
        line = offset + slope * index
        if np.max(np.abs(line - local)) < 0.25 * median:
            fitted = t[start] + np.round(line).astype(np.int64)
            changed = changed or not np.array_equal(fitted, t[start:stop])
            out[start:stop] = fitted
    if not changed or np.any(np.diff(out) <= 0):
        return t, False
    return out, True


def test_dejitter_equals_fitting_every_run() -> None:
    """Skipping the fit of runs already on a regular clock changes nothing: jittered,
    regular, gapped and too-short runs come out as fitting every run gives."""
    rng = np.random.default_rng(5)
    regular = np.arange(3000, dtype=np.int64) * 1_000_000
    jittered = regular + rng.integers(-40_000, 40_000, size=len(regular))
    mixed = np.concatenate([jittered[:1000], regular[1000:2000] + 50_000_000,
                            jittered[2000:2010] + 90_000_000, regular[2010:] + 90_000_000])  # fmt: skip
    for t in (regular, jittered, mixed, T0_NS + jittered):
        got, changed = dejitter(t)
        want, want_changed = _fitted_per_run(t)
        assert changed == want_changed and np.array_equal(got, want)


def _exact_line(t: np.ndarray) -> np.ndarray:
    """The least-squares line through the stamps, in exact rational arithmetic, rounded
    half to even as np.round does."""
    n, y = len(t), [int(v - t[0]) for v in t]
    s_i, s_ii = n * (n - 1) // 2, (n - 1) * n * (2 * n - 1) // 6
    s_y, s_iy = sum(y), sum(i * v for i, v in enumerate(y))
    den = n * s_ii - s_i * s_i
    slope, offset = Fraction(n * s_iy - s_i * s_y, den), Fraction(s_y * s_ii - s_i * s_iy, den)
    return t[0] + np.array([round(offset + slope * i) for i in range(n)], dtype=np.int64)


@pytest.mark.parametrize("n", [MIN_DEJITTER_RUN, 3000, 60_000])
def test_fitted_line_is_exact(n: int) -> None:
    """The fitted stamps are the exact least-squares line rounded, on long runs of large
    stamps too (where np.polyfit's rounding errors move some stamps by 1 ns)."""
    rng = np.random.default_rng(n)
    t = T0_NS + np.arange(n, dtype=np.int64) * 1_000_037 + rng.integers(-90_000, 90_000, n)
    assert np.array_equal(_fit(t, 1e6), _exact_line(t))
    assert _fit(t, 1.5e5) is None  # a stamp is 90 us off its line: more than a quarter period


def test_finite_check() -> None:
    """NaN and both infinities are caught anywhere; extreme finite values are not."""
    values = np.array([[1e308, -1e308], [5e-324, -0.0]])
    assert _all_finite(values) and _all_finite(np.zeros((0, 3)))
    for bad in (np.nan, np.inf, -np.inf):
        big = np.ones((5000, 3))
        big[4321, 1] = bad
        assert not _all_finite(big) and not _all_finite(big[:, 1])
