"""The per-robot config, ``robots/<name>/robot.toml``, parsed once into typed records.

The file names the URDF, the floating base, the contacts, the IMU, the topics a
log carries and, optionally, force sensors used as ground truth. Everything past
this module sees `RobotConfig`, never a dict from the file. Unknown keys, wrong
types and missing required keys raise `ConfigError` naming the key (with its
table) and the closest valid key.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal
from xml.etree import ElementTree

from cfest.errors import ConfigError, closest
from cfest.packages import is_package_url, package_file

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

BaseKind = Literal["free_flyer", "planar"]
FootGeometry = Literal["point", "ball"]
TimeSource = Literal["header", "log"]

_REQUIRED = object()
DAY_S = 86400.0  # the longest time window a config may set [s]


@dataclass(frozen=True, slots=True)
class BaseConfig:
    """The unactuated base: a 6-DoF free-flyer, or URDF joints forming a planar base.

    Attributes:
        kind: ``free_flyer`` adds a free-flyer root joint; ``planar`` takes the
            base coordinates from the URDF joints in `joints`.
        link: The base link (the IMU and the base pose refer to it).
        joints: For ``planar``: the URDF joints (prismatic or revolute) that move
            the base, in the order of the base coordinates ``p``.
    """

    kind: BaseKind
    link: str
    joints: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class ContactConfig:
    """One contact: a URDF frame and the foot's geometry.

    Attributes:
        name: The contact's name in outputs (``left_foot``).
        frame: The URDF frame at the foot (a ball foot's centre).
        geometry: ``point`` or ``ball``; a ball rolls, its contact point is
            `radius` below its centre along world -z.
        radius: Ball radius [m]; 0 for a point foot.
    """

    name: str
    frame: str
    geometry: FootGeometry = "point"
    radius: float = 0.0


@dataclass(frozen=True, slots=True)
class ImuConfig:
    """Where the IMU sits: a URDF frame, or a pose relative to the base link.

    Attributes:
        frame: A URDF frame carrying the IMU, or None when `xyz`/`rpy` are used.
        xyz: IMU origin in the base link frame [m], when `frame` is None.
        rpy: IMU orientation in the base link frame, roll-pitch-yaw [rad].
    """

    frame: str | None = None
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class ForceSensorConfig:
    """A force sensor channel (geometry_msgs/WrenchStamped) measuring one contact.

    Attributes:
        contact: The contact it measures.
        topic: The topic carrying the wrench.
        frame: ``world`` or a URDF frame the wrench is expressed in.
        sign: +1 when the wrench is the force on the robot, -1 when it is the
            force the robot applies to the ground.
    """

    contact: str
    topic: str
    frame: str = "world"
    sign: float = 1.0


@dataclass(frozen=True, slots=True)
class TopicsConfig:
    """Which topics feed which signal.

    Attributes:
        joint_states: sensor_msgs/JointState with the measured joint positions.
        imu: sensor_msgs/Imu of the base IMU.
        joint_commands: trajectory_msgs/JointTrajectory, sensor_msgs/JointState
            or std_msgs/Float64MultiArray with the commanded joint motion.
        command_joints: Joint order of a Float64MultiArray command (log names).
        joint_efforts: A sensor_msgs/JointState whose efforts feed the
            torque-based baselines (optional).
        contact_switches: Contact name to a std_msgs/Bool topic.
        desired_forces: Contact name to a geometry_msgs/WrenchStamped topic with
            a controller's desired contact force (optional, for plots/scores).
        base_pose: geometry_msgs/PoseStamped of the true base pose (ground truth).
        base_twist: geometry_msgs/TwistStamped of the true base velocity, world frame.
        base_accel: geometry_msgs/AccelStamped of the true base acceleration, world frame.
        true_joint_states: sensor_msgs/JointState of the true joint state.
    """

    joint_states: str
    imu: str | None = None
    joint_commands: str | None = None
    command_joints: tuple[str, ...] = ()
    joint_efforts: str | None = None
    contact_switches: dict[str, str] = field(default_factory=dict)
    desired_forces: dict[str, str] = field(default_factory=dict)
    base_pose: str | None = None
    base_twist: str | None = None
    base_accel: str | None = None
    true_joint_states: str | None = None


@dataclass(frozen=True, slots=True)
class FilterConfig:
    """Noise figures for the Kalman filters; None means derive a default.

    Attributes:
        encoder_bits: Encoder resolution per revolution [bits]; sets the joint
            position noise (quantization step / sqrt(12)).
        joint_position_noise: Joint position noise std [rad]; overrides bits.
        joint_jerk_noise: Process noise on joint jerk, spectral density std
            [rad/s^3/sqrt(Hz)].
        gyro_noise: Gyro white noise std [rad/s].
        accel_noise: Accelerometer white noise std [m/s^2].
        base_jerk_noise: Process noise on base jerk [m/s^3/sqrt(Hz)].
        leg_odometry_noise: Stance-foot velocity noise std [m/s].
    """

    encoder_bits: int | None = None
    joint_position_noise: float | None = None
    joint_jerk_noise: float = 2000.0
    gyro_noise: float = 0.002
    accel_noise: float = 0.02
    base_jerk_noise: float = 500.0
    leg_odometry_noise: float = 0.05


@dataclass(frozen=True, slots=True)
class WindowConfig:
    """Scoring and estimation windows.

    Attributes:
        touchdown_s: Samples this long after a touchdown are the touchdown
            window, where eq. (3) does not hold [s].
        liftoff_s: Samples this long before a liftoff are left out of the
            headline window [s].
        stance_fraction: A force sensor whose normal force exceeds this fraction
            of the body weight is in stance.
        max_gap_s: A gap in the joint-state clock longer than this splits the
            log into segments [s].
        dejitter: Put each stream's jittery stamps on a regular clock where
            they fit one (`cfest.align.dejitter`).
    """

    touchdown_s: float = 0.020
    liftoff_s: float = 0.010
    stance_fraction: float = 0.02
    max_gap_s: float = 0.05
    dejitter: bool = True


@dataclass(frozen=True, slots=True)
class RobotConfig:
    """A robot's config, with paths resolved against the config's folder."""

    name: str
    path: Path
    urdf: Path
    base: BaseConfig
    contacts: tuple[ContactConfig, ...]
    imu: ImuConfig
    topics: TopicsConfig
    time_source: TimeSource = "header"
    joint_map: dict[str, str] = field(default_factory=dict)
    force_sensors: tuple[ForceSensorConfig, ...] = ()
    filter: FilterConfig = field(default_factory=FilterConfig)
    windows: WindowConfig = field(default_factory=WindowConfig)
    ignore_joints: tuple[str, ...] = ()  # log joints the URDF lacks, left out (log names)

    @property
    def contact_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.contacts)

    def urdf_joint_name(self, log_name: str) -> str:
        """The URDF joint a log's joint name maps to."""
        return self.joint_map.get(log_name, log_name)

    def extra_joints(self, log_names: Sequence[str], model_joints: Sequence[str]) -> list[str]:
        """The log's joints (URDF names) the model lacks, but for those in `ignore_joints`."""
        ignored = set(self.ignore_joints)
        return [
            self.urdf_joint_name(n)
            for n in log_names
            if self.urdf_joint_name(n) not in model_joints and n not in ignored
        ]


class _Table:
    """A TOML table being consumed key by key, so leftovers can be reported."""

    def __init__(self, data: Any, where: str, source: Path, schema: type | None = None) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: [{where}] must be a table, found {type(data).__name__}")
        self.data = dict(data)
        self.where = where
        self.source = source
        self.known: list[str] = []
        # Every key the table may hold, when its record's fields name them all: a
        # missing required key is then likely a typo of a leftover unknown key.
        self.schema = {f.name for f in dataclasses.fields(schema)} if schema else None

    def _name(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def take(self, key: str, kind: type | tuple[type, ...], default: Any = _REQUIRED) -> Any:
        self.known.append(key)
        if key not in self.data:
            if default is _REQUIRED:
                raise ConfigError(
                    f"{self.source}: missing required key '{self._name(key)}'{self._typo(key)}"
                )
            return default
        value = self.data.pop(key)
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if (isinstance(value, bool) and bool not in kinds) or not isinstance(value, kinds):
            expected = " or ".join(k.__name__ for k in kinds)
            raise ConfigError(
                f"{self.source}: key '{self._name(key)}' must be {expected}, "
                f"found {type(value).__name__} {value!r}"
            )
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(
                f"{self.source}: key '{self._name(key)}' must be a finite number, found {value}"
            )
        return value

    def number(
        self,
        key: str,
        kind: type,
        default: Any,
        low: float,
        high: float = math.inf,
        above: bool = False,
    ) -> Any:
        """A number in [low, high] (or (low, high] when `above`), or the default when absent."""
        value = self.take(key, kind, default)
        if value is None or value is default:
            return value
        if value < low or value > high or (above and value == low):
            bound = f"> {low:g}" if above else f">= {low:g}"
            bound += f" and <= {high:g}" if high < math.inf else ""
            raise ConfigError(
                f"{self.source}: key '{self._name(key)}' must be {bound}, found {value}"
            )
        return value

    def _typo(self, key: str) -> str:
        if self.schema is None:
            return ""
        unknown = [str(k) for k in self.data if k not in self.schema]
        typo = difflib.get_close_matches(key, unknown, n=1, cutoff=0.6)
        return f"; found unknown key '{self._name(typo[0])}', a typo?" if typo else ""

    def choice(self, key: str, choices: tuple[str, ...], default: Any = _REQUIRED) -> Any:
        value = self.take(key, str, default)
        if value not in choices and value is not default:
            raise ConfigError(
                f"{self.source}: key '{self._name(key)}' must be one of {', '.join(choices)}, "
                f"found '{value}'{closest(value, choices)}"
            )
        return value

    def strings(self, key: str, default: Any = _REQUIRED) -> tuple[str, ...]:
        value = self.take(key, list, default)
        if any(not isinstance(v, str) for v in value):
            raise ConfigError(f"{self.source}: key '{self._name(key)}' must be a list of strings")
        return tuple(value)

    def vector3(self, key: str) -> tuple[float, float, float]:
        value = self.take(key, list, [0.0, 0.0, 0.0])
        if len(value) != 3 or any(
            isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v)
            for v in value
        ):
            raise ConfigError(
                f"{self.source}: key '{self._name(key)}' must be 3 numbers, found {value!r}"
            )
        return (float(value[0]), float(value[1]), float(value[2]))

    def string_map(self, key: str) -> dict[str, str]:
        value = self.take(key, dict, {})
        for k, v in value.items():
            if not isinstance(v, str):
                raise ConfigError(
                    f"{self.source}: key '{self._name(key)}.{k}' must be str, found {type(v).__name__}"
                )
        return dict(value)

    def table(self, key: str, required: bool = False, schema: type | None = None) -> _Table:
        value = self.take(key, dict, _REQUIRED if required else {})
        return _Table(value, self._name(key), self.source, schema)

    def finish(self) -> None:
        for key in self.data:
            raise ConfigError(
                f"{self.source}: unknown key '{self._name(key)}'{closest(str(key), self.known)}"
            )


def load_config(path: str | Path) -> RobotConfig:
    """Read and validate a robot config.

    Args:
        path: A ``robot.toml`` file, or the folder holding one.

    Raises:
        ConfigError: The file is missing, is not TOML, or breaks the schema.
    """
    path = Path(path)
    folder = path if path.is_dir() else None
    if folder is not None:
        path = path / "robot.toml"
    if not path.is_file():
        inside = sorted(folder.glob("*/robot.toml")) if folder is not None else []
        hint = (
            f"; configs in '{folder}': {', '.join(str(p.parent) for p in inside)}" if inside else ""
        )
        raise ConfigError(f"robot config '{path}' does not exist; expected a robot.toml file{hint}")
    if path.suffix.lower() in (".urdf", ".xacro", ".xml"):
        raise ConfigError(
            f"'{path}' is a robot description, not a cfest config; pass the robot.toml "
            "(or its folder) whose 'urdf' key names it"
        )
    if path.suffix.lower() in (".mcap", ".bag", ".db3", ".csv"):
        raise ConfigError(f"'{path}' is a log, not a cfest config; --robot takes a robot.toml")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # as Windows editors save it
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, OSError) as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from err
    return parse_config(data, path)


def parse_config(data: dict[str, Any], path: Path) -> RobotConfig:
    """Turn a parsed TOML document into a `RobotConfig` (see `load_config`)."""
    root = _Table(data, "", path, RobotConfig)
    name = root.take("name", str)
    urdf = _urdf(path, root.take("urdf", str))
    base = _parse_base(root.table("base", required=True, schema=BaseConfig))
    contacts = _parse_contacts(root.take("contacts", list), path)
    imu = _parse_imu(root.table("imu"))
    topics = _parse_topics(
        root.table("topics", required=True, schema=TopicsConfig), {c.name for c in contacts}
    )
    time_source = root.choice("time_source", ("header", "log"), "header")
    joint_map = root.string_map("joint_map")
    ignore_joints = root.strings("ignore_joints", ())
    force_sensors = _parse_force_sensors(root.take("force_sensors", list, []), path, contacts)
    filter_cfg = _parse_filter(root.table("filter"))
    windows = _parse_windows(root.table("windows"))
    root.finish()
    return RobotConfig(
        name=name,
        path=path.resolve(),
        urdf=urdf,
        base=base,
        contacts=contacts,
        imu=imu,
        topics=topics,
        time_source=time_source,
        joint_map=joint_map,
        ignore_joints=ignore_joints,
        force_sensors=force_sensors,
        filter=filter_cfg,
        windows=windows,
    )


def _urdf(path: Path, name: str) -> Path:
    """The URDF a config names (a path relative to the config, or a ``package://`` URL),
    checked to exist and to be well-formed XML with a <robot> root.

    The check happens here, before the model loads it, so that a broken file is
    reported in one line (the URDF parser prints to the terminal on its own).
    """
    if is_package_url(name):
        return _check_urdf(path, _package_urdf(path, name))
    try:
        urdf = (path.parent / name).resolve()
        exists = urdf.is_file()
    except (OSError, ValueError) as err:
        raise ConfigError(f"{path}: key 'urdf' is not a usable path: {name!r} ({err})") from err
    if not exists:
        raise ConfigError(f"{path}: key 'urdf' names '{urdf}', which does not exist")
    return _check_urdf(path, urdf)


def _package_urdf(path: Path, url: str) -> Path:
    """The file a ``package://`` URL names (`cfest.packages`), which must exist."""
    try:
        urdf, looked = package_file(url)
    except ValueError as err:
        raise ConfigError(f"{path}: key 'urdf': {err}") from err
    if urdf is None:
        name = url[len("package://") :].split("/")[0]
        roots = [str(p.parent) for p in looked if p.parent.is_dir()]  # where NAME could have been
        places = ", ".join(roots[:6]) + (", ..." if len(roots) > 6 else "") or "no such folder"
        raise ConfigError(
            f"{path}: key 'urdf' names package '{name}', which is not installed where cfest "
            f"looks (ROS_PACKAGE_PATH, AMENT_PREFIX_PATH, this Python's share folders): {places}"
        )
    if not urdf.is_file():
        raise ConfigError(f"{path}: key 'urdf' names '{urdf}', which does not exist")
    return urdf.resolve()


def _check_urdf(path: Path, urdf: Path) -> Path:
    """`urdf`, checked to be well-formed XML with a <robot> root."""
    try:
        root = ElementTree.parse(urdf).getroot()
    except (ElementTree.ParseError, OSError) as err:
        raise ConfigError(
            f"{path}: URDF '{urdf}' does not parse: not well-formed XML ({err}); "
            "expected a URDF file"
        ) from err
    if root.tag != "robot":
        raise ConfigError(
            f"{path}: URDF '{urdf}' does not parse: its root element is <{root.tag}>; "
            "expected <robot>"
        )
    found = next(filter(None, map(_xacro, root.iter())), None)
    if found is not None:
        raise ConfigError(
            f"{path}: URDF '{urdf}' is a xacro file ({found}), which URDF readers skip or "
            f"misread; expand it first: xacro {urdf.name} > robot.urdf"
        )
    return urdf


_XACRO = "{http://www.ros.org/wiki/xacro}"


def _xacro(element: ElementTree.Element) -> str | None:
    """What of xacro's an element is or holds, if anything."""
    tag = element.tag if isinstance(element.tag, str) else ""
    if tag.startswith(_XACRO):
        return f"it has <xacro:{tag[len(_XACRO) :]}>"
    value = next((v for v in element.attrib.values() if "${" in v or "$(" in v), None)
    return None if value is None else f"its <{tag}> holds the expression '{value}'"


def _parse_base(t: _Table) -> BaseConfig:
    kind = t.choice("kind", ("free_flyer", "planar"))
    link = t.take("link", str)
    joints = t.strings("joints", ())
    t.finish()
    if kind == "planar" and not joints:
        raise ConfigError(
            f"{t.source}: base.kind = 'planar' needs base.joints (the URDF base joints)"
        )
    if kind == "free_flyer" and joints:
        raise ConfigError(f"{t.source}: base.joints is only for base.kind = 'planar'")
    return BaseConfig(kind=kind, link=link, joints=joints)


def _parse_contacts(items: list[Any], path: Path) -> tuple[ContactConfig, ...]:
    if not items:
        raise ConfigError(f"{path}: 'contacts' must list at least one contact")
    contacts = []
    for i, item in enumerate(items):
        t = _Table(item, f"contacts[{i}]", path, ContactConfig)
        geometry = t.choice("geometry", ("point", "ball"), "point")
        radius = t.number("radius", float, 0.0, 0.0)
        contact = ContactConfig(
            name=t.take("name", str), frame=t.take("frame", str), geometry=geometry, radius=radius
        )
        t.finish()
        if geometry == "ball" and radius <= 0.0:
            raise ConfigError(f"{path}: contacts[{i}].radius must be > 0 for a ball foot")
        contacts.append(contact)
    names = [c.name for c in contacts]
    if len(set(names)) != len(names):
        raise ConfigError(f"{path}: contact names must be unique, found {names}")
    return tuple(contacts)


def _parse_imu(t: _Table) -> ImuConfig:
    imu = ImuConfig(frame=t.take("frame", str, None), xyz=t.vector3("xyz"), rpy=t.vector3("rpy"))
    t.finish()
    return imu


def _parse_topics(t: _Table, contacts: set[str]) -> TopicsConfig:
    topics = TopicsConfig(
        joint_states=t.take("joint_states", str),
        imu=t.take("imu", str, None),
        joint_commands=t.take("joint_commands", str, None),
        command_joints=t.strings("command_joints", ()),
        joint_efforts=t.take("joint_efforts", str, None),
        contact_switches=t.string_map("contact_switches"),
        desired_forces=t.string_map("desired_forces"),
        base_pose=t.take("base_pose", str, None),
        base_twist=t.take("base_twist", str, None),
        base_accel=t.take("base_accel", str, None),
        true_joint_states=t.take("true_joint_states", str, None),
    )
    t.finish()
    _check_topic_names(t, topics)
    for key in ("contact_switches", "desired_forces"):
        for contact in getattr(topics, key):
            if contact not in contacts:
                raise ConfigError(
                    f"{t.source}: topics.{key} names contact '{contact}', which is not in "
                    f"contacts ({', '.join(sorted(contacts))}){closest(contact, contacts)}"
                )
    return topics


def _check_topic_names(t: _Table, topics: TopicsConfig) -> None:
    """Refuse empty topic names (an empty string is not "unmapped": omit the key for that)."""
    names = {k: getattr(topics, k) for k in _TOPIC_KEYS}
    for key in ("contact_switches", "desired_forces"):
        names.update({f"{key}.{c}": v for c, v in getattr(topics, key).items()})
    for key, name in names.items():
        if name is not None and not name.strip():
            raise ConfigError(
                f"{t.source}: key 'topics.{key}' must name a topic, found {name!r}; "
                "leave the key out to map no topic"
            )


_TOPIC_KEYS = (
    "joint_states", "imu", "joint_commands", "joint_efforts", "base_pose", "base_twist",
    "base_accel", "true_joint_states",
)  # fmt: skip


def _parse_force_sensors(
    items: list[Any], path: Path, contacts: tuple[ContactConfig, ...]
) -> tuple[ForceSensorConfig, ...]:
    names = [c.name for c in contacts]
    sensors = []
    for i, item in enumerate(items):
        t = _Table(item, f"force_sensors[{i}]", path, ForceSensorConfig)
        sensor = ForceSensorConfig(
            contact=t.take("contact", str),
            topic=t.take("topic", str),
            frame=t.take("frame", str, "world"),
            sign=t.take("sign", float, 1.0),
        )
        t.finish()
        if not sensor.topic.strip():
            raise ConfigError(f"{path}: key 'force_sensors[{i}].topic' must name a topic, found ''")
        if sensor.sign not in (1.0, -1.0):
            raise ConfigError(
                f"{path}: key 'force_sensors[{i}].sign' must be 1 or -1, found {sensor.sign:g}"
            )
        if sensor.contact not in names:
            raise ConfigError(
                f"{path}: force_sensors[{i}].contact '{sensor.contact}' is not a contact "
                f"({', '.join(names)}){closest(sensor.contact, names)}"
            )
        sensors.append(sensor)
    return tuple(sensors)


def _parse_filter(t: _Table) -> FilterConfig:
    d = FilterConfig()
    cfg = FilterConfig(
        encoder_bits=t.number("encoder_bits", int, None, 1, 64),
        joint_position_noise=t.number("joint_position_noise", float, None, 0.0, above=True),
        joint_jerk_noise=t.number("joint_jerk_noise", float, d.joint_jerk_noise, 0.0, above=True),
        gyro_noise=t.number("gyro_noise", float, d.gyro_noise, 0.0, above=True),
        accel_noise=t.number("accel_noise", float, d.accel_noise, 0.0, above=True),
        base_jerk_noise=t.number("base_jerk_noise", float, d.base_jerk_noise, 0.0, above=True),
        leg_odometry_noise=t.number(
            "leg_odometry_noise", float, d.leg_odometry_noise, 0.0, above=True
        ),
    )
    t.finish()
    return cfg


def _parse_windows(t: _Table) -> WindowConfig:
    d = WindowConfig()
    cfg = WindowConfig(
        touchdown_s=t.number("touchdown_s", float, d.touchdown_s, 0.0, DAY_S),
        liftoff_s=t.number("liftoff_s", float, d.liftoff_s, 0.0, DAY_S),
        stance_fraction=t.number("stance_fraction", float, d.stance_fraction, 0.0, 1.0),
        max_gap_s=t.number("max_gap_s", float, d.max_gap_s, 0.0, DAY_S, above=True),
        dejitter=t.take("dejitter", bool, d.dejitter),
    )
    t.finish()
    return cfg
