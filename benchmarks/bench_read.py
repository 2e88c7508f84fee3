"""Read speed of `cfest.logs.read_log` against merely iterating the raw records.

Writes one log of N sensor_msgs/JointState messages (12 joints, position,
velocity and effort) in each binary format, then times, in this process:

* ``iterate``: the reading library's own loop over the raw message records,
  nothing decoded (mcap's ``iter_messages``, rosbags' ``Reader.messages``);
* ``read_log``: cfest's read into arrays (vectorized fixed-layout decode);
* ``per-message``: the same read with rosbags' deserializer on every message
  (the fallback path), for comparison.

Reports each time (best of `--repeat`) and the ratio ``read_log / iterate``;
the target is at most 3 for MCAP and ROS 2 bags. ``--short`` makes a small
file for a CI smoke run; nothing about time is asserted.

``--long`` (or ``--log PATH --robot DIR``) instead times what an estimate does
first on a long log, `cfest.pipeline.read_signals`: the read (scan, decode)
and the alignment, each stage's wall time and peak resident memory above the
start (`bench_pipeline.Memory`) over the size of the decoded arrays. The
first run is a fresh process's (the compiled loops are loaded then); later
repeats reuse memory the first one touched.

    python benchmarks/bench_read.py            # 100k messages
    python benchmarks/bench_read.py --short
    python benchmarks/bench_read.py --long     # the 10-minute biped log of long_logs
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from rosbags import rosbag1, rosbag2

from cfest.config import load_config
from cfest.logs import read_log, write_log
from cfest.logs.formats import scan_log
from cfest.logs.messages import decode_stream
from cfest.model import RobotModel, load_model
from cfest.pipeline import EstimateOptions, needed_topics, read_signals
from cfest.signals import JOINT_STATE, Stream


def joint_state_stream(n: int, joints: int, rng: np.random.Generator) -> Stream:
    """N JointState messages at 1 kHz with random position, velocity, effort."""
    stamps = 1_700_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 1_000_000
    fields = {f: rng.normal(size=(n, joints)) for f in ("position", "velocity", "effort")}
    names = tuple(f"leg{j // 3}_joint{j % 3}" for j in range(joints))
    return Stream("/joint_states", JOINT_STATE, stamps + 20_000, stamps, fields, names, "base")


def iterate_mcap(path: Path) -> None:
    with path.open("rb") as f:
        for _ in make_reader(f).iter_messages(log_time_order=False):
            pass


def iterate_rosbag2(path: Path) -> None:
    with rosbag2.Reader(path) as reader:
        for _ in reader.messages():
            pass


def iterate_rosbag1(path: Path) -> None:
    with rosbag1.Reader(path) as reader:
        for _ in reader.messages():
            pass


def read_per_message(path: Path) -> None:
    scan = scan_log(path)
    for raw in scan.raws.values():
        decode_stream(raw, vectorized=False)


def best(fn: Callable[[], object], repeat: int) -> float:
    """Best wall time of `repeat` calls [s]."""
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def read_and_align(path: Path, robot: RobotModel, repeat: int) -> None:
    """Print `read_signals`' read and align stages on one log: times and peak memory."""
    from bench_pipeline import Memory, StageClock, decoded_bytes

    memory = Memory()
    runs = []
    for _ in range(repeat):
        clock = StageClock(memory)
        read_signals(path, robot, EstimateOptions(), [], clock)
        runs.append(clock)
    required, optional = needed_topics(robot, EstimateOptions())
    decoded = decoded_bytes(read_log(path, required, optional=optional))
    print(
        f"{path.name} ({path.stat().st_size / 1e6:.0f} MB), decoded arrays {decoded / 1e6:.0f} MB"
    )
    print(
        f"{'run':<6}{'read [s]':>10}{'align [s]':>11}{'total [s]':>11}{'peak read':>11}{'peak align':>12}"
    )
    for k, run in enumerate(runs):
        read, align = run.seconds["read"], run.seconds["align"]
        peaks = (run.peak["read"] / decoded, run.peak["align"] / decoded)
        print(
            f"{k + 1:<6}{read:>10.2f}{align:>11.2f}{read + align:>11.2f}{peaks[0]:>10.2f}x{peaks[1]:>11.2f}x"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="2000 messages, one repeat (CI smoke)")
    parser.add_argument("--messages", type=int, default=100_000)
    parser.add_argument("--joints", type=int, default=12)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument(
        "--long", action="store_true", help="read and align the 10-minute biped log"
    )
    parser.add_argument("--log", type=Path, help="read and align this log (with --robot)")
    parser.add_argument("--robot", type=Path, help="robot config folder for --log")
    args = parser.parse_args()
    if args.long or args.log:
        if args.log:
            read_and_align(args.log, load_model(load_config(args.robot)), args.repeat)
        else:
            from long_logs import biped_log

            bench = biped_log(reuse=True)
            read_and_align(bench.path, bench.robot, args.repeat)
        return
    n, repeat = (2000, 1) if args.short else (args.messages, args.repeat)
    stream = joint_state_stream(n, args.joints, np.random.default_rng(0))
    cases = (
        ("mcap", "log.mcap", {}, iterate_mcap),
        ("ros2-sqlite3", "bag_sqlite3", {"storage": "sqlite3"}, iterate_rosbag2),
        ("ros2-mcap", "bag_mcap", {"storage": "mcap"}, iterate_rosbag2),
        ("ros1", "log.bag", {}, iterate_rosbag1),
    )
    print(f"{n} JointState messages, {args.joints} joints, best of {repeat}")
    print(
        f"{'format':<14}{'iterate [s]':>12}{'read_log [s]':>14}{'ratio':>8}{'per-message [s]':>17}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for label, name, kwargs, iterate in cases:
            path = Path(tmp) / name
            write_log(path, [stream], **kwargs)
            log = read_log(path)
            if not np.array_equal(
                log.streams["/joint_states"].fields["position"], stream.fields["position"]
            ):
                raise SystemExit(f"{label}: read back different positions")
            base = best(lambda p=path, it=iterate: it(p), repeat)
            ours = best(lambda p=path: read_log(p), repeat)
            slow = best(lambda p=path: read_per_message(p), 1)
            print(f"{label:<14}{base:>12.3f}{ours:>14.3f}{ours / base:>8.2f}{slow:>17.3f}")


if __name__ == "__main__":
    main()
