"""`read_log` and `write_log`: the format is chosen by the path, never by a flag.

==================================  ==============================================
path                                format
==================================  ==============================================
``*.mcap`` file                     standalone MCAP (ROS 1 or ROS 2 channels)
``*.bag`` file                      ROS 1 bag
directory with ``metadata.yaml``    ROS 2 bag, sqlite3 or mcap storage (a ``.db3``
                                    file inside one reads the whole bag)
``*.csv`` file                      wide CSV (`cfest.logs.csv_log`)
==================================  ==============================================

Writing uses the same table; a path without a suffix (or ending in ``/``) is
a ROS 2 bag directory, whose storage is the ``storage`` argument (``mcap`` by
default, or ``sqlite3``). Every write is atomic and refuses an existing path
unless ``overwrite=True``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

from cfest.errors import CfestError, LogFormatError, OutputError
from cfest.logs.mcap_direct import read_mcap, read_mcap_direct
from cfest.logs.mcap_log import scan_mcap, write_mcap
from cfest.logs.messages import decode_stream
from cfest.logs.records import RawLog, TopicRequest
from cfest.logs.scan import Scan
from cfest.signals import Stream

# The CSV and bag modules (pyarrow's CSV reader, rosbags' readers) are imported
# where a log of their kind is met, so that reading MCAP does not pay for them.

SUPPORTED = (
    ".mcap (MCAP), .bag (ROS 1), a ROS 2 bag directory (metadata.yaml; sqlite3 or mcap storage), "
    ".csv (wide CSV)"
)
_EXPECTED = {"mcap": "an MCAP file", "ros1": "a ROS 1 bag", "csv": "a CSV log"}


def log_kind(path: Path) -> tuple[str, Path]:
    """The reader for a path (``mcap``, ``ros1``, ``ros2``, ``csv``) and the path to read.

    A ROS 2 bag's metadata.yaml or .db3 file stands for its directory.

    Raises:
        LogFormatError: The path does not exist, is an empty file, a directory
            without metadata.yaml, or has an unknown suffix.
    """
    if not path.exists():
        raise LogFormatError(
            f"log '{path}' does not exist; expected a file or a ROS 2 bag directory"
        )
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "ros2", path
        found = ", ".join(sorted(p.name for p in path.iterdir())[:10]) or "nothing"
        raise LogFormatError(
            f"{path}: directory without metadata.yaml; expected a ROS 2 bag directory "
            f"(metadata.yaml with .db3 or .mcap files); found: {found}"
        )
    bag = bag_of(path)
    if bag != path:
        return "ros2", bag
    suffix = path.suffix.lower()
    kinds = {".mcap": "mcap", ".bag": "ros1", ".csv": "csv"}
    if suffix not in kinds:
        raise LogFormatError(
            f"{path}: unknown log format '{suffix or '(no suffix)'}'; supported: {SUPPORTED}"
        )
    if path.stat().st_size == 0:
        raise LogFormatError(f"{path}: empty file (0 bytes); expected {_EXPECTED[kinds[suffix]]}")
    return kinds[suffix], path


def bag_of(path: Path) -> Path:
    """The ROS 2 bag directory a bag's metadata.yaml or .db3 file stands for, else `path`."""
    in_bag = path.suffix.lower() == ".db3" and (path.parent / "metadata.yaml").is_file()
    return path.parent if path.name == "metadata.yaml" or in_bag else path


def scan_log(
    path: str | Path,
    topics: Iterable[str] | None = None,
    *,
    salvage: bool = False,
    times_only: bool = False,
) -> Scan:
    """One pass over a binary log (MCAP or bag) without decoding; see `read_log`."""
    kind, target = log_kind(Path(path))
    requested = topics if isinstance(topics, TopicRequest) or topics is None else list(topics)
    if kind == "mcap":
        scanner = scan_mcap
    elif kind == "ros1":
        from cfest.logs.rosbag1_log import scan_ros1 as scanner
    elif kind == "ros2":
        from cfest.logs.rosbag2_log import scan_ros2 as scanner
    else:
        raise LogFormatError(f"{path}: a {kind} log has no raw messages to scan")
    return scanner(target, requested, salvage=salvage, times_only=times_only)


def read_log(
    path: str | Path,
    topics: Iterable[str] | None = None,
    *,
    optional: Iterable[str] = (),
    salvage: bool = False,
) -> RawLog:
    """Read a log and decode its topics into streams.

    Args:
        path: An MCAP file, a ROS 1 bag, a ROS 2 bag directory or a CSV file.
        topics: Topics to decode (a string: one topic); None decodes every
            topic of a supported type.
        optional: More topics to decode when the log has them (with `topics`).
        salvage: For a truncated MCAP file, keep the messages before the damage
            (`RawLog.salvaged` says what was recovered) instead of failing.

    Raises:
        LogFormatError: The file is missing, empty, truncated, corrupt or of an
            unknown format.
        TopicNotFound: A requested topic is absent (the message lists those present).
        DataError: A requested topic cannot be decoded.
    """
    kind, target = log_kind(Path(path))
    topics, optional = ([t] if isinstance(t, str) else t for t in (topics, optional))
    requested = None if topics is None else TopicRequest(list(topics), list(optional))
    if kind == "csv":
        from cfest.logs.csv_log import read_csv_log

        return read_csv_log(target, requested)
    if kind == "mcap":
        scan, streams = read_mcap(target, requested, salvage=salvage)
        return RawLog(target, scan.format, scan.topics, streams, scan.salvaged)
    if kind == "ros2":
        direct = _read_mcap_bag(target, requested)
        if direct is not None:
            return direct
    scan = scan_log(target, requested, salvage=salvage)
    streams = {topic: decode_stream(raw) for topic, raw in scan.raws.items()}
    return RawLog(target, scan.format, scan.topics, streams, scan.salvaged)


def _read_mcap_bag(bag: Path, requested: Sequence[str] | None) -> RawLog | None:
    """A ROS 2 bag stored in one intact, indexed MCAP file, read as that file
    (`cfest.logs.mcap_direct`); None for any other bag, and for any problem, which
    rosbags then reads and reports in the bag's own terms."""
    from cfest.logs.rosbag2_log import bag_layout

    try:
        storage, files, compression = bag_layout(bag)
        if storage != "mcap" or len(files) != 1 or files[0].suffix != ".mcap":
            return None  # another storage, or several files
        if compression not in ("", "none"):
            return None  # messages, or the file, compressed by rosbag2
        direct = read_mcap_direct(files[0], requested)
    except (CfestError, OSError):
        return None
    if direct is None:
        return None
    scan, streams = direct
    return RawLog(bag, "ros2-mcap", scan.topics, streams)


def names_a_bag_folder(path: str | Path) -> bool:
    """Whether `write_log` writes a ROS 2 bag folder at `path`: no suffix, or a trailing slash."""
    return str(path).endswith(("/", "\\")) or not Path(path).suffix


def write_log(
    path: str | Path,
    streams: Sequence[Stream],
    *,
    storage: str = "mcap",
    overwrite: bool = False,
) -> None:
    """Write streams in the format the path names (table in the module docstring).

    Args:
        path: ``.mcap``, ``.bag`` or ``.csv`` file, or a suffix-less ROS 2 bag directory.
        streams: One stream per topic.
        storage: Storage of a ROS 2 bag: ``mcap`` or ``sqlite3``.
        overwrite: Replace an existing file or bag.

    Raises:
        OutputError: Unknown suffix, the path exists (without `overwrite`), two
            streams share a topic, or the output cannot be written.
    """
    target = Path(path)
    topics = [s.topic for s in streams]
    if len(set(topics)) != len(topics):
        dupes = sorted({t for t in topics if topics.count(t) > 1})
        raise OutputError(f"streams share topics {dupes}; one stream per topic")
    suffix = target.suffix.lower()
    if names_a_bag_folder(path):
        from cfest.logs.rosbag2_log import write_ros2

        write_ros2(target, streams, storage=storage, overwrite=overwrite)
    elif suffix == ".mcap":
        write_mcap(target, streams, overwrite=overwrite)
    elif suffix == ".bag":
        from cfest.logs.rosbag1_log import write_ros1

        write_ros1(target, streams, overwrite=overwrite)
    elif suffix == ".csv":
        from cfest.logs.csv_log import write_csv_log

        write_csv_log(target, streams, overwrite=overwrite)
    else:
        raise OutputError(
            f"{path}: unknown output format '{suffix}'; supported: .mcap, .bag, .csv, "
            "or a path without suffix for a ROS 2 bag directory (storage='mcap' or 'sqlite3')"
        )
