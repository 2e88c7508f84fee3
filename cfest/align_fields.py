"""The `SignalSet` fields each mapped stream becomes, on the timeline (`cfest.align`).

Joint arrays come out in the model's joint order (`joint_order`), contact
arrays in the config's contact order; each builder resamples only the fields
it returns, straight into its output array.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from cfest.align_clean import CleanStream
from cfest.align_resample import Resampler, gather
from cfest.config import RobotConfig
from cfest.errors import ConfigError, DataError, ModelMismatch
from cfest.signals import FLOAT64_MULTI_ARRAY, JOINT_TRAJECTORY


def joint_order(
    topic: str, log_names: Sequence[str], joint_names: tuple[str, ...], config: RobotConfig
) -> np.ndarray:
    """Column of each model joint in the log's joint order (names mapped by joint_map;
    the log joints in ``config.ignore_joints`` may be extra).

    Raises:
        ModelMismatch: The log names no joints, one twice, or not the model's.
    """
    if not log_names:
        raise ModelMismatch(
            f"topic '{topic}' names no joints; cfest matches its columns to the model's joints "
            f"by the names its messages carry; model joints: {list(joint_names)}"
        )
    mapped = [config.urdf_joint_name(n) for n in log_names]
    twice = next((m for i, m in enumerate(mapped) if m in mapped[:i]), None)
    if twice is not None:
        raise ModelMismatch(
            f"topic '{topic}' names joint '{twice}' (URDF name via joint_map) twice; "
            f"log joints: {list(log_names)}"
        )
    missing = [j for j in joint_names if j not in mapped]
    extra = config.extra_joints(log_names, joint_names)
    if missing or extra:
        renames = _renames(missing, [n for n in log_names if config.urdf_joint_name(n) in extra])
        if renames:
            shown = ", ".join(f'"{a}" = "{b}"' for a, b in renames[:3])
            more = f" (and {len(renames) - 3} more)" if len(renames) > 3 else ""
            hint = f"; the names look renamed: add to [joint_map] in robot.toml {shown}{more}"
        elif extra:
            hint = "; to leave out log joints the URDF lacks, list them in ignore_joints"
        else:
            hint = ""
        raise ModelMismatch(
            f"topic '{topic}' and the model disagree on joints: model joints missing from the "
            f"log: {missing or 'none'}; log joints not in the model: {extra or 'none'}; "
            f"log joints (URDF names via joint_map): {mapped}; model joints: {list(joint_names)}"
            f"{hint}"
        )
    return np.array([mapped.index(j) for j in joint_names], dtype=np.int64)


def _renames(missing: Sequence[str], extra: Sequence[str]) -> list[tuple[str, str]]:
    """(log name, model joint) pairs where a log joint the model lacks is plainly a missing
    model joint renamed: a namespace, prefix or suffix added or cut (``a1/FL_hip_joint``,
    ``FL_hip``), or another case. Each name is paired at most once, and only one way."""

    def key(name: str) -> str:
        return "".join(ch for ch in name.lower() if ch.isalnum())

    def alike(a: str, b: str) -> bool:  # one is the other with a prefix or a suffix
        short, long = sorted((a, b), key=len)
        return len(short) >= 2 and (long.startswith(short) or long.endswith(short))

    pairs = []
    for joint in missing:
        found = [n for n in extra if alike(key(n), key(joint))]
        if len(found) == 1:
            pairs.append((found[0], joint))
    logs = [a for a, _ in pairs]
    return [(a, b) for a, b in pairs if logs.count(a) == 1]


def at_timeline(clean: CleanStream, keep: np.ndarray, name: str, order: np.ndarray) -> np.ndarray:
    """The timeline stream's field at the kept samples, columns in model order."""
    values = np.asarray(clean.stream.fields[name], dtype=np.float64)
    return gather(values.reshape(len(values), -1), clean.message_rows(keep), order)


def _joint_fields(
    clean: CleanStream,
    rs: Resampler,
    joints: tuple[str, ...],
    config: RobotConfig,
    names: Sequence[str],
) -> dict[str, np.ndarray]:
    order = joint_order(clean.stream.topic, clean.stream.names, joints, config)
    return {k: rs.linear(clean, k, cols=order) for k in names if k in clean.stream.fields}


def efforts(
    config: RobotConfig,
    cleaned: dict[str, CleanStream],
    rs: Resampler,
    joints: tuple[str, ...],
    timeline: tuple[CleanStream, np.ndarray, np.ndarray],
) -> np.ndarray | None:
    """(T, J) joint efforts: of the joint-state stream, or of ``topics.joint_efforts``."""
    topic = config.topics.joint_efforts
    clean, keep, order = timeline
    if topic is None or topic == clean.stream.topic:
        return (
            at_timeline(clean, keep, "effort", order) if "effort" in clean.stream.fields else None
        )
    clean = cleaned[topic]
    if "effort" not in clean.stream.fields:
        raise DataError(f"topic '{topic}' (topics.joint_efforts) carries no efforts")
    return _joint_fields(clean, rs, joints, config, ("effort",))["effort"]


def imu(config: RobotConfig, cleaned: dict[str, CleanStream], rs: Resampler) -> dict[str, Any]:
    """The IMU's orientation (if logged), gyro and accelerometer."""
    if config.topics.imu is None:
        return {}
    clean = cleaned[config.topics.imu]
    has_orientation = "orientation" in clean.stream.fields
    return {
        "imu_orientation": rs.linear(clean, "orientation", True) if has_orientation else None,
        "imu_angular_velocity": rs.linear(clean, "angular_velocity"),
        "imu_linear_acceleration": rs.linear(clean, "linear_acceleration"),
    }


def commands(
    config: RobotConfig, cleaned: dict[str, CleanStream], rs: Resampler, joints: tuple[str, ...]
) -> dict[str, Any]:
    """Commanded joint positions, and velocities and accelerations when logged.

    Raises:
        ConfigError: A Float64MultiArray command has no ``topics.command_joints``.
        ModelMismatch: Its width differs from ``topics.command_joints``.
        DataError: A JointState or JointTrajectory command carries no positions.
    """
    topic = config.topics.joint_commands
    if topic is None:
        return {}
    clean = cleaned[topic]
    stream = clean.stream
    if stream.msgtype == FLOAT64_MULTI_ARRAY:
        names = config.topics.command_joints
        if not names:
            raise ConfigError(
                f"{config.path}: topic '{topic}' is {FLOAT64_MULTI_ARRAY}, which names no joints; "
                "set topics.command_joints to its joint order"
            )
        width = stream.fields["data"].shape[1] if "data" in stream.fields else 0
        if width != len(names):
            raise ModelMismatch(
                f"topic '{topic}' has {width} values per message but topics.command_joints "
                f"names {len(names)} joints: {list(names)}"
            )
        order = joint_order(topic, names, joints, config)
        return {"command_position": rs.linear(clean, "data", cols=order)}
    wanted = ("position", "velocity", "acceleration")
    values = _joint_fields(clean, rs, joints, config, wanted)
    if "position" not in values:
        raise DataError(f"topic '{topic}' (topics.joint_commands) carries no positions")
    accel = values.get("acceleration") if stream.msgtype == JOINT_TRAJECTORY else None
    return {
        "command_position": values["position"],
        "command_velocity": values.get("velocity"),
        "command_acceleration": accel,
    }


def contacts(
    config: RobotConfig, cleaned: dict[str, CleanStream], rs: Resampler, n: int
) -> dict[str, Any]:
    """Contact switches, force sensors (NaN where a contact has none) and desired forces.

    Raises:
        ConfigError: Switches are mapped for some contacts only.
    """
    names = config.contact_names
    out: dict[str, Any] = {}
    switches = config.topics.contact_switches
    if switches:
        unmapped = [c for c in names if c not in switches]
        if unmapped:
            raise ConfigError(
                f"{config.path}: topics.contact_switches maps {sorted(switches)} but not "
                f"{unmapped}; map a switch for every contact or for none"
            )
        out["contact_switch"] = np.stack(
            [rs.hold(cleaned[switches[c]], "data") > 0.5 for c in names], axis=1
        )
    if config.force_sensors:
        force = np.empty((n, len(names), 6))
        sensed = {sensor.contact for sensor in config.force_sensors}
        for c, name in enumerate(names):
            if name not in sensed:
                force[:, c] = np.nan
        for sensor in config.force_sensors:
            clean = cleaned[sensor.topic]
            c = names.index(sensor.contact)
            rs.linear(clean, "force", out=force[:, c, :3], sign=sensor.sign)
            rs.linear(clean, "torque", out=force[:, c, 3:], sign=sensor.sign)
        out["force_sensor"] = force
    if config.topics.desired_forces:
        desired = np.empty((n, len(names), 3))
        for c, name in enumerate(names):
            if name not in config.topics.desired_forces:
                desired[:, c] = np.nan
        for contact, topic in config.topics.desired_forces.items():
            rs.linear(cleaned[topic], "force", out=desired[:, names.index(contact)])
        out["desired_force"] = desired
    return out


def truth(
    config: RobotConfig, cleaned: dict[str, CleanStream], rs: Resampler, joints: tuple[str, ...]
) -> dict[str, np.ndarray]:
    """Ground truth a simulator logs (`cfest.signals.SignalSet.truth`)."""
    t = config.topics
    found: dict[str, np.ndarray] = {}
    if t.base_pose:
        found["base_position"] = rs.linear(cleaned[t.base_pose], "position")
        found["base_orientation"] = rs.linear(cleaned[t.base_pose], "orientation", True)
    if t.base_twist:
        found["base_linear_velocity"] = rs.linear(cleaned[t.base_twist], "linear")
        found["base_angular_velocity"] = rs.linear(cleaned[t.base_twist], "angular")
    if t.base_accel:
        found["base_linear_acceleration"] = rs.linear(cleaned[t.base_accel], "linear")
    if t.true_joint_states:
        clean = cleaned[t.true_joint_states]
        values = _joint_fields(clean, rs, joints, config, tuple(clean.stream.fields))
        found.update({f"joint_{k}": v for k, v in values.items()})
    return found
