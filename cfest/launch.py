"""The ``cfest`` command's start: huge pages for the arrays of a long log, then `cfest.cli`.

An estimate fills hundreds of megabytes of fresh arrays, and the kernel maps
each 4 kB page of them at its first write: some 250 000 page faults for a
10-minute log, about a quarter of the command's time spent in the kernel.
Where transparent huge pages are in ``madvise`` mode (a common default),
glibc's ``glibc.malloc.hugetlb=1`` tunable has malloc ask for 2 MB pages for
its heap and its mapped blocks, which numba's and pyarrow's buffers come from
as much as numpy's (numpy advises only its own). glibc reads tunables only as
a process starts, so for the commands that read logs `entry` adds the tunable
to ``GLIBC_TUNABLES`` and runs the same command line again in this process
(``execv``: same process id, arguments and streams).

It does so only on Linux with glibc 2.35 or later, with huge pages in
``madvise`` mode, and when ``GLIBC_TUNABLES`` does not set the tunable
already: ``GLIBC_TUNABLES=glibc.malloc.hugetlb=0`` keeps it off. If the new
start fails, the command runs as it is.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence

TUNABLE = "glibc.malloc.hugetlb"
LOG_COMMANDS = frozenset({"estimate", "score"})  # the commands that fill large arrays
THP_MODE = "/sys/kernel/mm/transparent_hugepage/enabled"


def entry() -> None:
    """The ``cfest`` command: started again with huge pages where that helps, then `cfest.cli`."""
    if wants_huge_pages(sys.argv[1:], os.environ):
        os.environ["GLIBC_TUNABLES"] = with_tunable(os.environ.get("GLIBC_TUNABLES", ""))
        try:
            os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])
        except OSError:
            pass  # run here, as the command would without huge pages
    from cfest.cli import entry as run

    run()


def wants_huge_pages(args: Sequence[str], environ: Mapping[str, str]) -> bool:
    """Whether the command line `args` should start again with glibc's huge-page tunable."""
    command = next((a for a in args if not a.startswith("-")), None)
    if command not in LOG_COMMANDS or TUNABLE in environ.get("GLIBC_TUNABLES", ""):
        return False
    if not sys.platform.startswith("linux") or not sys.executable:
        return False
    return glibc_version() >= (2, 35) and huge_pages_advised()


def with_tunable(tunables: str) -> str:
    """``GLIBC_TUNABLES`` with the huge-page tunable on, beside those already set."""
    return ":".join([*filter(None, tunables.split(":")), f"{TUNABLE}=1"])


def glibc_version() -> tuple[int, ...]:
    """The running glibc's version, or () where there is none (musl, macOS)."""
    try:
        name, version = (os.confstr("CS_GNU_LIBC_VERSION") or "").split()
        return tuple(int(part) for part in version.split(".")[:2]) if name == "glibc" else ()
    except (ValueError, OSError):
        return ()


def huge_pages_advised(path: str = THP_MODE) -> bool:
    """Whether transparent huge pages are given where a program asks (``[madvise]``)."""
    try:
        with open(path) as f:
            return "[madvise]" in f.read()
    except OSError:
        return False
