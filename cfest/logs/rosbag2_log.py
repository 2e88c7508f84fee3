"""ROS 2 bags (a directory with ``metadata.yaml``), sqlite3 or mcap storage.

Read through rosbags (a bag of one MCAP file, uncompressed by rosbag2, is read
as that file by `cfest.logs.formats.read_log`); types come from the definitions
stored in the bag (mcap schemas, or the sqlite3 ``message_definitions`` table of recent bags),
else from rosbags' built-in ROS 2 Humble definitions. A bag whose storage files
are cut short is read as far as they go on request (salvage). Written with rosbags
(bag version 9), CDR messages; the bag directory appears atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path, PurePath

from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from ruamel.yaml import YAML

from cfest.errors import CfestError, LogFormatError, OutputError
from cfest.logs.atomic import atomic_output
from cfest.logs.encode import encode_stream, write_in_order
from cfest.logs.ros2_salvage import salvage_ros2
from cfest.logs.scan import Scan, scan_rosbags
from cfest.logs.typestores import builtin_typestore
from cfest.signals import Stream

STORAGES = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}


def storage_of(path: Path) -> str:
    """The storage plugin a ROS 2 bag directory names in its metadata.yaml."""
    return bag_files(path)[0]


def bag_files(path: Path) -> tuple[str, list[Path]]:
    """The storage plugin and the storage files a ROS 2 bag's metadata.yaml names.

    Raises:
        LogFormatError: metadata.yaml cannot be read or is not a bag's metadata.
    """
    storage, files, _ = bag_layout(path)
    return storage, files


def bag_layout(path: Path) -> tuple[str, list[Path], str]:
    """`bag_files`, and the bag's compression mode (``""``, ``file`` or ``message``).

    Raises:
        LogFormatError: metadata.yaml cannot be read or is not a bag's metadata.
    """
    source = path / "metadata.yaml"
    try:
        data = YAML(typ="safe").load(source.read_text(encoding="utf-8"))
        info = data["rosbag2_bagfile_information"]
        storage = str(info.get("storage_identifier") or "sqlite3")
        files = [path / PurePath(str(p)).name for p in info["relative_file_paths"]]
        compression = str(info.get("compression_mode") or "").lower()
    except (OSError, UnicodeDecodeError) as err:
        raise LogFormatError(f"{path}: cannot read metadata.yaml: {err}") from err
    except Exception as err:  # ruamel YAMLError, or a document of another shape
        raise LogFormatError(
            f"{source}: not a ROS 2 bag's metadata ({type(err).__name__}: {err}); expected a "
            "'rosbag2_bagfile_information' mapping with 'relative_file_paths'"
        ) from err
    return storage, files, compression


def scan_ros2(
    path: Path, requested: Sequence[str] | None, *, salvage: bool = False, times_only: bool = False
) -> Scan:
    """Read a ROS 2 bag's topics and the raw messages of the ones to decode.

    Args:
        path: The bag directory.
        requested: Topics to decode, or None for every supported one.
        salvage: For storage files cut short or damaged, keep the messages
            before the damage (`cfest.logs.ros2_salvage`).
        times_only: Keep only the log times of every topic.

    Raises:
        LogFormatError: The bag is incomplete, truncated or corrupt (and
            `salvage` is off, or nothing is readable).
        TopicNotFound: A requested topic is absent.
    """
    storage, files = bag_files(path)
    missing = [f.name for f in files if not f.is_file()]
    if missing:
        found = ", ".join(sorted(p.name for p in path.iterdir())) or "nothing"
        raise LogFormatError(
            f"{path}: metadata.yaml lists storage files that are missing: {', '.join(missing)}; "
            f"found: {found}"
        )
    try:
        with Reader(path) as reader:
            return scan_rosbags(
                reader,
                f"ros2-{storage}",
                requested,
                encoding="cdr",
                source=str(path),
                times_only=times_only,
            )
    except CfestError:
        raise
    except Exception as err:  # rosbags ReaderError, apsw and OS errors on a bad bag
        if salvage:
            return salvage_ros2(path, storage, files, requested, times_only=times_only)
        raise LogFormatError(
            f"{path}: not a readable ROS 2 bag ({type(err).__name__}: {err}); expected "
            "metadata.yaml and its complete storage files (.db3 or .mcap); --salvage reads "
            "the messages before the damage"
        ) from err


def write_ros2(
    path: Path, streams: Sequence[Stream], *, storage: str = "mcap", overwrite: bool = False
) -> None:
    """Write streams as a ROS 2 bag directory, messages in log-time order.

    Args:
        path: The bag directory to create.
        streams: The streams to write.
        storage: ``mcap`` or ``sqlite3``.
        overwrite: Replace an existing directory.

    Raises:
        OutputError: Unknown storage, the path exists (without `overwrite`), or
            it cannot be written.
    """
    if storage not in STORAGES:
        raise OutputError(
            f"unknown ROS 2 bag storage '{storage}'; expected one of: {', '.join(STORAGES)}"
        )
    encoded = [encode_stream(s, "cdr") for s in streams]
    store = builtin_typestore(False)
    with atomic_output(path, overwrite=overwrite, keep_name=True) as tmp:
        try:
            with Writer(
                tmp, version=Writer.VERSION_LATEST, storage_plugin=STORAGES[storage]
            ) as writer:
                write_in_order(writer, streams, encoded, store)
        except Exception as err:  # rosbags WriterError, OS errors
            raise OutputError(f"cannot write ROS 2 bag '{path}': {err}") from err
