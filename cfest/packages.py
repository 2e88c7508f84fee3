"""``package://NAME/path`` URLs, resolved where ROS and pip install robot description packages.

A robot's URDF usually lives in a description package, and a ROS workspace
refers to it as ``package://my_robot_description/urdf/my_robot.urdf``. A
robot.toml may name its URDF that way. `package_file` looks for the package:

1. in ``ROS_PACKAGE_PATH`` (ROS 1): each entry is a folder holding packages,
   searched below for a folder named NAME with a ``package.xml``;
2. in ``AMENT_PREFIX_PATH`` (ROS 2): ``<prefix>/share/NAME``;
3. in this Python's installation: ``<prefix>/share/NAME`` (conda, robotpkg), and
   ``cmeel.prefix/share/NAME`` in each ``sys.path`` folder (robot packages built
   for pip with cmeel, such as ``example-robot-data``).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

SCHEME = "package://"


def is_package_url(text: str) -> bool:
    """Whether `text` is a ``package://`` URL."""
    return text.startswith(SCHEME)


def package_file(url: str) -> tuple[Path | None, list[Path]]:
    """The file a ``package://NAME/path`` URL names, or None, and the places looked in.

    Raises:
        ValueError: The URL names no package or no file in it.
    """
    name, _, inside = url[len(SCHEME) :].partition("/")
    if not name or not inside:
        raise ValueError(f"expected package://NAME/path/in/package, found {url!r}")
    looked = []
    for folder in _package_folders(name):
        looked.append(folder)
        if folder.is_dir():
            return folder / inside, looked
    return None, looked


def _package_folders(name: str) -> list[Path]:
    """Where package NAME may be, in search order (existing or not)."""
    found = [_in_ros_package_path(entry, name) for entry in _env_paths("ROS_PACKAGE_PATH")]
    folders = [f for f in found if f is not None]
    folders += [prefix / "share" / name for prefix in _env_paths("AMENT_PREFIX_PATH")]
    folders.append(Path(sys.prefix) / "share" / name)
    folders += [Path(p) / "cmeel.prefix" / "share" / name for p in sys.path if p]
    return list(dict.fromkeys(folders))


def _env_paths(variable: str) -> list[Path]:
    return [Path(p) for p in os.environ.get(variable, "").split(os.pathsep) if p]


def _in_ros_package_path(root: Path, name: str) -> Path | None:
    """The package folder NAME below `root` (packages do not nest), else None."""
    if not root.is_dir():
        return None
    for folder, subfolders, files in os.walk(root):
        if "package.xml" in files:
            if Path(folder).name == name:
                return Path(folder)
            subfolders.clear()  # a package holds no other packages
        subfolders[:] = [s for s in subfolders if not s.startswith(".")]
    return None
