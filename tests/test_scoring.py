"""Tests of scoring: sensor frames, windows, metrics, log scores and the gate."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from cfest.batch import BatchScore, LogEntry, gate
from cfest.config import load_config
from cfest.errors import DataError, UsageError
from cfest.forces import ForceEstimate
from cfest.model import RobotModel, load_model
from cfest.pipeline import EstimateResult
from cfest.scoring import (
    WINDOWS,
    force_metrics,
    measured_force_world,
    score_estimate,
    score_windows,
    total_windows,
)
from cfest.signals import SignalSet
from cfest.state import RobotState

MS = 1_000_000  # one millisecond [ns]

_LINK = (
    '<link name="{name}"><inertial><mass value="{mass}"/><origin xyz="0 0 0"/>'
    '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>'
)
_JOINT = (
    '<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
    '<origin xyz="{xyz}"/><axis xyz="{axis}"/>'
    '<limit lower="-10" upper="10" effort="1" velocity="1"/></joint>'
)
_FIXED = (
    '<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
    '<origin xyz="0 0 -0.5"/></joint>'
)


def tiny_urdf(planar: bool) -> str:
    """A 12 kg body with two one-joint legs (hips about y); planar: on x and z sliders."""
    parts = ['<robot name="tiny">']
    if planar:
        parts += ['<link name="root"/>', _LINK.format(name="slider", mass=0.0)]
        parts.append(
            _JOINT.format(
                name="base_x",
                kind="prismatic",
                parent="root",
                child="slider",
                xyz="0 0 0",
                axis="1 0 0",
            )
        )
        parts.append(
            _JOINT.format(
                name="base_z",
                kind="prismatic",
                parent="slider",
                child="body",
                xyz="0 0 0",
                axis="0 0 1",
            )
        )
    parts.append(_LINK.format(name="body", mass=10.0))
    for side, y in (("left", 0.1), ("right", -0.1)):
        parts.append(_LINK.format(name=f"{side}_leg", mass=1.0))
        parts.append(
            _JOINT.format(
                name=f"{side}_hip",
                kind="revolute",
                parent="body",
                child=f"{side}_leg",
                xyz=f"0 {y} 0",
                axis="0 1 0",
            )
        )
        parts.append(f'<link name="{side}_foot"/>')
        parts.append(
            _FIXED.format(name=f"{side}_ankle", parent=f"{side}_leg", child=f"{side}_foot")
        )
    return "\n".join([*parts, "</robot>"])


def tiny_robot(tmp_path: Path, planar: bool = True, right_frame: str = "world") -> RobotModel:
    """The tiny robot, its sensors in the world (right: `right_frame`), 3/2 ms windows."""
    (tmp_path / "tiny.urdf").write_text(tiny_urdf(planar))
    base = (
        '[base]\nkind = "planar"\nlink = "body"\njoints = ["base_x", "base_z"]\n'
        if planar
        else '[base]\nkind = "free_flyer"\nlink = "body"\n'
    )
    contacts = "".join(
        f'[[contacts]]\nname = "{s}_foot"\nframe = "{s}_foot"\n' for s in ("left", "right")
    )
    sensors = (
        f'[[force_sensors]]\ncontact = "left_foot"\ntopic = "/f/l"\n'
        f'[[force_sensors]]\ncontact = "right_foot"\ntopic = "/f/r"\nframe = "{right_frame}"\n'
    )
    windows = "[windows]\ntouchdown_s = 0.003\nliftoff_s = 0.002\nstance_fraction = 0.1\n"
    topics = '[topics]\njoint_states = "/js"\n'
    text = f'name = "tiny"\nurdf = "tiny.urdf"\n{base}{contacts}{topics}{sensors}{windows}'
    (tmp_path / "robot.toml").write_text(text)
    return load_model(load_config(tmp_path / "robot.toml"))


def sensor_pattern() -> np.ndarray:
    """(20, 2, 3) sensor forces of the hand-counted window case (module tests below)."""
    fz = np.zeros((20, 2))
    fz[2:10, 0] = fz[12:20, 0] = 50.0
    fz[0:6, 1] = fz[16:18, 1] = 50.0
    fz[10, 1] = 10.0  # exactly the 10 N threshold of weight 100, fraction 0.1: not stance
    fz[15, 1] = np.nan  # the right sensor drops one sample
    out = np.zeros((20, 2, 3))
    out[:, :, 2] = fz
    out[15, 1] = np.nan
    return out


def make_result(
    robot: RobotModel,
    measured: np.ndarray,
    *,
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    desired_offset: float | None = None,
    rows: slice = slice(None),
    contacts: tuple[str, ...] = ("left_foot", "right_foot"),
    method: str = "paper",
    path: str = "log.mcap",
) -> EstimateResult:
    """A result whose left-foot estimate is the sensor plus `offset`, the right foot exact."""
    t = len(measured)
    stamp = np.arange(t, dtype=np.int64) * MS + 5 * 10**9
    sensor = np.concatenate([measured, np.zeros_like(measured)], axis=2)
    desired = None if desired_offset is None else measured + np.array([0.0, 0.0, desired_offset])
    signals = SignalSet(
        stamp_ns=stamp,
        joint_names=robot.joint_names,
        contact_names=("left_foot", "right_foot"),
        joint_position=np.zeros((t, len(robot.joint_names))),
        force_sensor=sensor,
        desired_force=desired,
    )
    q = np.zeros((t, robot.nq))
    if robot.is_free_flyer:
        q[:, 6] = 1.0
    state = RobotState(
        stamp_ns=stamp,
        q=q,
        v=np.zeros((t, robot.nv)),
        a=np.zeros((t, robot.nv)),
        contact=np.zeros((t, 2), bool),
        base_linear_acceleration_world=np.zeros((t, 3)),
        base_linear_velocity_world=np.zeros((t, 3)),
    )
    split = np.nan_to_num(measured) + np.array([[offset, (0.0, 0.0, 0.0)]])
    cols = [("left_foot", "right_foot").index(c) for c in contacts]
    split = split[rows][:, cols]
    n = len(split)
    forces = ForceEstimate(
        stamp_ns=stamp[rows],
        contact_names=contacts,
        total_force_world=np.nan_to_num(measured).sum(axis=1)[rows] + np.array(offset),
        total_moment_world=np.zeros((n, 3)),
        contact_force_world=split,
        observable=np.ones((n, len(contacts)), bool),
        split_force_world=split,
        contact=np.ones((n, len(contacts)), bool),
        touchdown=np.zeros((n, len(contacts)), bool),
        method=method,
    )
    return EstimateResult(path=Path(path), robot=robot, signals=signals, state=state, forces=forces)


def samples(mask: np.ndarray) -> set[int]:
    return set(np.flatnonzero(mask).tolist())


# --- windows ---------------------------------------------------------------------------------


@pytest.fixture
def windows() -> dict[str, np.ndarray]:
    from cfest.config import WindowConfig

    stamp = np.arange(20, dtype=np.int64) * MS
    cfg = WindowConfig(touchdown_s=0.003, liftoff_s=0.002, stance_fraction=0.1)
    return score_windows(sensor_pattern(), None, stamp, cfg, weight=100.0)


def test_stance_is_strictly_above_the_threshold(windows: dict[str, np.ndarray]) -> None:
    """Stance is normal force > fraction * weight; NaN and exactly-threshold samples are out."""
    assert samples(windows["stance"][:, 0]) == {*range(2, 10), *range(12, 20)}
    assert samples(windows["stance"][:, 1]) == {*range(0, 6), 16, 17}


def test_touchdown_window_counts_from_the_rising_edge(windows: dict[str, np.ndarray]) -> None:
    """3 ms at 1 kHz: the touchdown sample and the next two; no window without a seen edge."""
    assert samples(windows["touchdown"][:, 0]) == {2, 3, 4, 12, 13, 14}
    # right: stance from the log's start and stance after a NaN sample have no seen touchdown
    assert samples(windows["touchdown"][:, 1]) == set()


def test_liftoff_window_counts_back_from_the_falling_edge(windows: dict[str, np.ndarray]) -> None:
    """2 ms: the last stance sample and the one before; no window when the log ends in stance."""
    assert samples(windows["liftoff"][:, 0]) == {8, 9}
    assert samples(windows["liftoff"][:, 1]) == {4, 5, 16, 17}


def test_headline_single_stance_and_flight(windows: dict[str, np.ndarray]) -> None:
    """Headline = stance minus both windows; single stance = headline alone in stance; flight."""
    assert samples(windows["headline"][:, 0]) == {5, 6, 7, *range(15, 20)}
    assert samples(windows["headline"][:, 1]) == {0, 1, 2, 3}
    assert samples(windows["single_stance"][:, 0]) == {6, 7, 15, 18, 19}
    assert samples(windows["single_stance"][:, 1]) == {0, 1}
    assert samples(windows["flight"][:, 0]) == {0, 1, 10, 11}
    assert samples(windows["flight"][:, 1]) == {*range(6, 15), 18, 19}  # 15 is a NaN reading


def test_total_windows(windows: dict[str, np.ndarray]) -> None:
    """Total headline: some foot in headline, no foot in a touchdown or liftoff window."""
    total = total_windows(windows)
    assert samples(total["headline"]) == {0, 1, 6, 7, 15, 18, 19}
    assert samples(total["touchdown"]) == {2, 3, 4, 12, 13, 14}
    assert samples(total["liftoff"]) == {4, 5, 8, 9, 16, 17}
    assert samples(total["stance"]) == {*range(0, 10), *range(12, 20)}
    assert samples(total["flight"]) == {10, 11}
    assert samples(total["single_stance"]) == {0, 1, 6, 7, 15, 18, 19}


def test_windows_use_stamps_not_sample_counts() -> None:
    """A touchdown window is a time span: at 2 ms spacing a 3 ms window holds two samples."""
    from cfest.config import WindowConfig

    measured = np.zeros((8, 1, 3))
    measured[2:, 0, 2] = 50.0
    stamp = np.arange(8, dtype=np.int64) * 2 * MS
    out = score_windows(measured, None, stamp, WindowConfig(0.003, 0.002, 0.1), 100.0)
    assert samples(out["touchdown"][:, 0]) == {2, 3}


def test_contact_truth_replaces_the_threshold() -> None:
    """Given contact flags set stance; samples without a sensor reading stay out."""
    from cfest.config import WindowConfig

    measured = np.zeros((6, 1, 3))
    measured[4, 0] = np.nan
    truth = np.array([[0], [1], [1], [1], [1], [0]], bool)
    out = score_windows(measured, truth, np.arange(6) * MS, WindowConfig(0.0015, 0.0, 0.1), 100.0)
    assert samples(out["stance"][:, 0]) == {1, 2, 3}
    assert samples(out["touchdown"][:, 0]) == {1, 2}
    assert set(out) == set(WINDOWS)


# --- metrics ---------------------------------------------------------------------------------


def test_force_metrics_by_hand() -> None:
    """Every metric on four samples, computed by hand; % of weight = value / weight * 100."""
    truth = np.array([[1, 0, 10], [2, 0, 10], [3, 0, 10], [4, 0, 10]], float)
    est = np.array([[2, 0, 9], [2, 0, 11], [3, 0, 9], [6, 0, 11]], float)
    m = force_metrics(est, truth, weight=50.0)
    assert m.n == 4
    x = m.x
    assert x.rmse == pytest.approx(math.sqrt(5 / 4))
    assert (x.mae, x.bias, x.max_abs) == pytest.approx((0.75, 0.75, 2.0))
    assert x.correlation == pytest.approx(6.5 / math.sqrt(10.75 * 5))
    assert x.r2 == pytest.approx(0.0)
    assert x.rmse_pct == pytest.approx(math.sqrt(5 / 4) * 2)
    assert (x.mae_pct, x.bias_pct, x.max_abs_pct) == pytest.approx((1.5, 1.5, 4.0))
    assert (m.y.rmse, m.y.max_abs) == (0.0, 0.0)
    assert math.isnan(m.y.correlation) and math.isnan(m.y.r2)  # the truth does not vary
    assert (m.z.rmse, m.z.mae, m.z.bias, m.z.max_abs) == pytest.approx((1.0, 1.0, 0.0, 1.0))
    assert math.isnan(m.z.correlation) and math.isnan(m.z.r2)
    norm = m.norm  # error vectors (1,0,-1), (0,0,1), (0,0,-1), (2,0,1)
    assert norm.rmse == pytest.approx(1.5)
    assert norm.mae == pytest.approx((math.sqrt(2) + 2 + math.sqrt(5)) / 4)
    assert norm.bias == pytest.approx(0.75)
    assert norm.max_abs == pytest.approx(math.sqrt(5))
    assert norm.r2 == pytest.approx(1 - 9 / 5)
    assert norm.correlation == pytest.approx(6.5 / math.sqrt(14.75 * 5))


def test_force_metrics_signed_bias_and_perfect_fit() -> None:
    """Bias keeps its sign per axis; a perfect estimate has zero error, correlation and R² 1."""
    truth = np.array([[0, 1, 2], [3, 4, 5], [6, 8, 7]], float)
    m = force_metrics(truth - np.array([1.0, 0, 0]), truth, weight=10.0)
    assert m.x.bias == pytest.approx(-1.0) and m.x.bias_pct == pytest.approx(-10.0)
    assert m.x.correlation == pytest.approx(1.0) and m.x.r2 == pytest.approx(1 - 3 / 18)
    assert (m.y.rmse, m.y.r2, m.y.correlation) == pytest.approx((0.0, 1.0, 1.0))


def test_force_metrics_empty_and_invalid() -> None:
    """No samples: n = 0 and NaN; NaN input and wrong shapes are refused."""
    m = force_metrics(np.zeros((0, 3)), np.zeros((0, 3)), 10.0)
    assert m.n == 0 and all(math.isnan(v) for v in m.norm.as_dict().values())
    with pytest.raises(DataError, match="finite"):
        force_metrics(np.full((2, 3), np.nan), np.zeros((2, 3)), 10.0)
    with pytest.raises(DataError, match=r"\(N, 3\)"):
        force_metrics(np.zeros((2, 2)), np.zeros((2, 2)), 10.0)


# --- sensor frames ---------------------------------------------------------------------------


def test_world_sensor_passes_through(tmp_path: Path) -> None:
    """A world-frame sensor's force is returned as it is, NaN kept."""
    robot = tiny_robot(tmp_path)
    result = make_result(robot, sensor_pattern())
    out = measured_force_world(result.signals, robot)
    np.testing.assert_array_equal(out, sensor_pattern())


def test_urdf_frame_sensor_rotates_with_the_joint(tmp_path: Path) -> None:
    """A leg-frame sensor reading (1, 0, 0), hip at theta, gives R_y(theta) x in the world."""
    robot = tiny_robot(tmp_path, right_frame="right_leg")
    measured = np.zeros((3, 2, 3))
    measured[:, 1, 0] = 1.0
    result = make_result(robot, measured)
    theta = np.array([0.0, 0.5, -1.0])
    signals = SignalSet(
        stamp_ns=result.signals.stamp_ns,
        joint_names=robot.joint_names,
        contact_names=result.signals.contact_names,
        joint_position=np.column_stack([np.zeros(3), theta]),
        force_sensor=result.signals.force_sensor,
    )
    out = measured_force_world(signals, robot, result.state)
    np.testing.assert_allclose(
        out[:, 1], np.column_stack([np.cos(theta), np.zeros(3), -np.sin(theta)]), atol=1e-12
    )
    np.testing.assert_array_equal(out[:, 0], 0.0)
    with pytest.raises(DataError, match=r"right_leg.*base state"):
        measured_force_world(signals, robot)


def test_free_flyer_sensor_uses_the_base_orientation(tmp_path: Path) -> None:
    """A body-frame sensor on a free-flyer yawed by 90 degrees turns x into y."""
    robot = tiny_robot(tmp_path, planar=False, right_frame="body")
    measured = np.zeros((2, 2, 3))
    measured[:, 1, 0] = 1.0
    result = make_result(robot, measured)
    q = result.state.q.copy()
    q[:, 3:7] = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]  # xyzw
    state = RobotState(
        stamp_ns=result.state.stamp_ns,
        q=q,
        v=result.state.v,
        a=result.state.a,
        contact=result.state.contact,
        base_linear_acceleration_world=np.zeros((2, 3)),
        base_linear_velocity_world=np.zeros((2, 3)),
    )
    out = measured_force_world(result.signals, robot, state)
    np.testing.assert_allclose(out[:, 1], [[0.0, 1.0, 0.0]] * 2, atol=1e-12)


def test_no_sensor_is_a_data_error(tmp_path: Path) -> None:
    """Scoring a log without force-sensor channels says what is missing."""
    robot = tiny_robot(tmp_path)
    signals = SignalSet(
        stamp_ns=np.arange(3) * MS,
        joint_names=robot.joint_names,
        contact_names=("left_foot", "right_foot"),
        joint_position=np.zeros((3, 2)),
    )
    with pytest.raises(DataError, match="no force-sensor channels"):
        measured_force_world(signals, robot)


# --- log scores ------------------------------------------------------------------------------


def test_score_estimate_counts_the_windows(tmp_path: Path) -> None:
    """A 1 N x error on the left foot: total and left RMSE 1 N over the counted samples, right 0."""
    robot = tiny_robot(tmp_path)  # weight 12 kg * 9.81: threshold 11.772 N, 50 N is stance
    score = score_estimate(make_result(robot, sensor_pattern(), offset=(1.0, 0.0, 0.0)))
    head = score.accuracy["headline"]
    assert head["total"].n == 6  # {0, 1, 6, 7, 18, 19}: sample 15 lacks the right sensor
    assert head["total"].x.rmse == pytest.approx(1.0) and head["total"].z.rmse == 0.0
    assert head["total"].norm.rmse_pct == pytest.approx(100.0 / robot.weight)
    assert head["left_foot"].n == 8 and head["left_foot"].x.bias == pytest.approx(1.0)
    assert head["right_foot"].n == 4 and head["right_foot"].norm.max_abs == 0.0
    assert score.accuracy["touchdown"]["total"].n == 6
    assert score.accuracy["flight"]["total"].n == 2
    assert score.accuracy["flight"]["left_foot"].x.rmse == pytest.approx(1.0)
    assert score.tracking == {}
    assert (score.samples, score.method, score.duration_s) == (20, "paper", pytest.approx(0.019))


def test_tracking_scores_desired_against_actual(tmp_path: Path) -> None:
    """Desired = actual + 2 N z per foot: tracking total z bias 4 N, per foot 2 N."""
    robot = tiny_robot(tmp_path)
    score = score_estimate(make_result(robot, sensor_pattern(), desired_offset=2.0))
    head = score.tracking["headline"]
    assert head["total"].n == 6 and head["total"].z.bias == pytest.approx(4.0)
    assert head["left_foot"].z.rmse == pytest.approx(2.0)
    assert score.accuracy["headline"]["total"].norm.rmse == 0.0


def test_time_range_and_contact_subset(tmp_path: Path) -> None:
    """Windows come from the whole log; only covered samples and reported contacts are scored."""
    robot = tiny_robot(tmp_path)
    result = make_result(robot, sensor_pattern(), rows=slice(5, 20), contacts=("left_foot",))
    score = score_estimate(result)
    assert set(score.accuracy["headline"]) == {"total", "left_foot"}
    assert score.accuracy["headline"]["total"].n == 4  # {6, 7, 18, 19}
    # samples 5.. keep their sensor-stance windows: 5, 6, 7 and 15..19 are left headline
    assert score.accuracy["headline"]["left_foot"].n == 8
    assert score.accuracy["touchdown"]["left_foot"].n == 3  # 12, 13, 14


def test_flat_keys(tmp_path: Path) -> None:
    """`LogScore.flat` names every value window.target.axis.metric, tracking prefixed."""
    robot = tiny_robot(tmp_path)
    flat = score_estimate(make_result(robot, sensor_pattern(), desired_offset=1.0)).flat()
    assert flat["headline.total.n"] == 6.0
    assert flat["headline.left_foot.norm.rmse_pct"] == 0.0
    assert flat["tracking.headline.total.z.bias"] == pytest.approx(2.0)
    assert len(flat) == 2 * len(WINDOWS) * 3 * (1 + 4 * 10)


# --- gate ------------------------------------------------------------------------------------


def batch_of(tmp_path: Path, errors: tuple[float, ...], failed: bool = False) -> BatchScore:
    """A batch of logs whose left-foot estimate is off by each error [N] in x."""
    robot = tiny_robot(tmp_path)
    entries = [
        LogEntry(
            Path(f"log{i}.mcap"),
            "paper",
            score=score_estimate(
                make_result(robot, sensor_pattern(), offset=(e, 0.0, 0.0), path=f"log{i}.mcap")
            ),
        )
        for i, e in enumerate(errors)
    ]
    if failed:
        entries.append(
            LogEntry(Path("broken.mcap"), "paper", error="log 'broken.mcap' is truncated")
        )
    return BatchScore("tiny", robot.weight, ("paper",), tuple(entries))


def test_gate_passes_and_fails_on_the_worst_log(tmp_path: Path) -> None:
    """A rule is violated when the worst log exceeds it; the message names that log."""
    batch = batch_of(tmp_path, (0.5, 1.0))
    pct = 100.0 / batch.weight  # 1 N in % of body weight
    assert gate(batch, [f"rmse_pct={1.01 * pct}", "headline.total.rmse=1.01"]) == []
    violated = gate(batch, [f"rmse_pct={0.9 * pct}", "headline.left_foot.x.max_abs=0.7", "rmse=2"])
    assert len(violated) == 2
    assert "log1.mcap" in violated[0] and "headline.left_foot.x.max_abs" in violated[1]


def test_gate_mean_bias_magnitude_and_empty_windows(tmp_path: Path) -> None:
    """mean. checks the mean over logs; bias by magnitude; a window without samples violates."""
    batch = batch_of(tmp_path, (-0.5, -1.5))
    assert gate(batch, ["mean.headline.total.rmse=1.01"]) == []
    assert len(gate(batch, ["headline.total.x.bias=1.4"])) == 1
    assert gate(batch, ["headline.total.x.bias=1.6"]) == []
    assert "no value" in gate(batch, ["tracking.headline.total.rmse=100"])[0]


def test_gate_fails_when_a_log_failed(tmp_path: Path) -> None:
    """A batch with a failed log does not pass a gate it could not check."""
    violated = gate(batch_of(tmp_path, (0.0,), failed=True), ["rmse=100"])
    assert len(violated) == 1 and "failed" in violated[0] and "broken.mcap" in violated[0]


@pytest.mark.parametrize(
    ("rule", "reason"),
    [
        ("rmse", "no '='"),
        ("rmse=abc", "VALUE 'abc' is not a finite number"),
        ("rmse=nan", "VALUE 'nan' is not a finite number"),
        ("correlation=1", "metric 'correlation' is unknown"),
        ("headline.total.w.rmse=1", "axis 'w' is unknown"),
        ("takeoff.total.rmse=1", "window 'takeoff' is unknown; did you mean 'liftoff'?"),
        ("headline.left_fot.rmse=1", "target 'left_fot' is unknown; did you mean 'left_foot'?"),
        ("a.b.c.d.e.rmse=1", "METRIC 'a.b.c.d.e.rmse' has 6 dotted parts besides"),
    ],
)
def test_gate_rule_syntax(tmp_path: Path, rule: str, reason: str) -> None:
    """A malformed rule is a UsageError saying what is wrong, then listing the valid names."""
    batch = batch_of(tmp_path, (0.0,))
    with pytest.raises(UsageError) as raised:
        gate(batch, [rule])
    message = str(raised.value)
    assert message.startswith(f"bad --fail-above rule '{rule}': {reason}")
    assert re.search(r"; expected METRIC=VALUE.*rmse, rmse_pct, mae.*windows: headline", message)


def test_gate_validates_without_a_batch() -> None:
    """Called before the work (no batch) it checks syntax only, accepting any contact name."""
    assert gate(None, ["headline.any_foot.rmse=1", "max_abs_pct=2"]) == []
    assert gate([], []) == []  # type: ignore[arg-type]
    with pytest.raises(UsageError):
        gate(None, ["rmse>1"])
