"""Tests of batch scoring and its reports: log discovery, failures, JSON, CSV, Markdown, plots."""

from __future__ import annotations

import csv
import io
import json
import math
import re
from dataclasses import replace
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from rich.console import Console
from test_scoring import make_result, sensor_pattern, tiny_robot

import cfest.batch
import cfest.report
from cfest.batch import BatchScore, LogEntry, expand_logs, score_logs
from cfest.errors import LogFormatError, OutputError, UsageError
from cfest.model import RobotModel
from cfest.pipeline import EstimateResult
from cfest.report import plot_trace, render_table, write_csv, write_json, write_markdown
from cfest.scoring import score_estimate
from cfest.state import RobotState

PLANAR_BIPED = Path(__file__).parents[1] / "robots" / "planar_biped"


def gait_result(
    robot: RobotModel, path: str, method: str = "paper", seconds: float = 2.0
) -> EstimateResult:
    """A 1 kHz alternating gait: each foot loaded half a 0.4 s cycle, estimate with 2 N noise."""
    t = np.arange(round(seconds * 1000)) * 1e-3
    phase = np.sin(2 * np.pi * t / 0.4)
    measured = np.zeros((len(t), 2, 3))
    for c, sign in ((0, 1.0), (1, -1.0)):
        load = np.clip(sign * phase, 0.0, None)
        measured[:, c, 2] = 300.0 * load
        measured[:, c, 0] = 40.0 * load * np.cos(2 * np.pi * t / 0.2)
    rng = np.random.default_rng(0 if method == "paper" else 1)
    result = make_result(robot, measured, desired_offset=5.0, method=method, path=path)
    noise = rng.normal(0.0, 2.0, measured.shape)
    split = measured + noise
    forces = replace(
        result.forces,
        split_force_world=split,
        contact_force_world=split,
        total_force_world=split.sum(axis=1),
    )
    q = result.state.q.copy()
    q[:, 1] = 0.6 + 0.02 * np.cos(2 * np.pi * t / 0.2)  # base_z: the body bobs twice a cycle
    state = RobotState(
        stamp_ns=result.state.stamp_ns,
        q=q,
        v=result.state.v,
        a=result.state.a,
        contact=result.state.contact,
        base_linear_acceleration_world=result.state.base_linear_acceleration_world,
        base_linear_velocity_world=result.state.base_linear_velocity_world,
    )
    return EstimateResult(
        path=Path(path), robot=robot, signals=result.signals, state=state, forces=forces
    )


@pytest.fixture
def robot(tmp_path: Path) -> RobotModel:
    return tiny_robot(tmp_path)


@pytest.fixture
def batch(robot: RobotModel) -> BatchScore:
    """Two scored logs (one off by 1 N in x), one failed log, method paper."""
    results = [
        make_result(robot, sensor_pattern(), path="a.mcap"),
        make_result(
            robot, sensor_pattern(), offset=(1.0, 0.0, 0.0), desired_offset=2.0, path="b.mcap"
        ),
    ]
    entries = [LogEntry(r.path, "paper", score=score_estimate(r)) for r in results]
    entries.append(LogEntry(Path("c.mcap"), "paper", error="log 'c.mcap' is truncated at byte 12"))
    return BatchScore("tiny", robot.weight, ("paper",), tuple(entries))


# --- JSON and CSV ----------------------------------------------------------------------------


def test_json_contents(batch: BatchScore, tmp_path: Path) -> None:
    """JSON holds each log's nested scores, errors, NaN as null, and the mean and worst."""
    path = write_json(batch, tmp_path / "scores.json")
    data = json.loads(path.read_text())
    assert (data["robot"], data["methods"], len(data["logs"])) == ("tiny", ["paper"], 3)
    a, b, c = data["logs"]
    assert a["accuracy"]["headline"]["total"]["n"] == 6
    assert b["accuracy"]["headline"]["total"]["x"]["rmse"] == pytest.approx(1.0)
    assert b["accuracy"]["headline"]["total"]["x"]["correlation"] is None  # truth x is constant
    assert a["tracking"] == {} and b["tracking"]["headline"]["total"]["z"]["bias"] == pytest.approx(
        4.0
    )
    assert c == {
        "path": "c.mcap",
        "method": "paper",
        "error": "log 'c.mcap' is truncated at byte 12",
    }
    agg = data["aggregate"]["paper"]
    assert (agg["logs"], agg["failed"]) == (3, 1)
    assert agg["mean"]["headline.total.x.rmse"] == pytest.approx(0.5)
    assert agg["worst"]["headline.total.x.rmse"] == pytest.approx(1.0)
    assert agg["worst"]["tracking.headline.total.z.bias"] == pytest.approx(4.0)
    assert "NaN" not in path.read_text()


def test_csv_rows(batch: BatchScore, tmp_path: Path) -> None:
    """CSV: one row per log and method, then mean and worst rows; NaN and missing are empty."""
    path = write_csv(batch, tmp_path / "scores.csv")
    rows = list(csv.DictReader(path.open()))
    assert [r["kind"] for r in rows] == ["log", "log", "log", "mean", "worst"]
    assert [r["path"] for r in rows[:3]] == ["a.mcap", "b.mcap", "c.mcap"]
    assert float(rows[1]["headline.total.x.rmse"]) == pytest.approx(1.0)
    assert float(rows[1]["samples"]) == 20
    assert rows[1]["headline.total.x.correlation"] == ""
    assert (
        rows[2]["error"].startswith("log 'c.mcap' is truncated")
        and rows[2]["headline.total.n"] == ""
    )
    assert rows[0]["tracking.headline.total.z.bias"] == ""
    assert float(rows[3]["headline.total.x.rmse"]) == pytest.approx(0.5)
    assert float(rows[4]["headline.total.x.rmse"]) == pytest.approx(1.0)
    assert float(rows[4]["headline.total.n"]) == 6


def test_write_under_a_file_leaves_nothing(batch: BatchScore, tmp_path: Path) -> None:
    """An output whose folder cannot exist is an OutputError and leaves no file behind."""
    (tmp_path / "plain").write_text("not a folder")
    with pytest.raises(OutputError, match="cannot create the folder of"):
        write_json(batch, tmp_path / "plain" / "scores.json")
    assert (tmp_path / "plain").read_text() == "not a folder"


def test_failed_write_keeps_the_old_file(batch: BatchScore, tmp_path: Path, monkeypatch) -> None:
    """A write that fails half-way leaves the previous file and no temporary file."""
    folder = tmp_path / "out"
    folder.mkdir()
    path = folder / "scores.json"
    path.write_text("old")

    def disk_full(self: Path, text: str, encoding: str | None = None) -> int:
        with open(self, "w") as f:
            f.write(text[:5])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(Path, "write_text", disk_full)
    with pytest.raises(OutputError, match="No space left on device"):
        write_json(batch, path)
    assert path.read_text() == "old"
    assert [p.name for p in folder.iterdir()] == ["scores.json"]


# --- Markdown and plots ----------------------------------------------------------------------


def assert_real_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(data) > 20_000
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[0] > 400 and image.shape[1] > 400
    colours = np.unique(image.reshape(-1, image.shape[2]), axis=0)
    assert len(colours) > 20  # lines, grey shading, text: not a blank canvas


def test_markdown_report_with_plots(robot: RobotModel, tmp_path: Path) -> None:
    """report.md has the table, aggregates, failures and one non-trivial PNG per log."""
    results = [
        gait_result(robot, "run/jog_a.mcap"),
        gait_result(robot, "run/jog_a.mcap", "torque"),
        gait_result(robot, "run/jog_b.mcap"),
    ]
    entries = [LogEntry(r.path, r.forces.method, score=score_estimate(r)) for r in results]
    entries.append(LogEntry(Path("run/bad.mcap"), "paper", error="log 'run/bad.mcap' is empty"))
    batch = BatchScore("tiny", robot.weight, ("paper", "torque"), tuple(entries))
    report = write_markdown(batch, tmp_path / "report", results)
    text = report.read_text()
    assert report == tmp_path / "report" / "report.md"
    assert "| run/jog_a.mcap | torque |" in text and "**worst**" in text
    assert "`run/bad.mcap` (paper): log 'run/bad.mcap' is empty" in text
    pngs = sorted((tmp_path / "report" / "plots").iterdir())
    assert [p.name for p in pngs] == ["000_jog_a.png", "001_jog_b.png"]
    assert "![jog_a.mcap](plots/000_jog_a.png)" in text
    for png in pngs:
        assert_real_png(png)
    assert not list((tmp_path / "report").rglob("*.tmp"))


def test_markdown_report_of_logs_with_awkward_names(robot: RobotModel, tmp_path: Path) -> None:
    """A log named with spaces, brackets and a pipe keeps its table row whole, and its plot
    gets a file name that its Markdown link can point at."""
    log = "run/trial 1 [left|right] (new).mcap"
    result = gait_result(robot, log)
    entry = LogEntry(result.path, "paper", score=score_estimate(result))
    batch = BatchScore("tiny", robot.weight, ("paper",), (entry,))
    text = write_markdown(batch, tmp_path, [result]).read_text()
    row = next(line for line in text.splitlines() if line.startswith("| run/trial"))
    assert row.startswith("| run/trial 1 [left\\|right] (new).mcap | paper |")
    header = next(line for line in text.splitlines() if line.startswith("| log |"))
    assert len(re.split(r"(?<!\\)\|", row)) == len(header.split("|"))  # as many cells
    assert [p.name for p in (tmp_path / "plots").iterdir()] == ["000_trial_1_left_right_new.png"]
    assert "![trial 1 \\[left|right\\] (new).mcap](plots/000_trial_1_left_right_new.png)" in text


def test_markdown_from_batch_traces(robot: RobotModel, tmp_path: Path) -> None:
    """write_markdown(batch, folder) plots the traces the batch kept."""
    result = gait_result(robot, "jog.mcap")
    batch = BatchScore(
        "tiny",
        robot.weight,
        ("paper",),
        (LogEntry(result.path, "paper", score=score_estimate(result)),),
        (plot_trace(result),),
    )
    write_markdown(batch, tmp_path)
    assert_real_png(tmp_path / "plots" / "000_jog.png")


def test_plot_trace_span_and_swing(robot: RobotModel) -> None:
    """The trace is span_s from the middle of the log; swing is the sensor's non-stance."""
    trace = plot_trace(gait_result(robot, "jog.mcap", seconds=4.0), span_s=1.0)
    assert trace.contact == "left_foot" and len(trace.time_s) == 1000
    assert trace.time_s[0] == pytest.approx(1.5) and trace.time_s[-1] == pytest.approx(2.499)
    np.testing.assert_array_equal(trace.swing, trace.actual[:, 2] <= 0.1 * robot.weight)
    np.testing.assert_allclose(
        trace.body_height, 0.6 + 0.02 * np.cos(2 * np.pi * trace.time_s / 0.2)
    )
    assert trace.desired is not None


def test_failed_report_leaves_no_report(batch: BatchScore, tmp_path: Path, monkeypatch) -> None:
    """A report that fails to render writes no report.md and no temporary file."""
    monkeypatch.setattr(cfest.report, "_markdown", lambda *a: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        write_markdown(batch, tmp_path / "report", [])
    assert [p.name for p in (tmp_path / "report").iterdir()] == ["plots"]
    assert not list((tmp_path / "report" / "plots").iterdir())


def test_render_table(batch: BatchScore) -> None:
    """The terminal table lists every log, the aggregates and the failure."""
    console = Console(record=True, width=240)
    render_table(batch, console)
    text = console.export_text()
    for word in ("a.mcap", "b.mcap", "c.mcap (failed)", "mean", "worst", "truncated at byte 12"):
        assert word in text


def test_render_table_off_a_terminal_keeps_each_row_on_one_line(robot: RobotModel) -> None:
    """Piped (here: a file 80 columns wide), the table keeps long paths whole, one row a
    line, and a name holding "[s]" as it is, not as rich markup."""
    path = "lab/2026-12-20/treadmill_trials_with_the_new_feet/jog[s]_0001.mcap"
    result = make_result(robot, sensor_pattern(), path=path)
    entry = LogEntry(result.path, "paper", score=score_estimate(result))
    failed = LogEntry(
        Path("c.mcap"), "paper", error=" and ".join(["log 'c.mcap' is truncated at byte 12"] * 4)
    )
    batch = BatchScore("tiny", robot.weight, ("paper",), (entry, failed))
    console = Console(file=io.StringIO(), width=80, record=True)
    render_table(batch, console)
    lines = console.export_text().splitlines()
    assert next(line for line in lines if path in line).count("│") == 9  # the row, whole
    assert "…" not in "".join(lines)
    failures = [line for line in lines if line.startswith("failed")]
    assert len(failures) == 1 and failures[0].endswith("byte 12")


# --- finding logs ----------------------------------------------------------------------------


def test_expand_logs(tmp_path: Path) -> None:
    """Files, folders (recursive), ROS 2 bag folders and globs; duplicates once, in order."""
    for name in (
        "a.mcap",
        "b.bag",
        "c.csv",
        "notes.txt",
        "sub/d.mcap",
        "sub/bag/metadata.yaml",
        "sub/bag/bag_0.mcap",
    ):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("")
    found = expand_logs([str(tmp_path), str(tmp_path / "*.mcap"), str(tmp_path / "notes.txt")])
    rel = [p.relative_to(tmp_path).as_posix() for p in found]
    assert rel == ["a.mcap", "b.bag", "c.csv", "sub/bag", "sub/d.mcap", "notes.txt"]
    assert expand_logs([str(tmp_path / "sub" / "bag")]) == [tmp_path / "sub" / "bag"]
    pattern = expand_logs([str(tmp_path / "**")])  # a glob keeps log files outside bags only
    assert [p.relative_to(tmp_path).as_posix() for p in pattern] == [
        "a.mcap",
        "b.bag",
        "c.csv",
        "sub/bag",
        "sub/d.mcap",
    ]


def test_expand_logs_names_what_matches_nothing(tmp_path: Path) -> None:
    """An argument that matches no log is a UsageError naming it."""
    (tmp_path / "empty").mkdir()
    with pytest.raises(UsageError, match=r"'.*nope\*\.mcap' matches nothing"):
        expand_logs([str(tmp_path / "nope*.mcap")])
    with pytest.raises(UsageError, match=r"'.*empty' matches an empty folder"):
        expand_logs([str(tmp_path / "empty")])


# --- batches ---------------------------------------------------------------------------------


def test_failing_logs_are_reported_while_others_finish(
    robot: RobotModel, tmp_path: Path, monkeypatch
) -> None:
    """A CfestError gives its message, another exception its type too; the rest are scored."""

    def fake_run_estimate(path, model, options):
        if path.endswith("bad.mcap"):
            raise LogFormatError("log 'bad.mcap' is truncated")
        if path.endswith("bug.mcap"):
            raise ValueError("shapes differ")
        return gait_result(model, path, options.method, seconds=0.5)

    monkeypatch.setattr(cfest.batch, "run_estimate", fake_run_estimate)
    calls = []
    paths = ["ok1.mcap", "bad.mcap", "bug.mcap", "ok2.mcap"]
    batch = score_logs(
        paths,
        tmp_path / "robot.toml",
        ["paper", "torque"],
        jobs=1,
        progress=lambda stage, f: calls.append((stage, f)),
    )
    assert [(e.path.name, e.method) for e in batch.entries][:4] == [
        ("ok1.mcap", "paper"),
        ("ok1.mcap", "torque"),
        ("bad.mcap", "paper"),
        ("bad.mcap", "torque"),
    ]
    errors = [e.error for e in batch.entries]
    assert errors[2] == "log 'bad.mcap' is truncated" and errors[4] == "ValueError: shapes differ"
    assert [e.score is not None for e in batch.entries] == [
        True,
        True,
        False,
        False,
        False,
        False,
        True,
        True,
    ]
    assert calls == [("score", 0.25), ("score", 0.5), ("score", 0.75), ("score", 1.0)]
    assert [(t.path, t.method) for t in batch.traces] == [
        ("ok1.mcap", "paper"),
        ("ok1.mcap", "torque"),
        ("ok2.mcap", "paper"),
        ("ok2.mcap", "torque"),
    ]
    assert (batch.robot, batch.weight) == ("tiny", robot.weight)


def test_parallel_failures_match_serial(robot: RobotModel, tmp_path: Path) -> None:
    """With -j 2 (spawned workers) every log's entry and its order equal the serial run's."""
    paths = [tmp_path / f"missing_{i}.mcap" for i in range(3)]
    serial = score_logs(paths, tmp_path, ["paper"], jobs=1)
    parallel = score_logs(paths, tmp_path, ["paper"], jobs=2)
    assert serial.entries == parallel.entries
    assert [e.path for e in parallel.entries] == paths
    assert all(e.error for e in parallel.entries)


def test_score_logs_usage(tmp_path: Path, robot: RobotModel) -> None:
    """An unknown method or jobs < 1 is a UsageError before any work."""
    with pytest.raises(UsageError, match=r"unknown method 'papr'.*did you mean 'paper'"):
        score_logs([], tmp_path, ["papr"], jobs=1)
    with pytest.raises(UsageError, match="jobs must be at least 1"):
        score_logs([], tmp_path, ["paper"], jobs=0)


def assert_same_batch(a: BatchScore, b: BatchScore) -> None:
    """Equal entries (NaN equal to NaN) and equal plot traces."""
    assert [(e.path, e.method, e.error) for e in a.entries] == [
        (e.path, e.method, e.error) for e in b.entries
    ]
    for x, y in zip(a.entries, b.entries, strict=True):
        np.testing.assert_equal(
            x.score.flat() if x.score else None, y.score.flat() if y.score else None
        )
    assert len(a.traces) == len(b.traces)
    for x, y in zip(a.traces, b.traces, strict=True):
        for name in x.__slots__:
            np.testing.assert_equal(getattr(x, name), getattr(y, name))


def test_pipeline_parallel_equals_serial(tmp_path: Path) -> None:
    """Real simulated logs through run_estimate: -j 2 scores exactly as the serial run does.

    Needs the finished pipeline (`cfest.pipeline.run_estimate`), the simulator and the
    planar biped's URDF; until then it fails rather than skipping.
    """
    from cfest.cli import main  # not typer's runner: `main` leaves the garbage collector as found

    logs = []
    for seed in (0, 1):
        out = tmp_path / f"jog_{seed}.mcap"
        args = [
            "simulate",
            "-o",
            str(out),
            "--duration",
            "1.5",
            "--seed",
            str(seed),
            "--noise",
            "realistic",
        ]
        assert main(args) == 0
        logs.append(out)
    logs.insert(1, tmp_path / "missing.mcap")
    serial = score_logs(logs, PLANAR_BIPED, ["paper"], jobs=1)
    parallel = score_logs(logs, PLANAR_BIPED, ["paper"], jobs=2)
    assert_same_batch(serial, parallel)
    assert [e.score is not None for e in serial.entries] == [True, False, True], serial.failed
    head = serial.entries[0].score.accuracy["headline"]["total"]
    assert head.n > 500 and math.isfinite(head.norm.rmse)
    assert serial.entries[0].score.tracking  # the planar biped logs desired forces
