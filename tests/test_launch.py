"""The command's start: when it runs itself again with glibc's huge-page tunable."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

import cfest.launch as launch


@pytest.fixture
def capable(monkeypatch: pytest.MonkeyPatch) -> None:
    """A machine where the tunable would help: glibc 2.36, huge pages in madvise mode."""
    monkeypatch.setattr(launch, "glibc_version", lambda: (2, 36))
    monkeypatch.setattr(launch, "huge_pages_advised", lambda: True)
    monkeypatch.setattr(sys, "platform", "linux")


@pytest.mark.parametrize(
    ("args", "environ", "expected"),
    [
        (["estimate", "log.mcap", "-r", "robots/x"], {}, True),
        (["score", "logs/"], {"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}, True),
        (["--version"], {}, False),
        (["view", "x.rrd"], {}, False),
        (["inspect", "log.mcap"], {}, False),
        (["estimate", "log.mcap"], {"GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"}, False),
        (["estimate", "log.mcap"], {"GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"}, False),
    ],
)
def test_only_log_commands_without_the_tunable_start_again(capable, args, environ, expected):
    assert launch.wants_huge_pages(args, environ) is expected


def test_no_start_again_without_glibc_or_advised_huge_pages(capable, monkeypatch):
    monkeypatch.setattr(launch, "glibc_version", lambda: (2, 31))
    assert not launch.wants_huge_pages(["estimate"], {})
    monkeypatch.setattr(launch, "glibc_version", lambda: ())
    assert not launch.wants_huge_pages(["estimate"], {})
    monkeypatch.setattr(launch, "glibc_version", lambda: (2, 36))
    monkeypatch.setattr(launch, "huge_pages_advised", lambda: False)
    assert not launch.wants_huge_pages(["estimate"], {})
    monkeypatch.setattr(launch, "huge_pages_advised", lambda: True)
    monkeypatch.setattr(sys, "platform", "darwin")
    assert not launch.wants_huge_pages(["estimate"], {})


def test_the_tunable_joins_those_set() -> None:
    assert launch.with_tunable("") == "glibc.malloc.hugetlb=1"
    assert launch.with_tunable("glibc.malloc.arena_max=2") == (
        "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"
    )


@pytest.mark.parametrize(
    ("text", "advised"),
    [("always [madvise] never\n", True), ("[always] madvise never\n", False), (None, False)],
)
def test_huge_page_mode(tmp_path: Path, text: str | None, advised: bool) -> None:
    path = tmp_path / "enabled"
    if text is not None:
        path.write_text(text)
    assert launch.huge_pages_advised(str(path)) is advised


def test_glibc_version_is_the_running_one() -> None:
    import platform

    name, version = platform.libc_ver()
    expected = tuple(int(p) for p in version.split(".")[:2]) if name == "glibc" else ()
    assert launch.glibc_version() == expected


class Started(Exception):
    """Raised by a fake execv."""


def test_entry_starts_the_same_command_line_again(capable, monkeypatch) -> None:
    calls = []

    def execv(path, argv):
        calls.append((path, argv, os.environ["GLIBC_TUNABLES"]))
        raise Started

    monkeypatch.setattr(launch.os, "execv", execv)
    monkeypatch.setattr(sys, "argv", ["cfest", "estimate", "log.mcap"])
    monkeypatch.setattr(
        sys, "orig_argv", [sys.executable, "/venv/bin/cfest", "estimate", "log.mcap"]
    )
    monkeypatch.setenv("GLIBC_TUNABLES", "glibc.malloc.arena_max=2")
    with pytest.raises(Started):
        launch.entry()
    assert calls == [
        (
            sys.executable,
            [sys.executable, "/venv/bin/cfest", "estimate", "log.mcap"],
            "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1",
        )
    ]


def test_entry_runs_here_when_the_new_start_fails(capable, monkeypatch) -> None:
    import cfest.cli

    ran = []

    def execv(path, argv):
        raise OSError("exec format error")

    monkeypatch.setattr(launch.os, "execv", execv)
    monkeypatch.setattr(cfest.cli, "entry", lambda: ran.append(True))
    monkeypatch.setattr(sys, "argv", ["cfest", "estimate", "log.mcap"])
    monkeypatch.delenv("GLIBC_TUNABLES", raising=False)
    launch.entry()
    assert ran == [True]
