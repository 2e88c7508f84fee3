"""ROS 1 bag files (``.bag``): read through numpy or rosbags, write ROS 1 serialized messages.

An intact, indexed bag is read chunk by chunk with numpy (`cfest.logs.ros1_direct`);
any other through rosbags.

Types come from the message definitions stored in the bag's connection
records, so a bag decodes with the definitions it was recorded with. A bag
without a readable index is read record by record on request (salvage). Writing
uses rosbags' ROS 1 Noetic definitions, uncompressed chunks; output is atomic.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from rosbags.rosbag1 import Reader, Writer

from cfest.errors import CfestError, LogFormatError, OutputError
from cfest.logs.atomic import atomic_output
from cfest.logs.encode import encode_stream, write_in_order
from cfest.logs.ros1_direct import scan_ros1_direct
from cfest.logs.ros1_salvage import check_magic, salvage_ros1
from cfest.logs.scan import Scan, scan_rosbags
from cfest.logs.typestores import builtin_typestore
from cfest.signals import Stream


def scan_ros1(
    path: Path, requested: Sequence[str] | None, *, salvage: bool = False, times_only: bool = False
) -> Scan:
    """Read a ROS 1 bag's topics and the raw messages of the ones to decode.

    Args:
        path: The ``.bag`` file.
        requested: Topics to decode, or None for every supported one.
        salvage: For a bag without a readable index (cut short, damaged), keep
            the messages before the damage (`cfest.logs.ros1_salvage`).
        times_only: Keep only the log times of every topic.

    Raises:
        LogFormatError: The file is not a ROS 1 bag, or is truncated or corrupt
            (and `salvage` is off, or nothing is readable).
        TopicNotFound: A requested topic is absent.
    """
    check_magic(path)
    direct = scan_ros1_direct(path, requested, times_only=times_only)
    if direct is not None:
        return direct
    try:
        with Reader(path) as reader:
            return scan_rosbags(
                reader, "ros1", requested, encoding="ros1", source=str(path), times_only=times_only
            )
    except CfestError:
        raise
    except Exception as err:  # rosbags ReaderError, struct and OS errors on a bad file
        if salvage:
            return salvage_ros1(path, requested, times_only=times_only)
        raise LogFormatError(
            f"{path}: not a readable ROS 1 bag ({type(err).__name__}: {err}); "
            "expected a complete, indexed ROS 1 bag (v2.0); --salvage reads the messages "
            "before the damage"
        ) from err


def write_ros1(path: Path, streams: Sequence[Stream], *, overwrite: bool = False) -> None:
    """Write streams as a ROS 1 bag, messages in log-time order.

    Raises:
        OutputError: The path exists (without `overwrite`) or cannot be written.
    """
    encoded = [encode_stream(s, "ros1") for s in streams]
    store = builtin_typestore(True)
    with atomic_output(path, overwrite=overwrite) as tmp:
        try:
            with Writer(tmp) as writer:
                write_in_order(writer, streams, encoded, store)
        except Exception as err:  # rosbags WriterError, OS errors
            raise OutputError(f"cannot write ROS 1 bag '{path}': {err}") from err
