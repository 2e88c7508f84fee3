"""What a log holds: topics, types, counts, rates, gaps; and how it fits a robot config.

`inspect_log` reads only the log times of a binary log (no decoding), so it is
about as fast as iterating the file. With a config it also checks every mapped
topic (present, of an accepted type) and the joints: the joint-state topic's
names, mapped to URDF names, against the URDF's actuated joints.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from cfest.config import RobotConfig
from cfest.errors import TOPIC_CUTOFF, close_match
from cfest.logs.formats import log_kind, read_log, scan_log
from cfest.logs.mcap_log import ENCODINGS
from cfest.logs.messages import SPECS
from cfest.logs.roles import topic_roles
from cfest.signals import JOINT_STATE
from cfest.terminal import print_table


@dataclass(frozen=True, slots=True)
class TopicStats:
    """One topic's numbers.

    Attributes:
        topic: The topic.
        msgtype: Its type ("" when the file names none).
        count: Messages.
        rate_hz: Median message rate [Hz] (0 with fewer than 2 messages).
        largest_gap_s: Largest interval between log times [s].
        decoded: Whether cfest decodes this type in this encoding.
        encoding: The message encoding when cfest decodes none of it (json,
            protobuf), else "".
    """

    topic: str
    msgtype: str
    count: int
    rate_hz: float
    largest_gap_s: float
    decoded: bool
    encoding: str = ""


@dataclass(frozen=True, slots=True)
class MappedTopic:
    """A topic the config maps, and what the log has for it.

    Attributes:
        role: Where the config maps it.
        topic: The topic.
        found_type: The type in the log, or None when the topic is missing.
        ok: Present with an accepted type.
        expected: Accepted types.
        suggestion: For a missing topic, the log's topic most like it that the
            config maps nowhere, if one is close.
    """

    role: str
    topic: str
    found_type: str | None
    ok: bool
    expected: tuple[str, ...]
    suggestion: str | None = None


@dataclass(frozen=True, slots=True)
class InspectReport:
    """A log's contents, and with a config, how they match it.

    Attributes:
        path: The log.
        format: Its format label.
        duration_s: Last minus first log time over all topics [s].
        topics: Per-topic numbers, sorted by topic.
        mapped: The config's topics (empty without a config).
        joints_found: Model joints the joint-state topic carries (URDF names).
        joints_missing: Model joints it lacks.
        joints_extra: Its joints that are not in the model.
        note: Why the joint check was skipped, if it was.
    """

    path: Path
    format: str
    duration_s: float
    topics: tuple[TopicStats, ...]
    mapped: tuple[MappedTopic, ...] = ()
    joints_found: tuple[str, ...] = ()
    joints_missing: tuple[str, ...] = ()
    joints_extra: tuple[str, ...] = ()
    note: str = ""


def _times(path: Path) -> tuple[str, dict[str, tuple[str, np.ndarray, str]]]:
    """The format, and per topic its type, log times and unread encoding (see `TopicStats`)."""
    kind, _ = log_kind(path)
    if kind == "csv":
        log = read_log(path)
        return log.format, {t: (s.msgtype, s.log_time_ns, "") for t, s in log.streams.items()}
    scan = scan_log(path, times_only=True)
    none = np.zeros(0, np.int64)
    return scan.format, {
        t: (
            scan.topics[t].msgtype,
            raw.log_time_ns(),
            "" if raw.encoding in ENCODINGS else raw.encoding,
        )
        for t, raw in scan.raws.items()
    } | {t: (i.msgtype, none, "") for t, i in scan.topics.items() if t not in scan.raws}


def _stats(topic: str, msgtype: str, stamps: np.ndarray, encoding: str) -> TopicStats:
    steps = np.diff(np.sort(stamps)) * 1e-9
    median = float(np.median(steps)) if len(steps) else 0.0
    return TopicStats(
        topic,
        msgtype,
        len(stamps),
        1.0 / median if median > 0 else 0.0,
        float(steps.max()) if len(steps) else 0.0,
        msgtype in SPECS and not encoding,
        encoding,
    )


def inspect_log(path: str | Path, config: RobotConfig | None = None) -> InspectReport:
    """Summarize a log, and check it against a config when one is given.

    Raises:
        LogFormatError: The log cannot be read.
    """
    path = Path(path)
    fmt, times = _times(path)
    stats = tuple(_stats(t, *found) for t, found in sorted(times.items()))
    stamps = [s for _, s, _ in times.values() if len(s)]
    duration = (
        (max(s.max() for s in stamps) - min(s.min() for s in stamps)) * 1e-9 if stamps else 0.0
    )
    report = InspectReport(path, fmt, float(duration), stats)
    if config is None:
        return report
    types = {t.topic: t.msgtype for t in stats}
    roles = topic_roles(config)
    unmapped = [t for t in types if t not in {r.topic for r in roles}]
    mapped = tuple(
        MappedTopic(
            r.role,
            r.topic,
            types.get(r.topic),
            types.get(r.topic) in r.types,
            r.types,
            None if r.topic in types else close_match(r.topic, unmapped, TOPIC_CUTOFF),
        )
        for r in roles
    )
    return _check_joints(path, config, report, mapped)


def _check_joints(
    path: Path, config: RobotConfig, report: InspectReport, mapped: tuple[MappedTopic, ...]
) -> InspectReport:
    report = replace(report, mapped=mapped)
    topic = config.topics.joint_states
    if not any(m.topic == topic and m.found_type == JOINT_STATE for m in mapped):
        return replace(report, note=f"no {JOINT_STATE} on '{topic}': joints not checked")
    model = urdf_actuated_joints(config)
    if model is None:
        return replace(report, note=f"cannot read URDF '{config.urdf}': joints not checked")
    names = read_log(path, [topic]).streams[topic].every_name()
    log = [config.urdf_joint_name(n) for n in names]
    return replace(
        report,
        joints_found=tuple(j for j in model if j in log),
        joints_missing=tuple(j for j in model if j not in log),
        joints_extra=tuple(config.extra_joints(names, model)),
    )


def urdf_actuated_joints(config: RobotConfig) -> tuple[str, ...] | None:
    """Revolute, continuous and prismatic URDF joints without mimic, minus base joints."""
    try:
        root = ET.parse(config.urdf).getroot()
    except (OSError, ET.ParseError):
        return None
    return tuple(
        j.get("name", "")
        for j in root.iter("joint")
        if j.get("type") in ("revolute", "continuous", "prismatic")
        and j.find("mimic") is None
        and j.get("name") not in config.base.joints
    )


def _table(*headers: str) -> Table:
    """A table whose cells wrap rather than cut names short on a narrow terminal
    (and do not wrap off one: `cfest.terminal.print_table`)."""
    table = Table()
    for header in headers:
        table.add_column(escape(header), overflow="fold")
    return table


def render_inspect(report: InspectReport, console: Console) -> None:
    """Print an `InspectReport` as tables.

    Names from the log and the config are escaped: rich would take ``[s]`` in a
    name for markup, strike the rest through and drop the brackets.
    """
    console.print(
        f"[bold]{escape(str(report.path))}[/bold]  {report.format}, {report.duration_s:.3f} s"
    )
    table = _table("topic", "type", "count", "rate [Hz]", "largest gap [s]")
    for t in report.topics:
        kind = escape(t.msgtype or "?")
        if not t.decoded:
            how = f"{escape(t.encoding)}, not decoded" if t.encoding else "not decoded"
            kind = f"[dim]{kind} ({how})[/dim]"
        table.add_row(
            escape(t.topic), kind, str(t.count), f"{t.rate_hz:.1f}", f"{t.largest_gap_s:.4f}"
        )
    print_table(console, table)
    if report.mapped:
        roles = _table("config", "topic", "status")
        for m in report.mapped:
            expected = " or ".join(m.expected)
            status = (
                "[green]found[/green]" if m.ok
                else f"[red]missing; did you mean {escape(repr(m.suggestion))}?[/red]" if m.suggestion
                else "[red]missing[/red]" if m.found_type is None
                else f"[red]{escape(f'type {m.found_type}, expected {expected}')}[/red]"
            )  # fmt: skip
            roles.add_row(escape(m.role), escape(m.topic), status)
        print_table(console, roles)
    if report.note:
        console.print(f"[yellow]{escape(report.note)}[/yellow]")
    elif report.mapped:
        console.print(f"joints found: {len(report.joints_found)}")
        for label, joints in (
            ("missing from the log", report.joints_missing),
            ("not in the model", report.joints_extra),
        ):
            if joints:
                console.print(f"[red]joints {label}: {escape(', '.join(joints))}[/red]")
