"""Bad input never crashes cfest or loses data: a corpus of malformed inputs, each with its exact outcome.

Every case runs the command line in-process (`cfest.cli.main`). A failing case
must print exactly one ``error: ...`` line on stderr (matching the case's
pattern: the file, the topic or key, what was expected and what was found),
exit with the case's code (2 usage/config, 1 data), print no traceback and
leave no output and no temporary file behind. A recoverable case must succeed,
write its output, and say what it did in a ``note: ...`` line and in the
output's metadata.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from bad_inputs import (
    OUT,
    ROBOT,
    Base,
    csv_edit,
    drop_joint,
    drop_rows,
    edit_stream,
    estimate,
    flipped,
    make_base,
    poke,
    random_bytes,
    recompressed_bag,
    rename_joint,
    replace_once,
    restamp,
    rewrite_mcap,
    robot_copy,
    truncated,
    truncated_bag,
    without,
    written,
)

from cfest.cli import main
from cfest.logs import read_log
from cfest.outputs import read_table_metadata
from cfest.signals import JOINT_STATE

Build = Callable[[Base, Path], list[str]]


@dataclass(frozen=True)
class Case:
    """One malformed input and what cfest must do with it.

    Attributes:
        name: The case's id.
        build: Makes the input in a folder; returns the command line.
        code: Exit code: 0 (recovered), 1 (data error) or 2 (usage/config error).
        pattern: Regex the error line (code != 0) or some note line (code 0) must match.
        meta: Regexes the metadata's notes must match, for recovered cases.
        segments: Segments the metadata must record, for recovered cases.
    """

    name: str
    build: Build
    code: int
    pattern: str | None
    meta: tuple[str, ...] = ()
    segments: int | None = None
    check: Callable[[Path], None] | None = field(default=None, compare=False)


JS, IMU_T, CMD = "/joint_states", "/imu/data", "/joint_commands"
SECOND = 1_000_000_000


def _rows(start_s: float, stop_s: float) -> slice:
    return slice(int(start_s * 1000), int(stop_s * 1000))


def _gap(start_s: float, stop_s: float, topics: tuple[str, ...] | None = None):
    """A keep-mask dropping every message of `topics` (None: all) stamped in [start, stop) s."""

    def keep(stream):
        t0 = stream.log_time_ns[0]
        t = (stream.log_time_ns - t0) * 1e-9
        inside = (t >= start_s) & (t < stop_s)
        return ~inside if topics is None or stream.topic in topics else np.ones(len(t), bool)

    return keep


def _existing(base: Base, d: Path) -> list[str]:
    (d / OUT).write_bytes(b"precious")
    return estimate(base.log("mcap"), d)


def _untouched(d: Path) -> None:
    assert (d / OUT).read_bytes() == b"precious"


def _output_directory(base: Base, d: Path) -> list[str]:
    (d / OUT).mkdir()
    (d / OUT / "keep.txt").write_text("precious")
    return [*estimate(base.log("mcap"), d), "--force"]


def _directory_kept(d: Path) -> None:
    assert (d / OUT / "keep.txt").read_text() == "precious"


def _bag_over_a_folder(base: Base, d: Path) -> list[str]:
    (d / "data").mkdir()
    (d / "data" / "keep.txt").write_text("precious")
    return ["simulate", "-o", str(d / "data"), "--duration", "0.05", "--force"]


def _folder_kept(d: Path) -> None:
    assert [p.name for p in (d / "data").iterdir()] == ["keep.txt"]
    assert (d / "data" / "keep.txt").read_text() == "precious"


def _compressed_cut(compression: str, keep: float, *extra: str) -> Build:
    def build(base: Base, d: Path) -> list[str]:
        bag = recompressed_bag(base.log("ros1"), d / "full.bag", compression)
        cut = truncated(bag, d / f"{compression}.bag", keep)
        bag.unlink()
        return estimate(cut, d, *extra)

    return build


def _empty_topic(base: Base, d: Path) -> list[str]:
    streams = drop_rows(
        list(base.streams), lambda s: np.arange(len(s)) >= (len(s) if s.topic == IMU_T else 0)
    )
    return estimate(written(streams, d, "log.bag"), d)


def _intact(d: Path) -> None:
    assert not any("salvaged" in n for n in read_table_metadata(d / OUT)["notes"])


def _no_storage(base: Base, d: Path) -> list[str]:
    bag = truncated_bag(base, "ros2-sqlite3", d, 1.0)
    (bag / base.storage_file("ros2-sqlite3").name).unlink()
    return estimate(bag, d)


def _bag_dir_without_metadata(base: Base, d: Path) -> list[str]:
    bag = truncated_bag(base, "ros2-mcap", d, 1.0)
    (bag / "metadata.yaml").unlink()
    return estimate(bag, d)


def _bad_metadata(base: Base, d: Path) -> list[str]:
    bag = truncated_bag(base, "ros2-mcap", d, 1.0)
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    return estimate(bag, d)


def _random_db3(base: Base, d: Path) -> list[str]:
    bag = truncated_bag(base, "ros2-sqlite3", d, 1.0)
    random_bytes(bag / base.storage_file("ros2-sqlite3").name, 8192)
    return estimate(bag, d)


def _schemaless(base: Base, d: Path) -> list[str]:
    src = base.log("mcap")
    rewrite_mcap(
        src,
        d / "log.mcap",
        lambda topic, s: None if topic == IMU_T else (s.name, s.encoding, s.data),
    )
    return estimate(d / "log.mcap", d)


def _empty_schema(base: Base, d: Path) -> list[str]:
    src = base.log("mcap")
    rewrite_mcap(
        src,
        d / "log.mcap",
        lambda topic, s: (s.name, s.encoding, b"" if topic == IMU_T else s.data),
    )
    return estimate(d / "log.mcap", d)


def _bad_schema_text(base: Base, d: Path) -> list[str]:
    src = base.log("mcap")
    rewrite_mcap(
        src,
        d / "log.mcap",
        lambda topic, s: (s.name, s.encoding, b"float64 x y z ][" if topic == IMU_T else s.data),
    )
    return estimate(d / "log.mcap", d)


def _wrong_type(base: Base, d: Path) -> list[str]:
    js = next(s for s in base.streams if s.topic == JS)
    streams = [s for s in base.streams if s.topic != IMU_T] + [
        type(js)(IMU_T, JOINT_STATE, js.log_time_ns, js.header_stamp_ns, js.fields, js.names)
    ]
    return estimate(written(streams, d), d)


def _from(change: Callable[[list], list], name: str = "log.mcap", *extra: str, **kwargs) -> Build:
    return lambda base, d: estimate(
        written(change(list(base.streams)), d, name, **kwargs), d, *extra
    )


def _csv(column: str, change: Callable[[list[str]], list[str]]) -> Build:
    return lambda base, d: estimate(csv_edit(base.log("csv"), d / "log.csv", column, change), d)


def _csv_text(change: Callable[[str], str]) -> Build:
    def build(base: Base, d: Path) -> list[str]:
        (d / "log.csv").write_text(change(base.log("csv").read_text()))
        return estimate(d / "log.csv", d)

    return build


def _add_column(text: str, name: str) -> str:
    header, *rows = text.splitlines()
    return "\n".join([f"{header},{name}", *(f"{row},0" for row in rows)]) + "\n"


def _robot(edit: Callable[[str], str], urdf: Callable[[str], str] | None = None) -> Build:
    return lambda base, d: estimate(base.log("mcap"), d, robot=robot_copy(d, edit, urdf))


def _cut(fmt: str, keep: float | int, *extra: str) -> Build:
    def build(base: Base, d: Path) -> list[str]:
        if fmt.startswith("ros2"):
            return estimate(truncated_bag(base, fmt, d, float(keep)), d, *extra)
        src = base.log(fmt)
        return estimate(truncated(src, d / f"cut{src.suffix}", keep), d, *extra)

    return build


SALVAGED = r"salvaged: read (\d+) messages on \d+ topics spanning [\d.]+ s"

# fmt: off
CASES = [
    # Files that are not logs, or not whole ones.
    Case("zero_byte_mcap", lambda b, d: estimate(truncated(b.log("mcap"), d / "z.mcap", 0), d), 1,
         r"z\.mcap: empty file \(0 bytes\); expected an MCAP file"),
    Case("zero_byte_bag", lambda b, d: estimate(truncated(b.log("ros1"), d / "z.bag", 0), d), 1,
         r"z\.bag: empty file \(0 bytes\); expected a ROS 1 bag"),
    Case("zero_byte_csv", lambda b, d: estimate(truncated(b.log("csv"), d / "z.csv", 0), d), 1,
         r"z\.csv: empty file \(0 bytes\); expected a CSV log"),
    Case("random_bytes_mcap", lambda b, d: estimate(random_bytes(d / "r.mcap"), d), 1,
         r"r\.mcap: not an MCAP file: it starts with b'.*', expected the MCAP magic"),
    Case("random_bytes_bag", lambda b, d: estimate(random_bytes(d / "r.bag"), d), 1,
         r"r\.bag: not a readable ROS 1 bag: it starts with b'.*', expected the magic line b'#ROSBAG V2\.0\\n'"),
    Case("random_bytes_csv", lambda b, d: estimate(random_bytes(d / "r.csv"), d), 1,
         r"r\.csv: "),
    Case("random_bytes_db3", _random_db3, 1, r"bag_sqlite3: not a readable ROS 2 bag"),
    Case("missing_log", lambda b, d: estimate(d / "nope.mcap", d), 1,
         r"log '.*nope\.mcap' does not exist; expected a file or a ROS 2 bag directory"),
    Case("unknown_log_suffix", lambda b, d: estimate(random_bytes(d / "log.txt"), d), 1,
         r"log\.txt: unknown log format '\.txt'; supported: \.mcap"),
    Case("mcap_cut_in_magic", _cut("mcap", 5), 1, r"cut\.mcap: truncated MCAP file \(5 bytes\); expected at least the 8-byte MCAP magic"),
    Case("mcap_cut_half", _cut("mcap", 0.5), 1, r"cut\.mcap: truncated or corrupt MCAP file .*--salvage"),
    Case("mcap_cut_before_summary", _cut("mcap", 0.999), 1, r"cut\.mcap: truncated or corrupt MCAP file .*--salvage"),
    Case("bag_cut_in_header", _cut("ros1", 20), 1, r"cut\.bag: not a readable ROS 1 bag .*--salvage"),
    Case("bag_cut_half", _cut("ros1", 0.5), 1, r"cut\.bag: not a readable ROS 1 bag .*--salvage"),
    Case("bag_cut_before_index", _cut("ros1", 0.999), 1, r"cut\.bag: not a readable ROS 1 bag .*--salvage"),
    Case("ros2_sqlite3_cut_half", _cut("ros2-sqlite3", 0.5), 1, r"bag_sqlite3: not a readable ROS 2 bag .*--salvage"),
    Case("ros2_sqlite3_cut_tail", _cut("ros2-sqlite3", 0.95), 1, r"bag_sqlite3: not a readable ROS 2 bag .*--salvage"),
    Case("ros2_mcap_cut_half", _cut("ros2-mcap", 0.5), 1, r"bag_mcap: not a readable ROS 2 bag .*--salvage"),
    Case("ros2_mcap_cut_tail", _cut("ros2-mcap", 0.999), 1, r"bag_mcap: not a readable ROS 2 bag .*--salvage"),
    Case("csv_cut_mid_row", _cut("csv", 0.5), 1, r"cut\.csv: truncated or malformed CSV"),
    Case("bag_dir_without_metadata", _bag_dir_without_metadata, 1,
         r"bag_mcap: directory without metadata\.yaml; expected a ROS 2 bag directory .*found: bag_mcap\.mcap"),
    Case("bag_dir_missing_storage_file", _no_storage, 1, r"bag_sqlite3: .*bag_sqlite3\.db3"),
    Case("bag_dir_bad_metadata", _bad_metadata, 1,
         r"bag_mcap/metadata\.yaml: not a ROS 2 bag's metadata \(ParserError: .*\); expected a 'rosbag2_bagfile_information' mapping"),
    # Salvage.
    Case("salvage_mcap", _cut("mcap", 0.6, "--salvage"), 0, SALVAGED),
    Case("salvage_bag", _cut("ros1", 0.6, "--salvage"), 0, SALVAGED),
    Case("salvage_ros2_sqlite3", _cut("ros2-sqlite3", 0.6, "--salvage"), 0, SALVAGED),
    Case("salvage_ros2_mcap", _cut("ros2-mcap", 0.6, "--salvage"), 0, SALVAGED),
    Case("salvage_bag_bz2", _compressed_cut("bz2", 0.6, "--salvage"), 0, SALVAGED),
    Case("salvage_bag_lz4", _compressed_cut("lz4", 0.6, "--salvage"), 0, SALVAGED),
    Case("bag_lz4_cut", _compressed_cut("lz4", 0.6), 1, r"lz4\.bag: not a readable ROS 1 bag .*--salvage"),
    Case("salvage_on_intact_log", lambda b, d: estimate(b.log("ros1"), d, "--salvage"), 0, None, check=_intact),
    Case("inspect_truncated_bag", lambda b, d: ["inspect", str(truncated(b.log("ros1"), d / "cut.bag", 0.5))], 1,
         r"cut\.bag: not a readable ROS 1 bag"),
    Case("mcap_corrupt_chunk", lambda b, d: estimate(flipped(b.log("mcap"), d / "bad.mcap", 0.3), d), 1,
         r"bad\.mcap: truncated or corrupt MCAP file \((CRCValidationError|ZstdError): "),
    Case("salvage_nothing_left", _cut("mcap", 30, "--salvage"), 1, r"cut\.mcap: --salvage recovered no messages"),
    # Channels and topics.
    Case("mcap_channel_without_schema", _schemaless, 1, r"topic '/imu/data' in .*log\.mcap has no message type \(its channel has no schema\)"),
    Case("mcap_channel_empty_schema", _empty_schema, 0, None),
    Case("mcap_channel_bad_schema", _bad_schema_text, 1,
         r"log\.mcap: topic '/imu/data' does not decode as sensor_msgs/msg/Imu with the definition in the file"),
    Case("empty_topic", _empty_topic, 1, r"topic '/imu/data' has no messages"),
    Case("mapped_topic_wrong_type", _wrong_type, 1,
         r"topic '/imu/data' \(topics\.imu\) has type sensor_msgs/msg/JointState; expected sensor_msgs/msg/Imu"),
    Case("missing_topic_mcap", _from(lambda s: without(s, IMU_T)), 1,
         r"topic '/imu/data' not in log .*log\.mcap; topics: /contact/left_foot"),
    Case("missing_topic_bag", _from(lambda s: without(s, IMU_T), "log.bag"), 1,
         r"topic '/imu/data' not in log .*log\.bag; topics: /contact/left_foot"),
    Case("missing_topic_csv", _from(lambda s: without(s, IMU_T), "log.csv"), 1,
         r"topic '/imu/data' not in CSV .*log\.csv"),
    Case("missing_reference_topic_rrd", lambda base, d: estimate(written(without(list(base.streams), "/ground_truth/base_pose"), d), d, "--rrd", str(d / "x.rrd")), 1,
         r"topic '/ground_truth/base_pose' \(topics\.base_pose\) not in log .*log\.mcap"),
    # The table alone reads no ground truth: a log without it is estimated.
    Case("missing_reference_topic", _from(lambda s: without(s, "/ground_truth/base_pose")), 0, None),
    # Mapped topics the estimate can do without: they were "not in log" errors.
    Case("contact_switch_not_logged", _from(lambda s: without(s, "/contact/left_foot")), 0,
         r"^note: contact switch topic\(s\) /contact/left_foot not in the log; --contact-source switch "
         r"makes that an error$", meta=(r"contact state detected from foot kinematics",)),
    Case("config_switch_topic_typo", _robot(replace_once('"/contact/left_foot"', '"/contact/lef_foot"')), 0,
         r"^note: contact switch topic\(s\) /contact/lef_foot not in the log; did you mean "
         r"'/contact/left_foot'\?; --contact-source switch makes that an error$"),
    Case("config_topic_typo", _robot(replace_once('imu = "/imu/data"', 'imu = "/imu/dta"')), 1,
         r"^error: topic '/imu/dta' not in log .*log\.mcap; did you mean '/imu/data'\?; topics: "),
    Case("contact_switch_not_logged_strict", _from(lambda s: without(s, "/contact/left_foot"), "log.mcap", "--contact-source", "switch"), 1,
         r"topic '/contact/left_foot' \(topics\.contact_switches\.left_foot\) not in log"),
    Case("commands_not_logged_measured", _from(lambda s: without(s, CMD), "log.mcap", "--swing-acc", "measured"), 0, None),
    Case("commands_not_logged", _from(lambda s: without(s, CMD)), 1, r"topic '/joint_commands' not in log"),
    Case("joint_states_without_names", _from(lambda s: edit_stream(s, JS, names=())), 1,
         r"^error: topic '/joint_states' names no joints; cfest matches its columns to the model's "
         r"joints by the names its messages carry; model joints: \['left_hip', "),
    Case("joint_named_twice", _from(lambda s: rename_joint(s, JS, "right_knee", "left_knee")), 1,
         r"^error: topic '/joint_states' names joint 'left_knee' \(URDF name via joint_map\) twice; "
         r"log joints: \['left_hip', 'left_knee', 'right_hip', 'left_knee'\]$"),
    Case("joint_missing_in_log", _from(lambda s: drop_joint(s, JS, "right_knee")), 1,
         r"topic '/joint_states' and the model disagree on joints: model joints missing from the log: \['right_knee'\]"),
    Case("joint_missing_in_urdf", _from(lambda s: rename_joint(s, JS, "right_knee", "right_ankle")), 1,
         r"topic '/joint_states' and the model disagree on joints: .*log joints not in the model: \['right_ankle'\]"
         r".*; to leave out log joints the URDF lacks, list them in ignore_joints$"),
    Case("joint_names_namespaced", _from(lambda s: rename_joint(rename_joint(s, JS, "left_hip", "biped/left_hip"), JS, "right_knee", "biped/RIGHT_KNEE")), 1,
         r"; the names look renamed: add to \[joint_map\] in robot\.toml \"biped/left_hip\" = \"left_hip\", "
         r"\"biped/RIGHT_KNEE\" = \"right_knee\"$"),
    # Values.
    Case("nan_joint_positions", _from(lambda s: poke(s, JS, "position", _rows(0.8, 1.0), np.nan)), 0,
         r"'/joint_states': 200 rows with NaN/Inf dropped", meta=(r"NaN/Inf",), segments=2),
    Case("inf_joint_positions_short", _from(lambda s: poke(s, JS, "position", _rows(0.8, 0.805), np.inf)), 0,
         r"'/joint_states': 5 rows with NaN/Inf dropped", meta=(r"NaN/Inf",), segments=1),
    Case("nan_imu", _from(lambda s: poke(s, IMU_T, "linear_acceleration", _rows(1.0, 1.2), np.nan)), 0,
         r"'/imu/data': 200 rows with NaN/Inf dropped", meta=(r"NaN/Inf", r"segments"), segments=2),
    # An IMU without an orientation estimate that publishes zeros: was an unexpected
    # ZeroDivisionError in the quaternion interpolation.
    Case("imu_orientation_all_zero", _from(lambda s: poke(s, IMU_T, "orientation", slice(None), 0.0)), 0,
         r"'/imu/data': orientation \(0, 0, 0, 0\) in every message: taken as not logged \(REP 145",
         meta=(r"taken as not logged",)),
    Case("imu_orientation_zero_at_start", _from(lambda s: poke(s, IMU_T, "orientation", _rows(0.0, 0.002), 0.0)), 0,
         r"'/imu/data': 2 messages with orientation \(0, 0, 0, 0\) dropped$", segments=1),
    Case("inf_commands", _from(lambda s: poke(s, CMD, "position", _rows(0.5, 0.503), -np.inf)), 0,
         r"'/joint_commands': 3 rows with NaN/Inf dropped", segments=1),
    Case("extreme_joint_positions", _from(lambda s: poke(s, JS, "position", _rows(0.5, 0.51), 1e300)), 0,
         r"numerical warning\(s\), first '.*' at .*; the log may hold extreme values"),
    Case("nan_everywhere_in_joint_positions", _from(lambda s: poke(s, JS, "position", slice(None), np.nan)), 1,
         r"topic '/joint_states' has 0 usable samples of 2000 \(2000 with NaN/Inf"),
    Case("nan_everywhere_in_imu", _from(lambda s: poke(s, IMU_T, "angular_velocity", slice(None), np.nan)), 1,
         r"topic '/imu/data' \(topics\.imu\) has no finite samples: all 2000 messages hold NaN or Inf"),
    # Stamps.
    Case("joint_states_one_stamp", _from(lambda s: restamp(s, JS, lambda t: np.full_like(t, t[0]), log_time=False)), 1,
         r"topic '/joint_states' has 1 usable samples of 2000 \(0 with NaN/Inf positions, 1999 "
         r"repeating an earlier stamp\); at least 2 are needed$"),
    Case("duplicate_stamps", _from(lambda s: restamp(s, JS, lambda t: np.where(np.arange(len(t)) % 100 == 1, t - 1_000_000, t))), 0,
         r"'/joint_states': 20 duplicate stamps dropped", meta=(r"duplicate",), segments=1),
    Case("out_of_order_stamps", _from(lambda s: restamp(s, IMU_T, lambda t: np.concatenate([t[:500], t[500:510][::-1], t[510:]]), log_time=False)), 0,
         r"'/imu/data': \d+ out-of-order messages sorted", meta=(r"out-of-order",), segments=1),
    Case("clock_reset", _from(lambda s: [restamp([x], x.topic, lambda t: np.where(t >= t[0] + SECOND, t - SECOND, t), log_time=False)[0] for x in s]), 1,
         r"topic '/joint_states': its header stamps jump back 0\.999 s at message 1001 of 2000 and go on "
         r"from there: the clock was reset \(a simulation restarted\?\); .* time_source = \"log\" in robot\.toml$"),
    Case("clock_jump_forward", _from(lambda s: [restamp([x], x.topic, lambda t: np.where(t >= t[0] + SECOND, t + 30 * SECOND, t))[0] for x in s]), 0,
         r"the log splits into 2 segments", meta=(r"2 segments",), segments=2),
    Case("one_wild_stamp", _from(lambda s: restamp(s, JS, lambda t: np.where(np.arange(len(t)) == 1000, t + 3600 * SECOND, t))), 0,
         r"topic '/joint_states': 1 lone sample\(s\) dropped \(wild stamps", meta=(r"lone sample",), segments=1),
    Case("gap_all_topics", _from(lambda s: drop_rows(s, _gap(0.9, 1.2))), 0,
         r"the log splits into 2 segments at gaps", meta=(r"2 segments",), segments=2),
    Case("gap_in_imu_only", _from(lambda s: drop_rows(s, _gap(0.9, 1.2, (IMU_T,)))), 0,
         r"the log splits into 2 segments at gaps", meta=(r"2 segments",), segments=2),
    Case("imu_starts_late", _from(lambda s: drop_rows(s, _gap(0.0, 0.5, (IMU_T,)))), 1,
         r"topic '/imu/data' spans 0\.500 to 1\.999 s but the joint-state timeline spans 0\.000 to"),
    # CSV columns.
    Case("csv_missing_column", _csv("/imu/data/angular_velocity/y", lambda cells: []), 1,
         r"log\.csv: .*'/imu/data' lacks column\(s\) /imu/data/angular_velocity/y"),
    Case("csv_non_numeric_column", _csv("/joint_states/left_knee/position", lambda cells: ["abc" if c else c for c in cells]), 1,
         r"log\.csv: column '/joint_states/left_knee/position' is not numeric: line \d+ holds 'abc'; "
         r"expected a number or an empty cell$"),
    Case("csv_bad_time", _csv("__time", lambda cells: [c if i != 7 else "soon" for i, c in enumerate(cells)]), 1,
         r"log\.csv: time 'soon' \(row 8\) is not a number of seconds"),
    Case("csv_time_out_of_range", _csv("__time", lambda cells: [c if i != 7 else "17000000000.5" for i, c in enumerate(cells)]), 1,
         r"log\.csv: time '17000000000\.5' \(row 8\) is out of range; expected seconds within"),
    # Found by the fuzzer: a digit repeated in a header stamp overflowed int64 nanoseconds.
    Case("fuzz_csv_header_stamp_overflow", _csv("/imu/data/header/stamp", lambda cells: ["1" + c if c else c for c in cells]), 1,
         r"log\.csv: time '11767225600\.000000000' \(row 1\) is out of range"),
    Case("csv_without_time", _csv("__time", lambda cells: []), 1, r"log\.csv: no '__time' column"),
    # Was an unexpected KeyError from the CSV reader.
    Case("csv_column_twice", _csv_text(lambda text: _add_column(text, "/imu/data/angular_velocity/y")), 1,
         r"log\.csv: column '/imu/data/angular_velocity/y' appears 2 times in the header; "
         r"expected one column per signal$"),
    # A spreadsheet's byte-order mark had hidden the '__time' column.
    Case("csv_with_byte_order_mark", _csv_text(lambda text: "\ufeff" + text), 0, None),
    # A spreadsheet's export: the whole header was one column, printed in full.
    Case("csv_semicolon_separated", _csv_text(lambda text: text.replace(",", ";")), 1,
         r"log\.csv: the header is one column separated by ';'; cfest reads comma-separated CSV "
         r"\(PlotJuggler's export\), with a '__time' column$"),
    # Robot configs and models.
    Case("urdf_does_not_parse", _robot(lambda t: t, urdf=lambda u: u[: len(u) // 2]), 2,
         r"robot\.toml: URDF '.*planar_biped\.urdf' does not parse: not well-formed XML \(.*line \d+, column \d+\)"),
    Case("config_not_toml", _robot(replace_once('name = "planar_biped"', 'name = "planar_biped')), 2,
         r"robot\.toml: not valid TOML: .*\(at line \d+, column \d+\)"),
    Case("urdf_not_a_robot", _robot(lambda t: t, urdf=lambda u: "<sdf version='1.6'/>"), 2,
         r"robot\.toml: URDF '.*planar_biped\.urdf' does not parse: its root element is <sdf>; expected <robot>"),
    # A xacro file named as the URDF: urdfdom read '${m}' as no mass, and the estimate ran on
    # a robot of a quarter its weight.
    Case("urdf_is_xacro", _robot(lambda t: t, urdf=lambda u: re.sub(r'<mass value="[^"]+"', '<mass value="${m}"', u, count=1)), 2,
         r"robot\.toml: URDF '.*planar_biped\.urdf' is a xacro file \(its <mass> holds the expression "
         r"'\$\{m\}'\), which URDF readers skip or misread; expand it first: xacro planar_biped\.urdf > robot\.urdf$"),
    # A number urdfdom cannot read: it said so on stderr only, and left the link out of the
    # dynamics.
    Case("urdf_mass_not_a_number", _robot(lambda t: t, urdf=lambda u: re.sub(r'<mass value="(\d+)\.(\d+)"', r'<mass value="\1,\2"', u, count=1)), 2,
         r"robot\.toml: URDF '.*planar_biped\.urdf' does not parse: Inertial: mass \[20,0\] is not a float; "
         r"Could not parse inertial element for Link \[body\]$"),
    Case("config_typo_key", _robot(replace_once("joint_states =", "joint_state =")), 2,
         r"robot\.toml: missing required key 'topics\.joint_states'; found unknown key 'topics\.joint_state', a typo\?"),
    Case("config_typo_table", _robot(replace_once("[windows]", "[window]")), 2,
         r"robot\.toml: unknown key 'window'; did you mean 'windows'\?"),
    Case("config_wrong_type", _robot(lambda t: t + "max_gap_s = \"fast\"\n"), 2,
         r"robot\.toml: key 'windows\.max_gap_s' must be float, found str 'fast'"),
    Case("config_nan_value", _robot(lambda t: t + "max_gap_s = nan\n"), 2,
         r"robot\.toml: key 'windows\.max_gap_s' must be a finite number, found nan"),
    # Found by the fuzzer: an infinite max_gap_s overflowed the gap test in align.
    Case("fuzz_config_inf_max_gap", _robot(lambda t: t + "max_gap_s = inf\n"), 2,
         r"robot\.toml: key 'windows\.max_gap_s' must be a finite number, found inf"),
    Case("config_out_of_range", _robot(lambda t: t + "max_gap_s = -0.1\n"), 2,
         r"robot\.toml: key 'windows\.max_gap_s' must be > 0 and <= 86400, found -0\.1"),
    Case("config_huge_encoder_bits", _robot(replace_once("encoder_bits = 17", "encoder_bits = 4611686018427387904")), 2,
         r"robot\.toml: key 'filter\.encoder_bits' must be >= 1 and <= 64, found 4611686018427387904"),
    Case("config_bad_sensor_sign", _robot(replace_once('frame = "world"\n', 'frame = "world"\nsign = 0.5\n')), 2,
         r"robot\.toml: key 'force_sensors\[0\]\.sign' must be 1 or -1, found 0\.5"),
    # Found by the fuzzer: an empty topic name passed the parser and broke align.
    Case("fuzz_config_empty_topic", _robot(replace_once('imu = "/imu/data"', 'imu = ""')), 2,
         r"robot\.toml: key 'topics\.imu' must name a topic, found ''; leave the key out to map no topic"),
    Case("config_wrong_choice", _robot(replace_once('kind = "planar"', 'kind = "planer"')), 2,
         r"robot\.toml: key 'base\.kind' must be one of free_flyer, planar, found 'planer'; did you mean 'planar'\?"),
    Case("config_missing_key", _robot(replace_once('joint_states = "/joint_states"\n', "")), 2,
         r"robot\.toml: missing required key 'topics\.joint_states'$"),
    Case("config_missing_urdf", _robot(replace_once('urdf = "planar_biped.urdf"', 'urdf = "nope.urdf"')), 2,
         r"robot\.toml: key 'urdf' names '.*nope\.urdf', which does not exist"),
    Case("config_frame_not_in_urdf", _robot(replace_once('frame = "left_foot"', 'frame = "left_toe"')), 1,
         r"contact 'left_foot': frame 'left_toe' is not in the URDF; did you mean '.*'\?; URDF frames: world, "),
    Case("config_folder_of_configs", lambda b, d: estimate(b.log("mcap"), d, robot=ROBOT.parent), 2,
         r"robot config '.*robots/robot\.toml' does not exist; expected a robot\.toml file; "
         r"configs in '.*robots': .*robots/planar_biped, .*robots/solo12$"),
    Case("config_is_the_urdf", lambda b, d: estimate(b.log("mcap"), d, robot=ROBOT / "planar_biped.urdf"), 2,
         r"'.*planar_biped\.urdf' is a robot description, not a cfest config; pass the robot\.toml "
         r"\(or its folder\) whose 'urdf' key names it$"),
    Case("config_is_a_log", lambda b, d: estimate(b.log("mcap"), d, robot=b.log("mcap")), 2,
         r"'.*\.mcap' is a log, not a cfest config; --robot takes a robot\.toml$"),
    Case("config_absent", lambda b, d: estimate(b.log("mcap"), d, robot=d / "nowhere"), 2,
         r"robot config '.*nowhere' does not exist; expected a robot\.toml file"),
    # Outputs and options.
    Case("output_exists", _existing, 2, r"output '.*out\.parquet' exists; pass --force to overwrite it",
         check=_untouched),
    Case("output_folder_missing", lambda b, d: estimate(b.log("mcap"), d / "no" / "such"), 2,
         r"cannot write '.*no/such/out\.parquet': folder '.*no/such' does not exist"),
    Case("output_is_a_directory", _output_directory, 2,
         r"output '.*out\.parquet' is a directory; cfest writes a file there and replaces only a file",
         check=_directory_kept),
    Case("bag_over_a_folder", _bag_over_a_folder, 2,
         r"output '.*data' is a folder that is not a ROS 2 bag \(no metadata\.yaml\); "
         r"cfest replaces only a bag or an empty folder with a bag$",
         check=_folder_kept),
    Case("output_unknown_suffix", lambda b, d: ["estimate", str(b.log("mcap")), "-r", str(ROBOT), "-o", str(d / "out.txt")], 2,
         r"output '.*out\.txt': unknown table suffix '\.txt'; expected \.parquet or \.csv"),
    Case("empty_time_range", lambda b, d: estimate(b.log("mcap"), d, "--start", "5", "--end", "6"), 2,
         r"time range \[5\.0, 6\.0\] s holds 0 samples; the log spans 0 to 1\.999 s"),
    Case("time_range_from_past_the_end", lambda b, d: estimate(b.log("mcap"), d, "--start", "5"), 2,
         r"time range \[5\.0, end\] s holds 0 samples; the log spans 0 to 1\.999 s$"),
    Case("time_range_past_both_ends", lambda b, d: estimate(b.log("mcap"), d, "--start", "-5", "--end", "100"), 0,
         r"--end 100 s is past the log's end \(1\.999 s\): the estimate ends there$",
         meta=(r"^--start -5 s is before the log's start \(0 s\): the estimate starts there$",), segments=1),
    Case("time_range_reversed", lambda b, d: estimate(b.log("mcap"), d, "--start", "1.5", "--end", "0.5"), 2,
         r"--start 1\.5 s is not before --end 0\.5 s$"),
    Case("contacts_unknown", lambda b, d: estimate(b.log("mcap"), d, "--contacts", "left_foot,rigth_foot"), 2,
         r"--contacts: 'rigth_foot' is not a contact; did you mean 'right_foot'\?; contacts: left_foot, right_foot$"),
    Case("contacts_twice", lambda b, d: estimate(b.log("mcap"), d, "--contacts", "left_foot,left_foot"), 2,
         r"--contacts: 'left_foot' is given twice$"),
    Case("time_range_not_finite", lambda b, d: estimate(b.log("mcap"), d, "--end", "nan"), 2,
         r"--end nan: expected a finite time in seconds from the log's start$"),
    Case("bad_option_value", lambda b, d: estimate(b.log("mcap"), d, "--method", "pepper"), 2,
         r"--method must be one of paper, torque, momentum, found 'pepper'; did you mean 'paper'\?"),
]
# fmt: on


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Base:
    """The 2 s simulated log in every format."""
    return make_base(tmp_path_factory.mktemp("base"))


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, list[str]]:
    """Run the command line in-process; the exit code and the stderr lines."""
    code = main(argv)
    return code, capsys.readouterr().err.splitlines()


def leftovers(folder: Path) -> list[str]:
    """Temporary files an interrupted write would leave in a folder."""
    return sorted(p.name for p in folder.rglob(".*") if re.search(r"\.(tmp|partial|old)$", p.name))


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_bad_input(
    case: Case, base: Base, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each malformed input gets its exact exit code and one clear error line, or recovers with a note."""
    argv = case.build(base, tmp_path)
    capsys.readouterr()
    code, err = run(argv, capsys)
    text = "\n".join(err)
    assert "Traceback" not in text
    assert code == case.code, text
    output = tmp_path / OUT
    if case.code:
        assert len(err) == 1 and err[0].startswith("error: "), err
        assert re.search(case.pattern, err[0]), err[0]
        assert "unexpected" not in err[0]
        if case.check is None:
            assert not output.exists()
    else:
        assert all(line.startswith("note: ") for line in err), err
        assert case.pattern is None or any(re.search(case.pattern, line) for line in err), err
        meta = read_table_metadata(output)
        for pattern in case.meta:
            assert any(re.search(pattern, n) for n in meta["notes"]), meta["notes"]
        if case.segments is not None:
            assert len(meta["segments"]) == case.segments, meta["segments"]
    if case.check is not None:
        case.check(tmp_path)
    assert leftovers(tmp_path) == []


CONSOLE_CASES = (
    "zero_byte_mcap", "bag_cut_half", "urdf_does_not_parse", "output_exists", "salvage_bag",
)  # fmt: skip


def test_console_script_behaves_the_same(base: Base, tmp_path: Path) -> None:
    """The installed ``cfest`` script gives the same exit codes and stderr lines as in-process runs."""
    script = Path(sys.executable).with_name("cfest")
    env = {**os.environ, "COLUMNS": "80"}
    env.pop("CFEST_DEBUG", None)
    runs = []
    for case in (c for c in CASES if c.name in CONSOLE_CASES):
        folder = tmp_path / case.name
        folder.mkdir()
        argv = case.build(base, folder)
        pipe = subprocess.PIPE
        runs.append(
            (
                case,
                folder,
                subprocess.Popen(
                    [str(script), *argv], stdout=pipe, stderr=pipe, text=True, env=env
                ),
            )
        )
    assert len(runs) == len(CONSOLE_CASES)
    for case, folder, proc in runs:
        _, err = proc.communicate(timeout=300)
        lines = err.splitlines()
        assert "Traceback" not in err
        assert proc.returncode == case.code, (case.name, err)
        if case.code:
            assert len(lines) == 1 and re.search(case.pattern, lines[0]), (case.name, lines)
        else:
            assert lines and all(line.startswith("note: ") for line in lines), (case.name, lines)
            assert case.pattern is None or any(re.search(case.pattern, line) for line in lines)
        if case.check is not None:
            case.check(folder)
        assert leftovers(folder) == []


PREFIXES = [
    (fmt, keep)
    for fmt in ("mcap", "ros1", "ros1-bz2", "ros2-sqlite3", "ros2-mcap")
    for keep in (0.07, 0.5, 0.93)
    if (fmt, keep) != ("ros1-bz2", 0.07)  # a bz2 chunk yields nothing before its first 900 kB block
]


@pytest.mark.parametrize(("fmt", "keep"), PREFIXES)
def test_salvage_recovers_an_exact_prefix(
    base: Base, tmp_path: Path, fmt: str, keep: float
) -> None:
    """A salvaged log holds, per topic, exactly the first messages of the original, most of them."""
    if fmt.startswith("ros2"):
        cut = truncated_bag(base, fmt, tmp_path, keep)
    else:
        src = base.log("ros1")
        if fmt == "ros1-bz2":
            src = recompressed_bag(src, tmp_path / "bz2.bag", "bz2")
        src = base.log("mcap") if fmt == "mcap" else src
        cut = truncated(src, tmp_path / f"cut{src.suffix}", keep)
    log = read_log(cut, salvage=True)
    assert log.salvaged is not None
    counts = []
    for original in base.streams:
        got = log.streams[original.topic]
        n = len(got)
        counts.append(n)
        assert np.array_equal(got.log_time_ns, original.log_time_ns[:n])
        for name, values in original.fields.items():
            assert np.array_equal(got.fields[name], values[:n], equal_nan=True), (
                original.topic,
                name,
            )
    # What is lost beyond the cut: the end of a compressed block, a page, a record.
    assert min(counts) >= 0.5 * keep * len(base.streams[0]), counts
