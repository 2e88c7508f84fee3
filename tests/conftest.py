"""Shared test builders: synthetic streams, a planar-biped-like config, RawLogs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cfest.config import (
    BaseConfig,
    ContactConfig,
    ForceSensorConfig,
    ImuConfig,
    RobotConfig,
    TopicsConfig,
    WindowConfig,
)
from cfest.logs import RawLog, TopicInfo
from cfest.signals import (
    ACCEL_STAMPED,
    BOOL,
    FLOAT64_MULTI_ARRAY,
    IMU,
    JOINT_STATE,
    JOINT_TRAJECTORY,
    POSE_STAMPED,
    TWIST_STAMPED,
    WRENCH_STAMPED,
    Stream,
)

T0_NS = 1_700_000_000_123_456_789
MODEL_JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")
# The log names its joints in another order, one of them by another name (joint_map).
LOG_JOINTS = ("right_hip", "right_knee", "l_hip", "left_knee")
JOINT_MAP = {"l_hip": "left_hip"}


def fresh_python(code: str, **env: str | None) -> str:
    """Run ``code`` in a new interpreter and return what it printed; ``env`` sets (a
    string) or removes (None) environment variables."""
    environ = {k: v for k, v in {**os.environ, **env}.items() if v is not None}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=environ)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def make_stream(
    topic: str,
    msgtype: str,
    fields: dict[str, np.ndarray],
    log_time_ns: np.ndarray,
    *,
    header_ns: np.ndarray | None = None,
    names: tuple[str, ...] = (),
    frame_id: str = "",
) -> Stream:
    """A Stream; stamped types get header stamps (log time - 0.2 ms unless given)."""
    log_time_ns = np.asarray(log_time_ns, dtype=np.int64)
    headerless = msgtype in (BOOL, FLOAT64_MULTI_ARRAY)
    if header_ns is None and not headerless:
        header_ns = log_time_ns - 200_000
    return Stream(topic, msgtype, log_time_ns, header_ns, fields, names, frame_id)


def clock(
    n: int, rate_hz: float, *, offset_s: float = 0.0, jitter_s: float = 0.0, seed: int = 0
) -> np.ndarray:
    """(n,) int64 stamps from T0 at `rate_hz`, with optional uniform jitter [ns]."""
    rng = np.random.default_rng(seed)
    t = offset_s + np.arange(n) / rate_hz + rng.uniform(-jitter_s, jitter_s, n)
    return T0_NS + np.round(t * 1e9).astype(np.int64)


def unit_quaternions(n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 4) xyzw, varying smoothly."""
    angle = np.linspace(0.0, 0.5, n) + 0.01 * rng.normal(size=n)
    return np.stack([0 * angle, np.sin(angle / 2), 0 * angle, np.cos(angle / 2)], axis=1)


def robot_streams(duration_s: float = 0.4, seed: int = 0) -> list[Stream]:
    """Every topic of `robot_config`, each on its own clock, plus an unmapped Float64MultiArray."""
    rng = np.random.default_rng(seed)

    def n(rate: float) -> int:
        return int(duration_s * rate) + 1

    js_t = clock(n(500), 500, jitter_s=2e-5, seed=seed)
    imu_t = clock(n(1000) + 2, 1000, offset_s=-0.001)
    cmd_t = clock(n(250) + 1, 250, offset_s=-0.002)
    slow_t = clock(n(100) + 1, 100, offset_s=-0.005)
    gt_t = clock(n(1000) + 2, 1000, offset_s=-0.001)
    nj = len(LOG_JOINTS)

    def noise(t: np.ndarray, k: int) -> np.ndarray:
        return rng.normal(size=(len(t), k))

    def wrench(topic: str) -> Stream:
        fields = {"force": noise(gt_t, 3), "torque": noise(gt_t, 3)}
        return make_stream(topic, WRENCH_STAMPED, fields, gt_t, frame_id="world")

    def switch(topic: str) -> Stream:
        return make_stream(topic, BOOL, {"data": (rng.random(len(slow_t)) > 0.5) * 1.0}, slow_t)

    js_fields = {
        "position": noise(js_t, nj),
        "velocity": noise(js_t, nj),
        "effort": noise(js_t, nj),
    }
    return [
        make_stream(
            "/joint_states", JOINT_STATE, js_fields, js_t, names=LOG_JOINTS, frame_id="base"
        ),
        make_stream(
            "/imu/data",
            IMU,
            {
                "orientation": unit_quaternions(len(imu_t), rng),
                "angular_velocity": noise(imu_t, 3),
                "linear_acceleration": noise(imu_t, 3),
            },
            imu_t,
            frame_id="imu",
        ),
        make_stream(
            "/joint_commands",
            JOINT_TRAJECTORY,
            {
                "position": noise(cmd_t, nj),
                "velocity": noise(cmd_t, nj),
                "acceleration": noise(cmd_t, nj),
            },
            cmd_t,
            header_ns=np.zeros(len(cmd_t), dtype=np.int64),
            names=LOG_JOINTS,
        ),
        switch("/contact/left_foot"),
        switch("/contact/right_foot"),
        wrench("/controller/desired_force/left_foot"),
        wrench("/ground_truth/force/left_foot"),
        make_stream(
            "/ground_truth/actuator_forces",
            JOINT_STATE,
            {"effort": noise(gt_t, nj)},
            gt_t,
            names=LOG_JOINTS,
        ),
        make_stream(
            "/ground_truth/base_pose",
            POSE_STAMPED,
            {"position": noise(gt_t, 3), "orientation": unit_quaternions(len(gt_t), rng)},
            gt_t,
            frame_id="world",
        ),
        make_stream(
            "/ground_truth/base_twist",
            TWIST_STAMPED,
            {"linear": noise(gt_t, 3), "angular": noise(gt_t, 3)},
            gt_t,
        ),
        make_stream(
            "/ground_truth/base_accel",
            ACCEL_STAMPED,
            {"linear": noise(gt_t, 3), "angular": noise(gt_t, 3)},
            gt_t,
        ),
        make_stream(
            "/ground_truth/joint_states",
            JOINT_STATE,
            {"position": noise(gt_t, nj), "velocity": noise(gt_t, nj)},
            gt_t,
            names=LOG_JOINTS,
        ),
        make_stream("/debug/array", FLOAT64_MULTI_ARRAY, {"data": noise(cmd_t, 5)}, cmd_t),
    ]


def robot_config(**topics: object) -> RobotConfig:
    """A two-contact planar-biped-like config mapping every topic of `robot_streams`.

    Keyword arguments override `TopicsConfig` fields.
    """
    defaults: dict[str, object] = {
        "joint_states": "/joint_states",
        "imu": "/imu/data",
        "joint_commands": "/joint_commands",
        "joint_efforts": "/ground_truth/actuator_forces",
        "contact_switches": {
            "left_foot": "/contact/left_foot",
            "right_foot": "/contact/right_foot",
        },
        "desired_forces": {"left_foot": "/controller/desired_force/left_foot"},
        "base_pose": "/ground_truth/base_pose",
        "base_twist": "/ground_truth/base_twist",
        "base_accel": "/ground_truth/base_accel",
        "true_joint_states": "/ground_truth/joint_states",
    }
    defaults.update(topics)
    return RobotConfig(
        name="test_biped",
        path=Path("robots/test_biped/robot.toml"),
        urdf=Path("robots/test_biped/test_biped.urdf"),
        base=BaseConfig(kind="planar", link="body", joints=("base_x", "base_z")),
        contacts=(
            ContactConfig("left_foot", "left_foot", "ball", 0.03),
            ContactConfig("right_foot", "right_foot", "ball", 0.03),
        ),
        imu=ImuConfig(frame="imu"),
        topics=TopicsConfig(**defaults),  # type: ignore[arg-type]
        joint_map=dict(JOINT_MAP),
        force_sensors=(
            ForceSensorConfig("left_foot", "/ground_truth/force/left_foot", "world", -1.0),
        ),
        windows=WindowConfig(max_gap_s=0.05),
    )


def raw_log(streams: list[Stream], path: str = "memory.mcap") -> RawLog:
    """A RawLog holding the streams, as a reader would return it."""
    topics = {s.topic: TopicInfo(s.topic, s.msgtype, len(s)) for s in streams}
    return RawLog(Path(path), "mcap", topics, {s.topic: s for s in streams})


@pytest.fixture
def streams() -> list[Stream]:
    """Synthetic streams for every mapped topic of `robot_config`."""
    return robot_streams()


@pytest.fixture
def config() -> RobotConfig:
    """The config matching `robot_streams`."""
    return robot_config()


BIPED = Path(__file__).parents[1] / "robots" / "planar_biped"


@pytest.fixture(scope="session")
def biped_jog_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3 s realistic-noise jog of the bundled biped at 0.5 m/s, as MCAP (position controller)."""
    from cfest.logs import write_log
    from cfest.sim.simulate import simulate

    path = tmp_path_factory.mktemp("biped") / "jog.mcap"
    write_log(
        path, simulate(speed=0.5, duration=3.0, seed=1, noise="realistic", controller="position")
    )
    return path
