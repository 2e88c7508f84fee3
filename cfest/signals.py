"""The records that carry a log's data: decoded streams and the aligned signal set.

A reader turns each topic of a log into a `Stream`: int64 nanosecond stamps and
float arrays, one row per message, with no per-message Python objects kept.
`cfest.align` resamples the streams a config maps onto one timeline and returns
a `SignalSet`, which is what the filters and estimators consume.

Field names of a `Stream`, by message type (N messages, J joints):

==============================  ==============================================
``sensor_msgs/msg/JointState``   ``position``, ``velocity``, ``effort`` (N, J),
                                 each present only when the messages carry it;
                                 `Stream.names` holds the joint names
``sensor_msgs/msg/Imu``          ``orientation`` (N, 4) as x, y, z, w (absent
                                 when covariance[0] is -1, REP 145),
                                 ``angular_velocity`` (N, 3),
                                 ``linear_acceleration`` (N, 3)
``trajectory_msgs/msg/           ``position``, ``velocity``, ``acceleration``
JointTrajectory``                (N, J) of the first point; names = joint_names
``std_msgs/msg/Float64MultiArray``  ``data`` (N, K)
``geometry_msgs/msg/WrenchStamped`` ``force`` (N, 3), ``torque`` (N, 3)
``std_msgs/msg/Bool``            ``data`` (N,) as 0.0 / 1.0
``geometry_msgs/msg/PoseStamped``   ``position`` (N, 3), ``orientation`` (N, 4) xyzw
``geometry_msgs/msg/TwistStamped``  ``linear`` (N, 3), ``angular`` (N, 3)
``geometry_msgs/msg/AccelStamped``  ``linear`` (N, 3), ``angular`` (N, 3)
==============================  ==============================================
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cfest.errors import DataError

JOINT_STATE = "sensor_msgs/msg/JointState"
IMU = "sensor_msgs/msg/Imu"
JOINT_TRAJECTORY = "trajectory_msgs/msg/JointTrajectory"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
BOOL = "std_msgs/msg/Bool"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
ACCEL_STAMPED = "geometry_msgs/msg/AccelStamped"

SUPPORTED_TYPES = (
    JOINT_STATE,
    IMU,
    JOINT_TRAJECTORY,
    FLOAT64_MULTI_ARRAY,
    WRENCH_STAMPED,
    BOOL,
    POSE_STAMPED,
    TWIST_STAMPED,
    ACCEL_STAMPED,
)

# Types without a std_msgs/Header: their only clock is the log time.
HEADERLESS_TYPES = (FLOAT64_MULTI_ARRAY, BOOL)


@dataclass(frozen=True, slots=True)
class Stream:
    """One topic's messages, decoded into arrays.

    Attributes:
        topic: The topic name (``/joint_states``).
        msgtype: The ROS 2 style type name (``sensor_msgs/msg/JointState``).
        log_time_ns: (N,) int64 time the recorder received each message [ns].
        header_stamp_ns: (N,) int64 header stamp [ns], or None for headerless types.
        fields: Field name to (N, ...) float64 array; see the module docstring.
        names: Joint names (JointState, JointTrajectory), else ().
        frame_id: The header's frame_id of the first message, else "".
        parts: The topic's messages that name other joints (another publisher
            on the topic: an arm's driver beside the legs', one driver per
            leg), one stream per joint set; this stream holds the set with the
            most messages. `cfest.align_merge.merge_joint_sets` makes them one.
    """

    topic: str
    msgtype: str
    log_time_ns: np.ndarray
    header_stamp_ns: np.ndarray | None
    fields: dict[str, np.ndarray]
    names: tuple[str, ...] = ()
    frame_id: str = ""
    parts: tuple[Stream, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.log_time_ns)
        if self.header_stamp_ns is not None and len(self.header_stamp_ns) != n:
            raise DataError(
                f"topic '{self.topic}': {len(self.header_stamp_ns)} header stamps for {n} messages"
            )
        for name, values in self.fields.items():
            if len(values) != n:
                raise DataError(
                    f"topic '{self.topic}': field '{name}' has {len(values)} rows for {n} messages"
                )

    def __len__(self) -> int:
        return len(self.log_time_ns)

    def every_name(self) -> tuple[str, ...]:
        """The joints the topic's messages name: this stream's, then those its parts add."""
        return tuple(dict.fromkeys(name for s in (self, *self.parts) for name in s.names))

    def stamps(self, source: str) -> np.ndarray:
        """The stamps by the config's time source (``header`` or ``log``) [ns]."""
        if source == "header" and self.header_stamp_ns is not None:
            return self.header_stamp_ns
        return self.log_time_ns


@dataclass(frozen=True, slots=True)
class StreamReport:
    """What alignment found and did on one stream.

    Attributes:
        topic: The topic.
        count: Messages read.
        rate_hz: Median message rate [Hz].
        jitter_s: Standard deviation of the stamp intervals [s].
        largest_gap_s: Largest stamp interval [s].
        duplicates: Messages dropped because their stamp repeated an earlier one.
        out_of_order: Messages whose stamp went backwards (sorted back into order).
        dejittered: The stamps were put on a regular clock (`cfest.align.dejitter`).
    """

    topic: str
    count: int
    rate_hz: float
    jitter_s: float
    largest_gap_s: float
    duplicates: int = 0
    out_of_order: int = 0
    dejittered: bool = False


@dataclass(frozen=True, slots=True)
class SignalSet:
    """The signals of one log, resampled onto one timeline.

    Joint arrays are in the robot model's actuated-joint order (`joint_names`,
    URDF names); contact arrays in the config's contact order. Optional signals
    are None when the log does not carry them.

    Attributes:
        stamp_ns: (T,) int64 timeline [ns], strictly increasing.
        joint_names: Actuated joints, URDF names, model order.
        contact_names: Contacts, config order.
        joint_position: (T, J) measured joint positions [rad or m].
        joint_velocity: (T, J) joint velocities as logged, if any.
        joint_effort: (T, J) joint efforts as logged, if any [N m or N].
        imu_orientation: (T, 4) IMU orientation x, y, z, w, if logged.
        imu_angular_velocity: (T, 3) gyro, IMU frame [rad/s].
        imu_linear_acceleration: (T, 3) specific force, IMU frame [m/s^2].
        command_position: (T, J) commanded joint positions.
        command_velocity: (T, J) commanded joint velocities, if logged.
        command_acceleration: (T, J) commanded joint accelerations, if logged.
        contact_switch: (T, C) bool contact switches, if logged.
        force_sensor: (T, C, 6) force then torque on the robot, in each sensor's
            configured frame (NaN for a contact without a sensor), if any.
        desired_force: (T, C, 3) a controller's desired contact force, world, if any.
        truth: Ground truth a simulator logs, by name: ``base_position`` (T, 3),
            ``base_orientation`` (T, 4) xyzw, ``base_linear_velocity`` (T, 3) and
            ``base_angular_velocity`` (T, 3) world frame, ``base_linear_acceleration``
            (T, 3) world, ``joint_position``/``joint_velocity``/``joint_effort`` (T, J).
        reports: What alignment found on each stream.
        segments: (S, 2) start/stop sample indices of the contiguous segments.
    """

    stamp_ns: np.ndarray
    joint_names: tuple[str, ...]
    contact_names: tuple[str, ...]
    joint_position: np.ndarray
    joint_velocity: np.ndarray | None = None
    joint_effort: np.ndarray | None = None
    imu_orientation: np.ndarray | None = None
    imu_angular_velocity: np.ndarray | None = None
    imu_linear_acceleration: np.ndarray | None = None
    command_position: np.ndarray | None = None
    command_velocity: np.ndarray | None = None
    command_acceleration: np.ndarray | None = None
    contact_switch: np.ndarray | None = None
    force_sensor: np.ndarray | None = None
    desired_force: np.ndarray | None = None
    truth: dict[str, np.ndarray] = field(default_factory=dict)
    reports: tuple[StreamReport, ...] = ()
    segments: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = len(self.stamp_ns)
        if t < 2:
            raise DataError(f"the log has {t} joint-state samples; at least 2 are needed")
        if np.any(np.diff(self.stamp_ns) <= 0):
            raise DataError("the aligned timeline must be strictly increasing")
        if self.joint_position.shape != (t, len(self.joint_names)):
            raise DataError(
                f"joint_position has shape {self.joint_position.shape}, "
                f"expected ({t}, {len(self.joint_names)})"
            )

    def __len__(self) -> int:
        return len(self.stamp_ns)

    @property
    def time_s(self) -> np.ndarray:
        """(T,) seconds since the first sample."""
        return (self.stamp_ns - self.stamp_ns[0]) * 1e-9

    @property
    def dt(self) -> float:
        """Median sample period [s]."""
        return float(np.median(np.diff(self.stamp_ns))) * 1e-9
