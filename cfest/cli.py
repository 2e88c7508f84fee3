"""The ``cfest`` command line: inspect, simulate, estimate, score, view.

Every command reports a problem as one ``error: ...`` line on stderr and exits
non-zero (2 for usage and config mistakes, 1 for problems in the data); a
traceback reaching a user is a bug (set ``CFEST_DEBUG=1`` to see one).
"""

from __future__ import annotations

import ctypes
import gc
import importlib.abc
import importlib.machinery
import importlib.util
import os
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

from cfest.errors import CfestError, OutputError, UsageError, check_choice
from cfest.kernel_cache import fast_kernel_loads
from cfest.terminal import say

app = typer.Typer(
    name="cfest",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
)
out = Console()
RRD_MAGIC = b"RRF"  # the first bytes of every .rrd (then a format digit and Rerun's version)


def _print_version(given: bool) -> None:
    if given:
        from cfest import __version__

        say(out, f"cfest {__version__}")
        raise typer.Exit()


@app.callback()
def _options(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version."
        ),
    ] = False,
) -> None:
    """Estimate the contact forces of position-controlled legged robots from their logs."""


RobotOpt = Annotated[
    Path, typer.Option("--robot", "-r", help="Robot config: robot.toml or its folder.")
]
ForceOpt = Annotated[bool, typer.Option("--force", "-f", help="Overwrite existing outputs.")]


@app.command()
def inspect(
    log: Annotated[Path, typer.Argument(help="MCAP file, ROS 1 bag, ROS 2 bag folder or CSV.")],
    robot: Annotated[
        Path | None, typer.Option("--robot", "-r", help="Check a robot config's mapping.")
    ] = None,
) -> None:
    """List a log's topics, types, counts, rates, duration and largest gap."""
    from cfest.config import load_config
    from cfest.logs import inspect_log, render_inspect

    start_work()
    config = load_config(robot) if robot is not None else None
    render_inspect(inspect_log(log, config), out)


@app.command()
def simulate(
    ctx: typer.Context,
    output: Annotated[
        Path,
        typer.Option(
            "--output",
            "-o",
            help="Log to write: .mcap, .bag, .csv, or a folder name for a ROS 2 bag.",
        ),
    ],
    speed: Annotated[float, typer.Option(help="Forward speed of the jog in m/s, 0 to 1.1.")] = 0.5,
    duration: Annotated[float, typer.Option(help="Simulated time in seconds.")] = 10.0,
    seed: Annotated[int, typer.Option(help="Seed of the sensor noise.")] = 0,
    noise: Annotated[str, typer.Option(help="none | realistic.")] = "none",
    gait: Annotated[str, typer.Option(help="jog | bob (both feet down, body bobbing).")] = "jog",
    controller: Annotated[
        str, typer.Option(help="Stance control of the jog: regulator | position.")
    ] = "regulator",
    force: ForceOpt = False,
) -> None:
    """Run the bundled MuJoCo planar biped and write its log."""
    from cfest.logs import write_log
    from cfest.logs.formats import names_a_bag_folder
    from cfest.progress import progress_reporter
    from cfest.sim.simulate import simulate as run

    check_choice("--noise", noise, ("none", "realistic"))
    check_choice("--gait", gait, ("jog", "bob"))
    check_choice("--controller", controller, ("regulator", "position"))
    if gait == "bob":  # both feet stay down, moved through inverse kinematics alone
        for name in ("speed", "controller"):
            if ctx.get_parameter_source(name).name != "DEFAULT":  # given on the command line
                raise UsageError(f"--{name} applies to --gait jog; --gait bob stands in place")
    if not 0 < duration < float("inf"):  # NaN too
        raise UsageError(f"--duration must be a finite time > 0 s, found {duration}")
    if seed < 0:
        raise UsageError(f"--seed must be >= 0, found {seed}")
    _check_output(output, force, folder=names_a_bag_folder(output))
    start_work()
    with progress_reporter() as report:
        streams = run(
            speed=speed,
            duration=duration,
            seed=seed,
            noise=noise,
            gait=gait,
            controller=controller,
            progress=lambda f: report("simulate", f),
        )
    write_log(output, streams, overwrite=force)
    say(out, f"wrote {output} ({duration:g} s, {len(streams)} topics)")


@app.command()
def estimate(
    log: Annotated[Path, typer.Argument(help="MCAP file, ROS 1 bag, ROS 2 bag folder or CSV.")],
    robot: RobotOpt,
    output: Annotated[
        Path, typer.Option("--output", "-o", help="Table to write: .parquet (default) or .csv.")
    ],
    mcap: Annotated[
        Path | None,
        typer.Option(help="Also write the estimates as MCAP (WrenchStamped + MarkerArray)."),
    ] = None,
    rrd: Annotated[Path | None, typer.Option(help="Also write a Rerun recording (.rrd).")] = None,
    spawn: Annotated[bool, typer.Option(help="Open the Rerun viewer on the recording.")] = False,
    method: Annotated[str, typer.Option(help="paper | torque | momentum.")] = "paper",
    swing_acc: Annotated[
        str,
        typer.Option(help="Swing accelerations: reference (commanded, eq. 24) | fused | measured."),
    ] = "reference",
    split: Annotated[
        str, typer.Option(help="Per-contact split where unobservable: min_norm | qp.")
    ] = "min_norm",
    contact_source: Annotated[str, typer.Option(help="auto | switch | detect.")] = "auto",
    start: Annotated[
        float | None, typer.Option(help="Start, seconds from the log's start.")
    ] = None,
    end: Annotated[float | None, typer.Option(help="End, seconds from the log's start.")] = None,
    contacts: Annotated[
        str | None, typer.Option(help="Comma-separated contacts to report.")
    ] = None,
    salvage: Annotated[
        bool, typer.Option(help="Recover the readable prefix of a truncated log.")
    ] = False,
    force: ForceOpt = False,
) -> None:
    """Estimate a log's contact forces (Zhang et al., eq. 25) and write them."""
    from cfest.config import load_config
    from cfest.model import load_model
    from cfest.outputs import table_format, write_forces_mcap, write_table
    from cfest.pipeline import EstimateOptions, run_estimate
    from cfest.progress import progress_reporter

    check_choice("--method", method, ("paper", "torque", "momentum"))
    check_choice("--swing-acc", swing_acc, ("reference", "fused", "measured"))
    check_choice("--split", split, ("min_norm", "qp"))
    check_choice("--contact-source", contact_source, ("auto", "switch", "detect"))
    table_format(output)
    for option, path, suffix in (("--mcap", mcap, ".mcap"), ("--rrd", rrd, ".rrd")):
        if path is not None and path.suffix.lower() != suffix:  # x.bag would read as ROS 1
            raise UsageError(
                f"{option} '{path}': expected a {suffix} file, found suffix "
                f"'{path.suffix or '(none)'}'"
            )
    for path in (output, mcap, rrd):
        if path is not None:
            _check_output(path, force)
    _check_distinct([log], {"--output": output, "--mcap": mcap, "--rrd": rrd})
    if spawn:
        if rrd is None:
            raise UsageError("--spawn opens the recording: pass --rrd FILE.rrd with it")
        _check_display(rrd, instead="run without --spawn, then ")
    model = load_model(load_config(robot))
    options = EstimateOptions(
        method=method,
        swing_acc=swing_acc,
        split=split,
        start_s=start,
        end_s=end,  # type: ignore[arg-type]
        contacts=tuple(c.strip() for c in contacts.split(",")) if contacts else None,
        contact_source=contact_source,
        salvage=salvage,  # type: ignore[arg-type]
        references=rrd is not None,  # the table and the MCAP show the estimate only
    )
    start_work()
    with progress_reporter() as report:
        result = run_estimate(log, model, options, progress=report)
        write_table(output, result, overwrite=force)
        if mcap is not None:
            write_forces_mcap(mcap, result, overwrite=force)
        if rrd is not None:
            from cfest.recording import write_recording

            write_recording(rrd, result, spawn=spawn)
    err = Console(stderr=True)
    for note in result.notes:
        say(err, f"note: {note}")
    written = ", ".join(str(p) for p in (output, mcap, rrd) if p is not None)
    say(out, f"wrote {written} ({len(result.forces)} samples)")


@app.command()
def score(
    logs: Annotated[list[str], typer.Argument(help="Log files, folders or globs.")],
    robot: RobotOpt,
    method: Annotated[
        str, typer.Option(help="Comma-separated methods: paper,torque,momentum.")
    ] = "paper",
    jobs: Annotated[
        int, typer.Option("--jobs", "-j", help="Logs scored in parallel processes.")
    ] = 1,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write a JSON summary.")] = None,
    csv_out: Annotated[Path | None, typer.Option("--csv", help="Write a CSV summary.")] = None,
    report: Annotated[
        Path | None, typer.Option(help="Write a Markdown report with plots into this folder.")
    ] = None,
    fail_above: Annotated[
        list[str] | None, typer.Option(help="METRIC=VALUE: exit 1 when exceeded.")
    ] = None,
    force: ForceOpt = False,
) -> None:
    """Score estimates against force-sensor channels over many logs."""
    from cfest.batch import expand_logs, gate, score_logs
    from cfest.progress import progress_reporter
    from cfest.report import render_table, write_csv, write_json, write_markdown

    methods = tuple(m.strip() for m in method.split(","))
    for i, m in enumerate(methods):
        check_choice("--method", m, ("paper", "torque", "momentum"))
        if m in methods[:i]:
            raise UsageError(f"--method: '{m}' is given twice")
    if jobs < 1:
        raise UsageError(f"--jobs must be >= 1, found {jobs}")
    for path in (json_out, csv_out):
        if path is not None:
            _check_output(path, force)
    if report is not None:
        _check_report_folder(report, force)
    paths = expand_logs(logs)
    _check_distinct(paths, {"--json": json_out, "--csv": csv_out, "--report": report})
    gate([], fail_above or [])  # validates the rules before the work starts
    start_work()
    with progress_reporter() as progress:
        batch = score_logs(paths, robot, methods, jobs, progress=progress)
    render_table(batch, out)
    if json_out is not None:
        write_json(batch, json_out)
    if csv_out is not None:
        write_csv(batch, csv_out)
    if report is not None:
        write_markdown(batch, report)
    violated = gate(batch, fail_above or [])
    for rule in violated:
        say(Console(stderr=True), f"error: gate failed: {rule}")
    if violated or batch.failed:
        raise typer.Exit(1)


@app.command()
def view(recording: Annotated[Path, typer.Argument(help="A .rrd file written by cfest.")]) -> None:
    """Open a Rerun recording in the viewer."""
    import subprocess

    from cfest.recording import RERUN_VERSION, viewer_command

    start_work()
    if recording.is_dir():
        raise UsageError(f"recording '{recording}' is a folder; expected an .rrd file")
    if not recording.is_file():
        raise UsageError(f"recording '{recording}' does not exist")
    try:
        with recording.open("rb") as f:
            head = f.read(len(RRD_MAGIC))
    except OSError as err:
        raise UsageError(f"cannot read recording '{recording}': {err.strerror or err}") from err
    if head != RRD_MAGIC:
        raise UsageError(
            f"'{recording}' is not a Rerun recording: an .rrd starts with '{RRD_MAGIC.decode()}'"
        )
    _check_display(recording)
    command = viewer_command(recording)
    if command is None:
        raise OutputError(
            f"no Rerun viewer found; install the matching one with 'pip install rerun-sdk=={RERUN_VERSION}' "
            f"and run 'rerun {recording}'"
        )
    subprocess.Popen(command)


def _check_display(recording: Path, instead: str = "") -> None:
    """Raises OutputError where the viewer would have no screen (Linux without X or Wayland);
    the message says what to do `instead`, then how to open the recording elsewhere."""
    from cfest.recording import RERUN_VERSION

    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        raise OutputError(
            f"no display to open the viewer on; {instead}copy '{recording}' to a machine with a "
            f"screen and run 'rerun {recording}' there (Rerun viewer {RERUN_VERSION})"
        )


def _check_output(path: Path, force: bool, folder: bool = False) -> None:
    """Check, before the work, that the output `path` (a file, or a `folder`: a ROS 2 bag) can
    be written, by the rules the writer applies (`cfest.logs.atomic.check_target`)."""
    from cfest.logs.atomic import check_target

    check_target(path, force, folder=folder)
    if path.is_dir() and not folder:
        raise OutputError(
            f"output '{path}' is a directory; cfest writes a file there and replaces only a file"
        )
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"cannot write '{path}': folder '{parent}' does not exist")
    if not os.access(parent, os.W_OK):
        raise OutputError(f"cannot write '{path}': folder '{parent}' is not writable")


def _check_report_folder(folder: Path, force: bool) -> None:
    """Check, before the work, that `folder` can take a report: a folder, made if missing in
    an existing one, whose report.md is replaced only with --force."""

    if folder.exists() and not folder.is_dir():
        raise OutputError(f"--report '{folder}' is a file; expected a folder (made if missing)")
    _check_output(folder / "report.md" if folder.is_dir() else folder, force)


def _check_distinct(logs: list[Path], outputs: dict[str, Path | None]) -> None:
    """Refuse an output that is (or is inside) a log being read, or that another output names:
    even with --force, writing it would replace the log, or one output would replace another."""
    from cfest.logs.formats import bag_of

    sources = [bag_of(p).resolve() for p in logs]  # a bag's metadata.yaml: the whole bag
    seen: dict[Path, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        where = path.resolve()
        if any(where == s or s in where.parents for s in sources):
            raise UsageError(f"{option} '{path}' is a log being read; write it elsewhere")
        if where in seen:
            raise UsageError(
                f"{option} '{path}' is also the path of {seen[where]}; give each output its own"
            )
        seen[where] = option


MMAP_THRESHOLD = 8 * 1024 * 1024  # arrays above this get their own pages, returned when freed
TRIM_THRESHOLD = MMAP_THRESHOLD  # free heap kept at the top for the next arrays, at most


def return_freed_memory() -> None:
    """Have glibc's allocator give the memory of freed large arrays back to the OS,
    and keep some for the arrays that follow.

    glibc raises its mmap threshold each time a large block is freed, up to
    32 MB, and serves later arrays below it from the heap, which does not
    shrink: a long log's 20 MB temporaries then stay resident after use. A
    fixed 8 MB threshold keeps those in their own mappings, returned when
    freed, while arrays the size of a 10-minute log's column (4.8 MB) come from
    the heap. Fixing the threshold also fixes glibc's trim threshold, at
    128 kB: each such column freed at the heap's top would go back to the OS
    and the next be faulted in afresh, a page fault per 4 kB (about 0.4 s of a
    10-minute log's estimate). Up to 8 MB of free heap is kept instead (some
    7 MB more peak). Elsewhere (no glibc) this does nothing.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, MMAP_THRESHOLD)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, TRIM_THRESHOLD)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


def quiet_start_up() -> None:
    """Hold the garbage collector off while the command starts (`start_work` resumes it).

    The start-up's imports (numba, pinocchio, pyarrow, typer) make some 10^5
    objects that live as long as the process. The collector, run as they
    appear, finds no garbage among them but costs 0.1-0.2 s of a command.
    """
    gc.disable()


def start_work() -> None:
    """Resume the garbage collector, without the objects made so far.

    Those are frozen: later collections skip them, also in forked estimate
    workers, whose pages they then stay shared with.
    """
    gc.freeze()
    gc.enable()


def one_blas_thread() -> None:
    """Keep OpenBLAS (numpy's, scipy's) to one thread, unless the user chose a count.

    cfest spreads its own work over the cores (forked estimate workers, the
    filters' and the reader's threads); BLAS threads on top only spin against
    them: on a 10-minute log they cost about 0.8 s of CPU for no gain. The
    library reads the variable when it loads, so this works only before numpy
    is imported, as it is at the command's start; later it does nothing.
    """
    if "numpy" not in sys.modules:
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


class DeferredImports(importlib.abc.MetaPathFinder):
    """Import numpy.f2py and numpy.testing when first used, not when merely listed.

    scipy, which numba's BLAS check and filterpy's models import, copies
    numpy's namespace by getting every public name, and so imports numpy's
    Fortran wrapper generator and test tools (with unittest): about 0.1 s of
    every command, for modules no command uses. While this finder is on
    `sys.meta_path`, those two are made as lazy modules
    (`importlib.util.LazyLoader`): listed, they stay empty; their first
    attribute access runs them as usual.
    """

    NAMES = frozenset({"numpy.f2py", "numpy.testing"})

    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name not in self.NAMES:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is not None and hasattr(spec.loader, "exec_module"):  # as LazyLoader needs
            spec.loader = importlib.util.LazyLoader(spec.loader)
        return spec


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    Numerical warnings (overflow, invalid values: a log holding extreme values)
    are collected, not printed: a failed run shows only its error line, a
    finished one a single note about them. Cached kernels load the quick way
    (`fast_kernel_loads`).
    """
    one_blas_thread()
    return_freed_memory()
    collecting, frozen = gc.isenabled(), gc.get_freeze_count()
    quiet_start_up()
    deferred = DeferredImports()
    sys.meta_path.insert(0, deferred)
    try:
        with warnings.catch_warnings(record=True) as caught, fast_kernel_loads():
            warnings.simplefilter("always", RuntimeWarning)
            code = _run(argv)
    finally:  # as it was: `main` may run in-process (tests, scripts)
        sys.meta_path.remove(deferred)
        if not frozen:
            gc.unfreeze()
        (gc.enable if collecting else gc.disable)()
    numeric = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    for w in caught:
        if w not in numeric:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    if numeric and code == 0:
        first = numeric[0]
        sys.stderr.write(
            f"note: {len(numeric)} numerical warning(s), first '{first.message}' at "
            f"{Path(first.filename).name}:{first.lineno}; the log may hold extreme values\n"
        )
    return code


def entry() -> None:
    """The ``cfest`` command: `main`, then exit without the interpreter's teardown.

    Every output is written and closed when `main` returns (tables and MCAP by
    atomic rename, recordings flushed and disconnected). Tearing down numba's
    LLVM, scipy and pinocchio and freeing the estimate's arrays would take about
    0.5 s more after a long log, for nothing.
    """
    code = main()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing left to say
            pass
    os._exit(code)


INTERRUPTED, INTERRUPTED_CODE = "interrupted; no output is left half-written", 130


def _run(argv: list[str] | None) -> int:
    try:  # typer >= 0.25 vendors click
        from typer._click.exceptions import ClickException
    except ImportError:  # pragma: no cover - older typer on click
        from click.exceptions import ClickException

    command = typer.main.get_command(app)
    try:
        code = command.main(args=argv, prog_name="cfest", standalone_mode=False)
    except CfestError as err:
        _error(str(err))
        return err.exit_code
    except ClickException as err:
        _error(err.format_message())
        return 2
    except typer.Exit as err:
        return int(err.exit_code or 0)
    except (typer.Abort, KeyboardInterrupt):  # Ctrl-C, as click on older typer reports it
        _error(INTERRUPTED)
        return INTERRUPTED_CODE
    except Exception as err:  # a bug: keep the user's terminal clean, say how to see more
        if os.environ.get("CFEST_DEBUG"):
            raise
        _error(
            f"unexpected {type(err).__name__}: {err} (rerun with CFEST_DEBUG=1 for details; please report it)"
        )
        return 1
    if code == INTERRUPTED_CODE:  # typer >= 0.25 turns Ctrl-C into this exit code, silently
        _error(INTERRUPTED)
    return code if isinstance(code, int) else 0


def _error(message: str) -> None:
    first, *rest = message.strip().splitlines() or [""]
    sys.stderr.write(f"error: {first}{' ' + ' '.join(s.strip() for s in rest) if rest else ''}\n")


if __name__ == "__main__":
    entry()
