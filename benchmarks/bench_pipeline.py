"""Benchmark: the whole estimate of a 10-minute log, stage by stage, against three yardsticks.

Logs (`long_logs`, cached): the bundled biped jogging and the 12-joint
quadruped's routine, 10 minutes at 1 kHz each, realistic sensors, MCAP.
For each, in one process:

* **stages**: `cfest.pipeline.run_estimate` timed per stage through its
  progress callback (read = scan + decode, align, filter = both contact
  passes' reconstruction, estimate = both passes' eq. 25), then
  `cfest.outputs.write_table` (Parquet). End to end is run_estimate +
  write_table, what ``cfest estimate -o x.parquet`` does after loading the
  model (it reads no reference channels: force sensors, desired forces, ground
  truth); for the biped the real command is timed too. Then
  `cfest.recording.write_recording` (record), on an estimate that read the
  reference channels, as ``cfest estimate --rrd`` does.
* **peak memory**: the resident-set high-water mark above the resident size
  at the start, reset at each stage boundary (Linux ``/proc/self/clear_refs``;
  elsewhere only the whole run's ``ru_maxrss``). Chosen over tracemalloc
  because it costs nothing (same run as the times), and counts what
  tracemalloc misses: pinocchio's, zstd's and the allocator's native memory.
  Forked estimate workers are reported apart (their ``ru_maxrss``, which also
  counts the pages they share with the parent). The peak of the end-to-end
  stages is divided by the size of the decoded arrays (every field and stamp of
  every stream `read_log` returns for the estimate).
* **I/O floor**: iterating, with the mcap library, the raw records of the
  topics the estimate reads (`cfest.pipeline.needed_topics`), decoding nothing.
* **naive pipeline**: per-message decoding into Python objects (rosbags'
  ``deserialize_cdr``), filterpy's per-step Kalman filter and RTS smoother on
  each joint (`bench_filter.filterpy_run`) and dense eq. (25) with ``np.linalg``
  at every sample (`cfest.oracle.estimate_forces_dense`), twice for the two
  contact passes. Timed on the first `--slice` seconds and scaled linearly to
  the log (each part is a loop per message or sample). What it shares with
  cfest (alignment, base motion, contact passes, output) is cfest's own code,
  its full-log time taken from the stage times.
* **real time**: the log's duration over the end-to-end time.

    python benchmarks/bench_pipeline.py                 # 10-minute logs (first run simulates)
    python benchmarks/bench_pipeline.py --short         # 20 s logs, CI smoke run
    python benchmarks/bench_pipeline.py --json out.json

Nothing is asserted about time.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from bench_filter import filterpy_run
from long_logs import BIPED_ROBOT, LONG_S, REUSE_HELP, BenchLog, biped_log, quadruped_log
from mcap.reader import make_reader

import cfest as cfest_package
from cfest.cli import return_freed_memory
from cfest.contact_state import touchdown_windows
from cfest.filtering import kinematic_model, smooth_shared
from cfest.logs import read_log
from cfest.logs.messages import SPECS, _message_values
from cfest.logs.records import normalize_msgtype
from cfest.logs.typestores import typestore_from_definitions
from cfest.oracle import estimate_forces_dense
from cfest.outputs import write_table
from cfest.pipeline import EstimateOptions, EstimateResult, needed_topics, run_estimate
from cfest.reconstruct import noise_figures, reconstruct_state
from cfest.recording import write_recording
from cfest.references import reference_acceleration
from cfest.timerange import crop_signals

STAGES = ("read", "align", "filter", "estimate", "write", "record")
ESTIMATE = EstimateOptions(references=False)  # what `cfest estimate -o x.parquet` reads
CLEAR_REFS = Path("/proc/self/clear_refs")


class Memory:
    """Resident-set high-water mark above a baseline, resettable where Linux allows."""

    def __init__(self) -> None:
        self.resettable = CLEAR_REFS.exists() and os.access(CLEAR_REFS, os.W_OK)
        self.base = self._status("VmRSS") if self.resettable else self._maxrss()

    @staticmethod
    def _status(key: str) -> int:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
        return 0

    @staticmethod
    def _maxrss() -> int:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024

    def reset(self) -> None:
        if self.resettable:
            CLEAR_REFS.write_text("5")

    def peak(self) -> int:
        """Peak resident bytes above the baseline since the last reset [bytes]."""
        high = self._status("VmHWM") if self.resettable else self._maxrss()
        return max(high - self.base, 0)


class StageClock:
    """A progress callback that charges wall time and peak memory to the stage reported."""

    def __init__(self, memory: Memory) -> None:
        self.memory, self.seconds, self.peak = memory, dict.fromkeys(STAGES, 0.0), {}
        self.last = time.perf_counter()
        memory.reset()

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.perf_counter()
        self.seconds[stage] = self.seconds.get(stage, 0.0) + now - self.last
        self.peak[stage] = max(self.peak.get(stage, 0), self.memory.peak())
        self.memory.reset()
        self.last = time.perf_counter()

    def time(self, stage: str, fn: Any) -> Any:
        self.last = time.perf_counter()
        out = fn()
        self(stage, 1.0)
        return out


def io_floor(path: Path, topics: list[str]) -> tuple[float, int]:
    """Seconds to iterate the raw records of `topics` with the mcap library, and their count."""
    start, count = time.perf_counter(), 0
    with path.open("rb") as f:
        for _ in make_reader(f).iter_messages(topics=topics, log_time_order=False):
            count += 1
    return time.perf_counter() - start, count


def decoded_bytes(log: Any) -> int:
    """Bytes of every array of every decoded stream (fields and stamps)."""
    total = 0
    for stream in log.streams.values():
        arrays = [stream.log_time_ns, stream.header_stamp_ns, *stream.fields.values()]
        total += sum(np.asarray(a).nbytes for a in arrays if a is not None)
    return total


def naive_read(path: Path, topics: list[str], seconds: float) -> float:
    """Seconds to decode the first `seconds` of `topics` message by message into Python objects."""
    start = time.perf_counter()
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        defs = [
            (normalize_msgtype(s.name), "msg", s.data.decode()) for s in summary.schemas.values()
        ]
        store = typestore_from_definitions(defs, ros1=False, source=str(path))
        t0 = summary.statistics.message_start_time
        columns: dict[tuple[str, str], list[np.ndarray]] = {}
        for schema, channel, message in reader.iter_messages(
            topics=topics, ending_before=t0 + round(seconds * 1e9), log_time_order=False
        ):
            msgtype = normalize_msgtype(schema.name)
            msg = store.deserialize_cdr(message.data, msgtype)
            for spec in SPECS[msgtype].fields:
                columns.setdefault((channel.topic, spec.name), []).append(
                    _message_values(msg, spec)
                )
        {k: np.array(v) for k, v in columns.items()}
    return time.perf_counter() - start


def naive_filter_and_estimate(result: EstimateResult, seconds: float) -> dict[str, float]:
    """Seconds of the naive joint filter and dense eq. (25) on the first `seconds`, one pass each."""
    robot, signals = result.robot, crop_signals(result.signals, 0.0, seconds)
    n = len(signals)
    noise = noise_figures(robot)
    dt = float(np.median(np.diff(signals.stamp_ns))) * 1e-9
    kf = kinematic_model(3, dt, noise.joint_jerk, noise.joint_position)
    P0 = np.diag([1.0, 10.0**2, 1000.0**2])
    x0 = np.zeros((signals.joint_position.shape[1], 3))
    x0[:, 0] = signals.joint_position[0]
    start = time.perf_counter()
    filterpy_run(kf, x0, P0, signals.joint_position)
    t_filterpy = time.perf_counter() - start
    kf.P = P0.copy()
    start = time.perf_counter()
    smooth_shared(kf, x0, signals.joint_position)
    t_vectorized_joints = time.perf_counter() - start
    contact = result.forces.contact[:n]
    start = time.perf_counter()
    state = reconstruct_state(signals, robot, contact)
    t_base = max(time.perf_counter() - start - t_vectorized_joints, 0.0)
    swing = reference_acceleration(signals).acceleration
    start = time.perf_counter()
    estimate_forces_dense(robot, state.q, state.v, state.a, contact, swing)
    t_dense = time.perf_counter() - start
    touchdown_windows(contact, signals.stamp_ns, robot.config.windows.touchdown_s)
    return {
        "filterpy_joints": t_filterpy,
        "base_motion": t_base,
        "dense_eq25": t_dense,
        "samples": n,
    }


def run_fast(log: BenchLog, folder: Path, record: bool) -> tuple[StageClock, EstimateResult]:
    """The estimate and its Parquet table, timed per stage, then its recording.

    End to end is what ``cfest estimate -o x.parquet`` does: it reads no
    reference channels (`ESTIMATE`). The recording shows them, so it is timed on
    an estimate that read them, as ``cfest estimate --rrd`` does; its stage is
    the recording alone.
    """
    memory = Memory()
    clock = StageClock(memory)
    result = run_estimate(log.path, log.robot, ESTIMATE, progress=clock)
    clock.time("write", lambda: write_table(folder / f"{log.name}.parquet", result, overwrite=True))
    if record:
        del result
        result = run_estimate(log.path, log.robot, EstimateOptions(references=True))
        clock.memory.reset()
        clock.time("record", lambda: write_recording(folder / f"{log.name}.rrd", result))
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    clock.peak["workers"] = children
    return clock, result


def cli_seconds(log: BenchLog, folder: Path, runs: int) -> list[float]:
    """Wall times of `runs` runs of the real ``cfest estimate ... -o x.parquet`` command
    (Python start and imports included).

    cfest's modules are byte-compiled first, as ``pip install`` does for a regular
    install: an editable install under ``PYTHONDONTWRITEBYTECODE`` (set on some
    machines) would otherwise compile every module again at each start (~0.5 s).
    """
    package = Path(cfest_package.__file__).parent
    subprocess.run([sys.executable, "-m", "compileall", "-q", str(package)], check=True)
    cfest = Path(sys.executable).with_name("cfest")
    command = [str(cfest), "estimate", str(log.path), "--robot", str(BIPED_ROBOT)]
    command += ["-o", str(folder / "cli.parquet"), "--force"]
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        times.append(time.perf_counter() - start)
    return times


def bench(log: BenchLog, slice_s: float, folder: Path, record: bool, cli: int) -> dict[str, Any]:
    required, optional = needed_topics(log.robot, ESTIMATE)
    with log.path.open("rb") as f:
        present = {c.topic for c in make_reader(f).get_summary().channels.values()}
    topics = [t for t in [*required, *optional] if t in present]
    floor, messages = io_floor(log.path, topics)
    decoded = decoded_bytes(read_log(log.path, required, optional=optional))
    clock, result = run_fast(log, folder, record)
    s = clock.seconds
    end_to_end = s["read"] + s["align"] + s["filter"] + s["estimate"] + s["write"]
    slice_s = min(slice_s, log.duration_s)
    scale = log.duration_s / slice_s
    t_read = naive_read(log.path, topics, slice_s) * scale
    parts = naive_filter_and_estimate(result, slice_s)
    t_naive = (
        t_read
        + s["align"]
        + 2 * scale * (parts["filterpy_joints"] + parts["base_motion"] + parts["dense_eq25"])
        + s["write"]
    )
    peak = max(v for k, v in clock.peak.items() if k not in ("workers", "record"))
    cli_runs = cli_seconds(log, folder, cli) if cli else []
    cli_s = float(np.median(cli_runs)) if cli_runs else None
    figures = {
        "log": log.name,
        "path": str(log.path),
        "duration_s": log.duration_s,
        "samples": len(result.forces),
        "messages": messages,
        "stage_s": s,
        "stage_peak_mb": {k: v / 1e6 for k, v in clock.peak.items()},
        "end_to_end_s": end_to_end,
        "cli_s": cli_s,
        "cli_runs_s": cli_runs,
        "io_floor_s": floor,
        "naive_s": t_naive,
        "naive_parts_s": {
            "read": t_read,
            **{k: 2 * scale * parts[k] for k in ("filterpy_joints", "base_motion", "dense_eq25")},
        },
        "naive_slice_s": slice_s,
        "decoded_mb": decoded / 1e6,
        "memory": "resident-set high-water mark above the start (clear_refs)"
        if Memory().resettable
        else "ru_maxrss (whole run)",
    }
    figures["ratios"] = {
        "vs_io_floor": end_to_end / floor,
        "speedup_vs_naive": t_naive / end_to_end,
        "real_time_factor": log.duration_s / end_to_end,
        "peak_over_decoded": peak / max(decoded, 1),
        "cli_real_time_factor": log.duration_s / cli_s if cli_s else None,
    }
    return figures


def machine_loop_seconds() -> float:
    """Time of a fixed pure-Python loop (5 million multiply-adds): how fast the machine is
    right now, to read the other figures against (shared machines vary from run to run)."""
    start = time.perf_counter()
    total = 0
    for i in range(5_000_000):
        total += i * i
    return time.perf_counter() - start


def render(rows: list[dict[str, Any]]) -> str:
    """The compact table of the figures."""
    head = f"{'log':<10}" + "".join(f"{s:>10}" for s in STAGES) + f"{'e2e':>9}{'cli':>8}"
    lines = ["wall time [s]", head]
    for r in rows:
        cells = "".join(f"{r['stage_s'].get(s, 0.0):10.2f}" for s in STAGES)
        cli = f"{r['cli_s']:8.2f}" if r["cli_s"] is not None else f"{'-':>8}"
        lines.append(f"{r['log']:<10}{cells}{r['end_to_end_s']:9.2f}{cli}")
    for r in rows:
        if r["cli_runs_s"]:
            runs = ", ".join(f"{t:.2f}" for t in r["cli_runs_s"])
            factor = r["ratios"]["cli_real_time_factor"]
            lines.append(
                f"{r['log']}: cfest estimate, {len(r['cli_runs_s'])} runs [s]: {runs}; "
                f"median {r['cli_s']:.2f} s = {factor:.0f}x real time"
            )
    lines += [
        "peak resident memory above the start [MB]; wrk: a forked estimate worker",
        f"{'log':<10}" + "".join(f"{s:>10}" for s in STAGES) + f"{'wrk':>9}",
    ]
    for r in rows:
        peaks = r["stage_peak_mb"]
        cells = "".join(f"{peaks.get(s, 0.0):10.0f}" for s in STAGES)
        lines.append(f"{r['log']:<10}{cells}{peaks.get('workers', 0.0):9.0f}")
    lines.append(
        f"{'log':<10}{'samples':>9}{'decoded':>9}{'floor s':>9}{'naive s':>9}"
        f"{'e2e/floor':>10}{'naive/e2e':>10}{'x real':>8}{'peak/dec':>9}"
    )
    for r in rows:
        q = r["ratios"]
        lines.append(
            f"{r['log']:<10}{r['samples']:9d}{r['decoded_mb']:8.0f}M{r['io_floor_s']:9.1f}"
            f"{r['naive_s']:9.0f}{q['vs_io_floor']:10.2f}{q['speedup_vs_naive']:10.1f}"
            f"{q['real_time_factor']:8.1f}{q['peak_over_decoded']:9.2f}"
        )
    return "\n".join(lines)


def main() -> None:
    return_freed_memory()  # as `cfest` does (`cfest.cli.main`)
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="20 s logs (CI smoke run)")
    parser.add_argument("--slice", type=float, default=30.0, help="naive pipeline's slice [s]")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--no-record", action="store_true", help="skip the recording stage")
    parser.add_argument("--no-cli", action="store_true", help="skip timing the real command")
    parser.add_argument("--cli-runs", type=int, default=5, help="runs of the real command (median)")
    parser.add_argument("--only", choices=("biped", "quadruped"), help="one log only")
    parser.add_argument("--reuse", action="store_true", help=REUSE_HELP)
    args = parser.parse_args()
    before = machine_loop_seconds()
    duration = 20.0 if args.short else LONG_S
    slice_s = min(args.slice, 5.0) if args.short else args.slice
    makers = {"biped": biped_log, "quadruped": quadruped_log}
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, make in makers.items():
            if args.only in (None, name):
                log = make(duration, args.reuse)
                cli = 0 if name != "biped" or args.no_cli else 1 if args.short else args.cli_runs
                rows.append(bench(log, slice_s, Path(tmp), not args.no_record, cli))
    loop = (before, machine_loop_seconds())
    print(
        f"{os.cpu_count()} CPUs, naive pipeline timed on {slice_s:g} s and scaled linearly; "
        f"machine speed: a 5M-step Python loop took {loop[0]:.2f} s before, {loop[1]:.2f} s after"
    )
    print(render(rows))
    if args.json:
        args.json.write_text(
            json.dumps({"machine_loop_s": loop, "logs": rows}, indent=2, default=float)
        )


if __name__ == "__main__":
    main()
