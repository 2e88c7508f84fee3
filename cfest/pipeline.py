"""The whole estimate for one log: read, align, reconstruct, estimate.

`run_estimate` is what `cfest estimate` and `cfest score` call for each log.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal, get_args

import numpy as np

from cfest.align import align, alignment_notes
from cfest.config import RobotConfig, TopicsConfig
from cfest.contact_state import (
    contact_from_switches,
    detect_contact,
    extend_contact,
    refine_contact,
    touchdown_windows,
)
from cfest.errors import TOPIC_CUTOFF, DataError, UsageError, check_choice, closest_each
from cfest.forces import ForceEstimate
from cfest.logs import config_topics, read_log
from cfest.model import RobotModel
from cfest.reconstruct import reconstruct_state, same_filters
from cfest.references import fused_acceleration, measured_acceleration, reference_acceleration
from cfest.signals import SignalSet
from cfest.state import RobotState
from cfest.timerange import check_contacts, crop_signals, range_notes, select_contacts
from cfest.units import unit_notes

Method = Literal["paper", "torque", "momentum"]
SwingSource = Literal["reference", "measured", "fused"]
ContactSource = Literal["auto", "switch", "detect"]
Split = Literal["min_norm", "qp"]


@dataclass(frozen=True, slots=True)
class EstimateOptions:
    """What a user can choose about an estimate.

    Attributes:
        method: ``paper`` (eq. 25), ``torque`` or ``momentum`` (baselines that
            need joint efforts in the log).
        swing_acc: ``reference`` (the commanded swing accelerations, eq. 24:
            the paper's choice and the default), ``fused`` (the commands plus
            the tracking error the encoders show,
            `cfest.references.fused_acceleration`; about half the error of
            ``reference`` where the swing leg rings after impacts) or
            ``measured`` (smoothed encoder accelerations).
        split: Per-contact split where forces are not observable: ``min_norm`` or ``qp``.
        start_s: Start of the time range, seconds from the log's start.
        end_s: End of the time range, seconds from the log's start.
        contacts: Contacts to report (None: all; a string: one contact).
        contact_source: ``auto`` (the switches the config maps when the log has
            them all, else detected from foot kinematics), ``switch`` (the
            switches; an error if the log lacks one) or ``detect``.
        salvage: Recover the readable prefix of a truncated log.
        references: Also read the channels the estimate does not use but scores
            and recordings show: force sensors, desired forces and ground truth.
            ``cfest estimate`` without ``--rrd`` leaves them unread.
        refilter: Filter the state again with the refined contact state
            whenever it differs from the first, not only when its touchdowns
            (or a free-flying base's still phases) do (see `run_estimate`).
    """

    method: Method = "paper"
    swing_acc: SwingSource = "reference"
    split: Split = "min_norm"
    start_s: float | None = None
    end_s: float | None = None
    contacts: tuple[str, ...] | None = None
    contact_source: ContactSource = "auto"
    salvage: bool = False
    references: bool = True
    refilter: bool = False

    def __post_init__(self) -> None:
        """Check the options before any log is read: a long log takes seconds to read.

        `contacts` is stored as a tuple: a list gives its names, a string one name.

        Raises:
            UsageError: A choice is none of its kind's, a bound is not a finite
                number, or the start is not before the end.
        """
        check_choice("method", self.method, get_args(Method))
        check_choice("swing_acc", self.swing_acc, get_args(SwingSource))
        check_choice("split", self.split, get_args(Split))
        check_choice("contact_source", self.contact_source, get_args(ContactSource))
        if self.contacts is not None:
            names = (self.contacts,) if isinstance(self.contacts, str) else tuple(self.contacts)
            object.__setattr__(self, "contacts", names)
        for name, value in (("--start", self.start_s), ("--end", self.end_s)):
            if value is not None and not math.isfinite(value):
                raise UsageError(
                    f"{name} {value}: expected a finite time in seconds from the log's start"
                )
        if self.start_s is not None and self.end_s is not None and self.start_s >= self.end_s:
            raise UsageError(f"--start {self.start_s:g} s is not before --end {self.end_s:g} s")


@dataclass(frozen=True, slots=True)
class EstimateResult:
    """Everything an estimate produced for one log."""

    path: Path
    robot: RobotModel
    signals: SignalSet
    state: RobotState
    forces: ForceEstimate
    notes: tuple[str, ...] = field(default_factory=tuple)


def run_estimate(
    path: str | Path,
    robot: RobotModel,
    options: EstimateOptions = EstimateOptions(),
    progress: Callable[[str, float], None] | None = None,
) -> EstimateResult:
    """Read a log and estimate its contact forces.

    The contact state comes from the contact switches when the log has them,
    else from foot kinematics. Either way a second pass keeps, inside each
    stance, only the samples where the first estimate's normal force says the
    foot is loaded (hysteresis, `cfest.contact_state.refine_contact`): a switch
    or a schedule alone opens contact late and closes it early or late, and
    eq. (3) holds only while the foot is really loaded (EQUATIONS.md, traps).

    The state is filtered again with the refined contact state only where that
    sets up its filters differently (`cfest.reconstruct.same_filters`: other
    touchdowns, or for a free-flying base other still phases), or
    with ``options.refilter``. Otherwise only the leg odometry would change,
    at the stance ends that moved, and the first state is kept
    (``result.state.contact`` is then the first contact state): eq. (25) is
    solved again only at the samples whose contact changed. Where the first
    state was kept, filtering again would have moved the total force by
    3e-5 N at most on the bundled 0.5 m/s jog, and by 6e-4 N on the
    10-minute benchmark jog (README, speed).

    With the paper's method, eq. (25) is solved only where some foot is in
    stance: in flight the forces are 0, and the inverse-dynamics diagnostics
    (``forces.metadata["diagnostics"]``, never written out) are NaN.

    Args:
        path: The log (MCAP, ROS 1 bag, ROS 2 bag directory or CSV).
        robot: The robot model (`cfest.model.load_model`).
        options: See `EstimateOptions`.
        progress: Called with a stage name and the fraction done.

    Raises:
        CfestError: The log, the config or the options cannot give an estimate.
    """
    check_contacts(options.contacts, robot.config.contact_names)  # before the log is read
    report = progress or (lambda stage, fraction: None)
    notes: list[str] = []
    report("read", 0.0)
    signals = read_signals(path, robot, options, notes, report)
    contact = initial_contact(signals, robot, options, notes)
    report("filter", 0.0)
    state = reconstruct_state(signals, robot, contact)
    report("filter", 1.0)
    swing = _swing_acceleration(signals, robot, state, options)
    # A foot stays loaded for a few ms after a switch or schedule says it lifted
    # off (EQUATIONS.md): the first pass keeps each stance longer, the second
    # ends it where the estimated normal force does.
    candidate = extend_contact(contact, signals.stamp_ns)
    partial = options.method == "paper"  # eq. (25) is solved at the stance samples only
    forces = _estimate(robot, signals, state, candidate, swing, options, report, partial)
    refined = refine_contact(candidate, forces, weight=robot.weight)
    changed = not np.array_equal(refined, contact)  # the state was filtered with `contact`
    if changed and (options.refilter or not same_filters(state, robot, refined, signals)):
        del forces  # a long log's first estimate and state are let go before the second
        # into the first state's arrays, its joint motion kept if it can be
        state = reconstruct_state(signals, robot, refined, recycle=state)
        report("filter", 1.0)
        if options.swing_acc != "reference":  # the commands alone do not depend on the state
            swing = _swing_acceleration(signals, robot, state, options)
        forces = _estimate(robot, signals, state, refined, swing, options, report, partial)
    elif not np.array_equal(refined, candidate):  # the same state: only the changed samples
        previous = forces if partial else None  # the baselines solve every sample again
        forces = _estimate(
            robot, signals, state, refined, swing, options, report, partial, previous=previous
        )
    forces = select_contacts(forces, options.contacts)
    if signals.segments is not None and len(signals.segments) > 1:
        notes.append(
            f"the log splits into {len(signals.segments)} segments at gaps; each was filtered apart"
        )
    if swing.window_s > 0:
        notes.append(
            f"swing accelerations derived from {swing.source} (Savitzky-Golay, {swing.window_s * 1e3:g} ms)"
        )
    return EstimateResult(Path(path), robot, signals, state, forces, tuple(notes))


def read_signals(
    path: str | Path,
    robot: RobotModel,
    options: EstimateOptions,
    notes: list[str],
    report: Callable[[str, float], None] | None = None,
) -> SignalSet:
    """Read the topics an estimate needs and align them onto one timeline."""
    report = report or (lambda stage, fraction: None)
    config = robot.config
    required, optional = needed_topics(robot, options)
    log = read_log(path, required, optional=optional, salvage=options.salvage)
    report("read", 1.0)
    report("align", 0.0)
    if log.salvaged:
        notes.append(f"salvaged: {log.salvaged}")
    config = without_unlogged(aligned_config(config, options), options, set(log.topics), notes)
    signals = align(log, config, robot.joint_names)
    notes.extend(alignment_notes(signals))
    del log  # the decoded streams: the aligned copies are all that is used from here
    notes.extend(range_notes(signals, options.start_s, options.end_s))
    signals = crop_signals(signals, options.start_s, options.end_s)
    notes.extend(unit_notes(signals, robot))
    report("align", 1.0)
    return signals


def needed_topics(robot: RobotModel, options: EstimateOptions) -> tuple[list[str], list[str]]:
    """The topics an estimate cannot do without, and those it uses when present."""
    t = robot.config.topics
    if t.imu is None:
        raise DataError(
            f"robot '{robot.config.name}': eq. (25) needs the base acceleration, but the config "
            "maps no IMU; set topics.imu"
        )
    required = [t.joint_states, t.imu]
    if options.method == "paper" and options.swing_acc != "measured":
        if t.joint_commands is None:
            raise DataError(
                f"{options.swing_acc} swing accelerations need joint commands, but the config "
                "maps no topics.joint_commands; map it or pass --swing-acc measured"
            )
        required.append(t.joint_commands)
    if options.method != "paper":
        if t.joint_efforts is None:
            raise DataError(
                f"--method {options.method} needs joint efforts; map topics.joint_efforts "
                "(a sensor_msgs/JointState with efforts) in the robot config"
            )
        required.append(t.joint_efforts)
    used = config_topics(aligned_config(robot.config, options))
    optional = [topic for topic in used if topic not in required]
    return required, optional


def aligned_config(config: RobotConfig, options: EstimateOptions) -> RobotConfig:
    """The config with only the topics to read: without references, none of them."""
    if options.references:
        return config
    t = config.topics
    efforts = t.joint_efforts if options.method != "paper" else None
    topics = TopicsConfig(
        joint_states=t.joint_states,
        imu=t.imu,
        joint_commands=t.joint_commands,
        command_joints=t.command_joints,
        joint_efforts=efforts,
        contact_switches=t.contact_switches,
    )
    return replace(config, topics=topics, force_sensors=())


def without_unlogged(
    config: RobotConfig, options: EstimateOptions, logged: set[str], notes: list[str]
) -> RobotConfig:
    """The config without the mapped topics the log lacks and the estimate can do without.

    Contact switches are left out when any is missing, unless ``contact_source``
    is ``switch`` (with ``auto`` the contact state is then detected, with a
    note); joint commands when the swing accelerations do not come from them.
    Any other mapped topic the log lacks is an error in `cfest.align.align`.
    """
    t = config.topics
    switches = [topic for topic in t.contact_switches.values() if topic not in logged]
    drop_switches = bool(switches) and options.contact_source != "switch"
    if drop_switches and options.contact_source == "auto":
        mapped = config_topics(config)
        others = [topic for topic in logged if topic not in mapped]
        notes.append(
            f"contact switch topic(s) {', '.join(switches)} not in the log"
            f"{closest_each(switches, others, TOPIC_CUTOFF)}; --contact-source switch makes that an error"
        )
    uses_commands = options.method == "paper" and options.swing_acc != "measured"
    drop_commands = t.joint_commands is not None and t.joint_commands not in logged
    drop_commands = drop_commands and not uses_commands
    if not (drop_switches or drop_commands):
        return config
    topics = replace(
        t,
        contact_switches={} if drop_switches else t.contact_switches,
        joint_commands=None if drop_commands else t.joint_commands,
    )
    return replace(config, topics=topics)


def initial_contact(
    signals: SignalSet, robot: RobotModel, options: EstimateOptions, notes: list[str]
) -> np.ndarray:
    """(T, C) first-pass stance state: the switches, or foot kinematics."""
    if options.contact_source == "switch" and signals.contact_switch is None:
        raise DataError("--contact-source switch, but the log has no contact switches mapped")
    if signals.contact_switch is not None and options.contact_source != "detect":
        return contact_from_switches(signals.contact_switch)
    notes.append("contact state detected from foot kinematics (no switches used)")
    airborne = np.zeros((len(signals), len(robot.contact_frames)), dtype=bool)
    rough = reconstruct_state(signals, robot, airborne)
    detected = detect_contact(robot, rough)
    if not detected.any():
        notes.append(
            "foot kinematics found no foot in stance, so every force is 0: detection needs "
            "feet still in the world, and with no contact known the base velocity comes from "
            "the accelerometer alone, which misses a walking or jogging robot's speed; map the "
            "contact switches (topics.contact_switches)"
        )
    return detected


def _swing_acceleration(signals, robot, state, options):
    if options.swing_acc == "measured":
        return measured_acceleration(robot, state)
    if options.swing_acc == "fused":
        return fused_acceleration(robot, signals, state)
    return reference_acceleration(signals)


def _estimate(
    robot, signals, state, contact, swing, options, report, stance_only=False, previous=None
) -> ForceEstimate:
    from cfest.baselines import estimate_forces_momentum, estimate_forces_torque
    from cfest.estimate import estimate_forces

    touchdown = touchdown_windows(contact, signals.stamp_ns, robot.config.windows.touchdown_s)
    common = {
        "touchdown": touchdown,
        "split": options.split,
        "progress": lambda f: report("estimate", f),
    }
    if options.method == "paper":
        return estimate_forces(
            robot,
            state,
            contact,
            swing.acceleration,
            metadata=swing.metadata,
            stance_only=stance_only,
            previous=previous,
            **common,
        )
    if signals.joint_effort is None:
        raise DataError(f"--method {options.method} needs joint efforts, and the log has none")
    if options.method == "torque":
        return estimate_forces_torque(robot, state, contact, signals.joint_effort, **common)
    return estimate_forces_momentum(robot, state, contact, signals.joint_effort, **common)
