"""Tests of the command line: the main path end to end, and one-line errors with exit codes."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from conftest import BIPED, fresh_python

from cfest.cli import main


def run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main([str(a) for a in args])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_estimate_writes_table_mcap_and_recording(
    capsys, biped_jog_log: Path, tmp_path: Path
) -> None:
    """`cfest estimate` writes every requested output, says so on one line (paths as given,
    "[s]" not taken for markup), and stays quiet on stderr when piped."""
    out, mcap, rrd = tmp_path / "est[s].parquet", tmp_path / "est.mcap", tmp_path / "est.rrd"
    code, stdout, stderr = run(
        capsys, "estimate", biped_jog_log, "--robot", BIPED, "-o", out, "--mcap", mcap, "--rrd", rrd
    )  # fmt: skip
    assert code == 0, stderr
    samples = len(pd.read_parquet(out))
    assert stdout == f"wrote {out}, {mcap}, {rrd} ({samples} samples)\n"
    assert stderr == ""
    assert samples > 2900
    assert (tmp_path / "est.mcap").stat().st_size > 10_000
    assert (tmp_path / "est.rrd").stat().st_size > 10_000


def test_console_script_writes_complete_outputs(biped_jog_log: Path, tmp_path: Path) -> None:
    """The installed ``cfest`` script (which exits without the interpreter's teardown) leaves
    every output whole: the table, the MCAP and the recording read back in full."""
    from mcap.reader import make_reader
    from test_recording import read_entities

    script = Path(sys.executable).with_name("cfest")
    out, mcap, rrd = tmp_path / "est.parquet", tmp_path / "est.mcap", tmp_path / "est.rrd"
    argv = ["estimate", biped_jog_log, "--robot", BIPED, "-o", out, "--mcap", mcap, "--rrd", rrd]
    done = subprocess.run([str(script), *map(str, argv)], capture_output=True, text=True)
    assert done.returncode == 0 and done.stderr == "", done.stderr
    assert "wrote" in done.stdout and "est.rrd" in done.stdout
    table = pd.read_parquet(out)
    with mcap.open("rb") as f:
        counts = make_reader(f).get_summary().statistics.channel_message_counts
    assert sum(counts.values()) >= 3 * len(table)  # a wrench per contact and the total, per sample
    entities = read_entities(rrd)
    series = [e for e in entities if e.startswith("/plots")]
    assert len(series) > 10 and all(entities[e] for e in series)


def test_inspect_lists_topics_and_mapping(capsys, biped_jog_log: Path) -> None:
    """`cfest inspect --robot` lists the log's topics and finds every mapped one."""
    code, stdout, _ = run(capsys, "inspect", biped_jog_log, "--robot", BIPED)
    assert code == 0
    assert "/joint_states" in stdout and "/ground_truth/force/left_foot" in stdout
    assert "missing" not in stdout


@pytest.mark.parametrize("collecting", [True, False])
def test_command_works_with_the_collector_on_and_leaves_it_as_found(
    capsys, biped_jog_log: Path, monkeypatch, collecting: bool
) -> None:
    """The garbage collector is off while a command starts, on (start-up objects frozen)
    for its work, and as the caller had it once `main` returns."""
    import gc

    import cfest.logs

    during = []
    inspect_log = cfest.logs.inspect_log

    def spy(*args, **kwargs):
        during.append((gc.isenabled(), gc.get_freeze_count()))
        return inspect_log(*args, **kwargs)

    monkeypatch.setattr(cfest.logs, "inspect_log", spy)
    if not collecting:
        gc.disable()
    try:
        code, _, stderr = run(capsys, "inspect", biped_jog_log)
        after = (gc.isenabled(), gc.get_freeze_count())
    finally:
        gc.enable()
    assert code == 0, stderr
    assert len(during) == 1 and during[0][0] and during[0][1] > 10_000
    assert after == (collecting, 0)


@pytest.mark.parametrize(
    ("args", "code", "message"),
    [
        (["bogus"], 2, r"^error: No such command 'bogus'\.$"),
        (
            ["estimate", "x.mcap", "--robot", BIPED, "-o", "y.parquet", "--method", "papr"],
            2,
            r"^error: --method must be one of paper, torque, momentum, found 'papr'; did you mean 'paper'\?$",
        ),
        (["estimate", "x.mcap", "--robot", BIPED], 2, r"^error: Missing option '--output'"),
        (
            ["estimate", "missing.mcap", "--robot", BIPED, "-o", "y.parquet"],
            1,
            r"^error: .*missing.mcap",
        ),
        (
            ["estimate", "x.mcap", "--robot", "nowhere", "-o", "y.parquet"],
            2,
            r"^error: robot config 'nowhere",
        ),
        (
            ["simulate", "-o", "z.mcap", "--gait", "run"],
            2,
            r"^error: --gait must be one of jog, bob",
        ),
        (
            ["simulate", "-o", "z.mcap", "--duration", "nan"],
            2,
            r"^error: --duration must be a finite time > 0 s, found nan$",
        ),
        (
            ["simulate", "-o", "z.mcap", "--seed", "-3"],
            2,
            r"^error: --seed must be >= 0, found -3$",
        ),
        (  # an MCAP named .bag, which every reader then took for a ROS 1 bag
            ["estimate", "x.mcap", "--robot", BIPED, "-o", "y.parquet", "--mcap", "y.bag"],
            2,
            r"^error: --mcap 'y.bag': expected a .mcap file, found suffix '.bag'$",
        ),
        (
            ["estimate", "x.mcap", "--robot", BIPED, "-o", "y.parquet", "--rrd", "y"],
            2,
            r"^error: --rrd 'y': expected a .rrd file, found suffix '\(none\)'$",
        ),
        (  # each log was scored twice with it
            ["score", "x.mcap", "--robot", BIPED, "--method", "paper,torque,paper"],
            2,
            r"^error: --method: 'paper' is given twice$",
        ),
        (  # both were ignored: the bob stands in place under inverse kinematics
            ["simulate", "-o", "z.mcap", "--gait", "bob", "--speed", "1.0"],
            2,
            r"^error: --speed applies to --gait jog; --gait bob stands in place$",
        ),
        (
            ["simulate", "-o", "z.mcap", "--gait", "bob", "--controller", "position"],
            2,
            r"^error: --controller applies to --gait jog; --gait bob stands in place$",
        ),
        (
            ["estimate", "x.mcap", "--robot", BIPED, "-o", "y.parquet", "--spawn"],
            2,
            r"^error: --spawn opens the recording: pass --rrd FILE\.rrd with it$",
        ),
        (["view", "missing.rrd"], 2, r"^error: recording 'missing.rrd' does not exist$"),
        (["view", "."], 2, r"^error: recording '\.' is a folder; expected an \.rrd file$"),
        (
            ["view", "robot.toml"],
            2,
            r"^error: 'robot.toml' is not a Rerun recording: an \.rrd starts with 'RRF'$",
        ),
    ],
)
def test_errors_are_one_line_with_exit_code(
    capsys, tmp_path, monkeypatch, args, code, message
) -> None:
    """Each mistake ends in exactly one `error: ...` line on stderr and the stated exit code."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "robot.toml").write_text('name = "not a recording"\n')
    got, stdout, stderr = run(capsys, *args)
    assert got == code, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert re.search(message, lines[0]), lines[0]
    assert "Traceback" not in stderr + stdout


def test_outputs_never_replace_the_log_or_each_other(
    capsys, biped_jog_log: Path, tmp_path: Path
) -> None:
    """Even with --force, an output that names a log being read, or another output's path,
    is refused before any work, and the log is left as it was."""
    log = tmp_path / "run.mcap"
    log.write_bytes(biped_jog_log.read_bytes())
    before = log.read_bytes()
    table, summary = tmp_path / "o.parquet", tmp_path / "s.out"
    cases = [
        (["estimate", log, "-o", table, "--mcap", log], f"--mcap '{log}' is a log being read"),
        (["score", tmp_path, "--json", log], f"--json '{log}' is a log being read"),
        (["score", log, "--json", summary, "--csv", summary], f"--csv '{summary}' is also the path of --json"),
    ]  # fmt: skip
    for args, message in cases:
        code, stdout, stderr = run(capsys, *args, "--robot", BIPED, "--force")
        assert code == 2, stderr
        assert stderr.startswith(f"error: {message}") and stderr.count("\n") == 1, stderr
        assert log.read_bytes() == before and stdout == ""
    assert not table.exists() and not summary.exists()


def test_a_bag_named_by_its_metadata_is_not_overwritten(capsys, tmp_path: Path) -> None:
    """A ROS 2 bag given as its metadata.yaml is the whole bag: its storage file is a log
    being read too."""
    bag = tmp_path / "bag"
    assert run(capsys, "simulate", "-o", bag, "--duration", "0.3")[0] == 0
    storage = bag / "bag.mcap"
    before = storage.read_bytes()
    args = ["estimate", bag / "metadata.yaml", "--robot", BIPED, "-o", tmp_path / "o.parquet"]
    code, _, stderr = run(capsys, *args, "--mcap", storage, "--force")
    assert (
        code == 2
        and stderr == f"error: --mcap '{storage}' is a log being read; write it elsewhere\n"
    )
    assert storage.read_bytes() == before
    assert run(capsys, *args)[0] == 0  # and it reads as the bag


def test_report_folder_is_checked_before_the_work(
    capsys, biped_jog_log: Path, tmp_path: Path
) -> None:
    """`score --report DIR`: a file there, a missing parent folder, or a report.md without
    --force is one error before any log is scored; with --force the report is replaced."""
    (tmp_path / "afile").write_text("kept")
    folder = tmp_path / "rep"
    folder.mkdir()
    (folder / "report.md").write_text("old")
    cases = [
        (
            tmp_path / "afile",
            r"--report '.*afile' is a file; expected a folder \(made if missing\)",
        ),
        (tmp_path / "no" / "rep", r"cannot write '.*no/rep': folder '.*no' does not exist"),
        (folder, r"output '.*rep/report\.md' exists; pass --force to overwrite it"),
    ]
    for where, message in cases:
        code, stdout, stderr = run(
            capsys, "score", biped_jog_log, "--robot", BIPED, "--report", where
        )
        assert code == 2 and re.fullmatch(f"error: {message}\n", stderr), stderr
        assert stdout == ""  # no table: nothing was scored
    assert (tmp_path / "afile").read_text() == "kept" and not (tmp_path / "no").exists()
    assert (folder / "report.md").read_text() == "old"
    code, _, stderr = run(
        capsys, "score", biped_jog_log, "--robot", BIPED, "--report", folder, "-f"
    )
    assert code == 0, stderr
    assert (folder / "report.md").read_text().startswith("# Contact force accuracy: planar_biped")


def test_existing_output_needs_force(capsys, biped_jog_log: Path, tmp_path: Path) -> None:
    """An existing output is refused before any work, left as it was, and --force replaces it."""
    out = tmp_path / "est.parquet"
    out.write_text("old")
    code, _, stderr = run(capsys, "estimate", biped_jog_log, "--robot", BIPED, "-o", out)
    assert code == 2 and "exists; pass --force" in stderr
    assert out.read_text() == "old"
    code, _, stderr = run(capsys, "estimate", biped_jog_log, "--robot", BIPED, "-o", out, "--force")
    assert code == 0, stderr
    assert len(pd.read_parquet(out)) > 0


def test_view_without_a_display_says_what_to_do(capsys, tmp_path: Path, monkeypatch) -> None:
    """`cfest view` on a machine without a screen explains how to open the file elsewhere."""
    recording = tmp_path / "run.rrd"
    recording.write_bytes(b"RRF2")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code, _, stderr = run(capsys, "view", recording)
    assert code == 2
    assert re.fullmatch(
        r"error: no display to open the viewer on; .*Rerun viewer 0\.41\.0\)\n", stderr
    )


def test_spawn_without_a_display_is_refused_before_the_work(
    capsys, biped_jog_log: Path, tmp_path: Path, monkeypatch
) -> None:
    """`estimate --rrd --spawn` with no screen says so before estimating, and writes nothing
    (the viewer would otherwise fail after the run, in Rerun's own words)."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    table, rrd = tmp_path / "est.parquet", tmp_path / "est.rrd"
    args = ["estimate", biped_jog_log, "--robot", BIPED, "-o", table, "--rrd", rrd, "--spawn"]
    code, stdout, stderr = run(capsys, *args)
    assert code == 2 and stdout == ""
    assert re.fullmatch(
        r"error: no display to open the viewer on; run without --spawn, then copy '.*est\.rrd' "
        r"to a machine with a screen and run 'rerun .*est\.rrd' there \(Rerun viewer 0\.41\.0\)\n",
        stderr,
    ), stderr
    assert not table.exists() and not rrd.exists()


def test_estimate_leaves_scipy_stats_and_filterpy_unloaded() -> None:
    """An estimate loads filterpy's process-noise module alone: not filterpy's package,
    whose ``__init__`` brings scipy.stats, ndimage and optimize (0.9 s of a start)."""
    sample = Path(__file__).parents[1] / "sample_logs" / "jog_1.0ms_realistic.mcap"
    probe = (
        "import sys, cfest\n"
        f"robot = cfest.load_model(cfest.load_config({str(BIPED)!r}))\n"
        f"result = cfest.run_estimate({str(sample)!r}, robot, cfest.EstimateOptions(references=False))\n"
        "heavy = ('filterpy', 'scipy.stats', 'scipy.spatial', 'scipy.optimize', 'scipy.ndimage')\n"
        "print(len(result.forces.stamp_ns), [m for m in heavy if m in sys.modules])"
    )
    count, loaded = fresh_python(probe).split(" ", 1)
    assert int(count) > 5000
    assert loaded == "[]"


def test_command_defers_numpy_modules_it_only_lists(tmp_path: Path) -> None:
    """An estimate leaves numpy.f2py and numpy.testing unrun (scipy only lists them) and
    unittest unloaded; they work when used, and `main` takes its finder off again."""
    sample = Path(__file__).parents[1] / "sample_logs" / "jog_1.0ms_realistic.mcap"
    out = tmp_path / "f.parquet"
    probe = (
        "import sys\n"
        "from cfest.cli import main, DeferredImports\n"
        f"code = main(['estimate', {str(sample)!r}, '--robot', {str(BIPED)!r}, '-o', {str(out)!r}])\n"
        "import numpy\n"
        "lazy = [type(sys.modules[m]).__name__ for m in sorted(DeferredImports.NAMES)]\n"
        "unittest = 'unittest' in sys.modules\n"
        "works = callable(numpy.testing.assert_allclose) and numpy.f2py.__name__ == 'numpy.f2py'\n"
        "finders = any(isinstance(f, DeferredImports) for f in sys.meta_path)\n"
        "print(code, lazy, unittest, works, 'unittest' in sys.modules, finders)"
    )
    assert (
        fresh_python(probe).splitlines()[-1]
        == "0 ['_LazyModule', '_LazyModule'] False True True False"
    )


@pytest.mark.parametrize(("user_value", "expected"), [(None, "1"), ("2", "2")])
def test_command_keeps_blas_to_one_thread_unless_told(user_value, expected) -> None:
    """The command's start limits OpenBLAS to one thread and keeps a count the user set;
    once numpy is loaded (too late for the limit to matter) it leaves the variable alone."""
    show = (
        "from cfest.cli import one_blas_thread; one_blas_thread();"
        "import os; print(os.environ.get('OPENBLAS_NUM_THREADS'))"
    )
    assert fresh_python(show, OPENBLAS_NUM_THREADS=user_value) == expected
    assert fresh_python("import numpy;" + show, OPENBLAS_NUM_THREADS=None) == "None"


def test_package_loads_its_modules_on_first_use() -> None:
    """``import cfest`` and the command line's module load no numerics; a name from the
    package loads its module when first used."""
    heavy = ("numpy", "pinocchio", "scipy", "filterpy", "numba")
    probe = "import sys, {module}; print(','.join(m for m in {heavy} if m in sys.modules))"
    assert fresh_python(probe.format(module="cfest", heavy=heavy)) == ""
    assert fresh_python(probe.format(module="cfest.cli", heavy=heavy)) == ""
    used = (
        "import sys, cfest; f = cfest.run_estimate; print(f.__module__, 'pinocchio' in sys.modules)"
    )
    assert fresh_python(used) == "cfest.pipeline True"
    missing = "import cfest\ntry:\n    cfest.nothing\nexcept AttributeError as e:\n    print(e)"
    assert fresh_python(missing) == "module 'cfest' has no attribute 'nothing'"
    assert (
        fresh_python(
            "import cfest; print(sorted(cfest._HOME) == sorted(set(cfest.__all__) - {'__version__'}))"
        )
        == "True"
    )
    # dir() lists the public names once each, not the package's own imports.
    import cfest

    listed = fresh_python("import cfest; cfest.load_model; print(' '.join(dir(cfest)))").split()
    assert listed == sorted(["__version__", *cfest._HOME])


def test_help_keeps_its_units(capsys) -> None:
    """Help text is rich markup: "[m/s]" and "[s]" in it had vanished ("Forward speed .")."""
    code, stdout, _ = run(capsys, "simulate", "--help")
    assert code == 0
    text = " ".join(stdout.split())
    assert "Forward speed of the jog in m/s, 0 to 1.1." in text
    assert "Simulated time in seconds." in text


def test_ctrl_c_is_one_line_and_leaves_no_output(
    capsys, biped_jog_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C during the work exits 130 with one line; typer had turned it into a silent 130."""
    import cfest.pipeline

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cfest.pipeline, "run_estimate", interrupted)
    out = tmp_path / "o.parquet"
    code, stdout, stderr = run(capsys, "estimate", biped_jog_log, "--robot", BIPED, "-o", out)
    assert (code, stdout) == (130, "")
    assert stderr == "error: interrupted; no output is left half-written\n"
    assert list(tmp_path.iterdir()) == []


def test_version_and_short_help(capsys) -> None:
    """`cfest --version` prints the package's version; -h is --help (both were 'No such option')."""
    import cfest

    assert run(capsys, "--version") == (0, f"cfest {cfest.__version__}\n", "")
    code, stdout, _ = run(capsys, "estimate", "-h")
    assert code == 0 and "Usage: cfest estimate" in stdout and "--swing-acc" in stdout
