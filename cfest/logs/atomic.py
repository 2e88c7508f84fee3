"""Atomic outputs: write beside the target under a temporary name, then rename.

A failed write (an exception anywhere inside the ``with`` block) removes the
temporary file or directory and leaves the target as it was. An existing
target is refused unless ``overwrite`` is set; then it is replaced only once
the new output is complete, and only by one of its kind (a file by a file, a
directory by a directory; a ROS 2 bag replaces only a bag or an empty folder).
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from cfest.errors import OutputError


def check_target(target: Path, overwrite: bool, folder: bool = False) -> None:
    """Refuse an existing target unless `overwrite` is set.

    A folder output (`folder`: a ROS 2 bag) replaces only a ROS 2 bag (a folder
    with ``metadata.yaml``) or an empty folder, even with `overwrite`: never a
    folder of other files, such as the one a mistyped ``-o`` names.

    Raises:
        OutputError: The target exists and `overwrite` is False, or it is a folder
            that a bag may not replace.
    """
    if (target.exists() or target.is_symlink()) and not overwrite:
        raise OutputError(f"output '{target}' exists; pass --force to overwrite it")
    if folder and target.is_dir() and not target.is_symlink():
        if not (target / "metadata.yaml").is_file() and any(target.iterdir()):
            raise OutputError(
                f"output '{target}' is a folder that is not a ROS 2 bag (no metadata.yaml); "
                "cfest replaces only a bag or an empty folder with a bag"
            )


@contextmanager
def atomic_output(
    target: str | Path, *, overwrite: bool = False, keep_name: bool = False
) -> Iterator[Path]:
    """Yield a temporary path beside `target`; rename it to `target` on success.

    The caller creates a file or a directory at the yielded path (which does
    not exist yet). With `keep_name`, the yielded path has the target's own
    name, inside a temporary folder (for writers that name inner files after
    their directory, as ROS 2 bags do).

    Raises:
        OutputError: The target exists (without `overwrite`), its folder cannot
            be created, or the rename fails.
    """
    target = Path(target)
    check_target(target, overwrite, folder=keep_name)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create the folder of '{target}': {err}") from err
    tmp = target.parent / f".{target.name}.{uuid.uuid4().hex[:8]}.partial"
    inner = tmp / target.name if keep_name else tmp
    try:
        if keep_name:
            tmp.mkdir()
        yield inner
        if not inner.exists():
            raise OutputError(f"nothing was written for '{target}'")
        _replace(inner, target)
    except BaseException:
        _remove(tmp)
        raise
    _remove(tmp)


def _replace(tmp: Path, target: Path) -> None:
    if target.exists() and target.is_dir() != tmp.is_dir():
        kinds = ("a directory", "a file")
        found, new = kinds[not target.is_dir()], kinds[not tmp.is_dir()]
        raise OutputError(
            f"output '{target}' is {found}; cfest writes {new} there and replaces only {new}"
        )
    backup = None
    try:
        if target.exists() or target.is_symlink():
            backup = target.parent / f".{target.name}.{uuid.uuid4().hex[:8]}.old"
            os.replace(target, backup)
        os.replace(tmp, target)
    except OSError as err:
        if backup is not None and not target.exists():
            os.replace(backup, target)
        raise OutputError(f"cannot move the output into place at '{target}': {err}") from err
    if backup is not None:
        _remove(backup)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    elif path.exists() or path.is_symlink():
        path.unlink(missing_ok=True)
