"""Scoring many logs: find them, estimate and score each, aggregate and gate.

`score_logs` runs `cfest.pipeline.run_estimate` and `cfest.scoring.score_estimate`
for every log and method, in this process or in ``jobs`` worker processes. A
worker receives only paths and the config path and loads the model itself, so
it works under the ``spawn`` start method; results are put back in input
order, so a parallel run returns exactly what a serial one does. A log that
fails becomes an entry carrying its error message while the others finish.
"""

from __future__ import annotations

import glob
import math
import multiprocessing
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from cfest.config import load_config
from cfest.errors import CfestError, UsageError, closest
from cfest.model import RobotModel, load_model
from cfest.pipeline import EstimateOptions, run_estimate
from cfest.report import PlotTrace, plot_trace
from cfest.scoring import AXES, TOTAL, WINDOWS, LogScore, score_estimate

LOG_SUFFIXES = (".mcap", ".bag", ".csv")
METHODS = ("paper", "torque", "momentum")
GATE_METRICS = ("rmse", "rmse_pct", "mae", "mae_pct", "bias", "bias_pct", "max_abs", "max_abs_pct")
# Worst over logs: the largest error, the lowest correlation, R² and sample count.
_LOWER_IS_WORSE = ("correlation", "r2", "n")

Progress = Callable[[str, float], None]


@dataclass(frozen=True, slots=True)
class LogEntry:
    """One log scored with one method: a score, or the error that stopped it."""

    path: Path
    method: str
    score: LogScore | None = None
    error: str | None = None


@dataclass(frozen=True, slots=True)
class BatchScore:
    """The scores of many logs.

    Attributes:
        robot: The robot's name.
        weight: Its body weight [N].
        methods: The estimators run on every log.
        entries: One per log and method, logs in input order, methods in `methods` order.
        traces: Plot data per scored entry, when asked for.
    """

    robot: str
    weight: float
    methods: tuple[str, ...]
    entries: tuple[LogEntry, ...]
    traces: tuple[PlotTrace, ...] = ()

    @property
    def failed(self) -> tuple[LogEntry, ...]:
        """Entries that carry an error."""
        return tuple(e for e in self.entries if e.error is not None)

    def aggregate(self, method: str) -> dict[str, dict[str, float]]:
        """``mean`` and ``worst`` over the scored logs of one method, by flat key.

        Keys are `LogScore.flat`'s. The mean ignores NaN (an empty window); the
        worst is the largest error, the bias of largest magnitude and the lowest
        correlation, R² and sample count. NaN where no log has a value.
        """
        flats = [e.score.flat() for e in self.entries if e.method == method and e.score]
        keys = list(dict.fromkeys(k for flat in flats for k in flat))
        mean, worst = {}, {}
        for key in keys:
            values = [f[key] for f in flats if key in f and not math.isnan(f[key])]
            mean[key] = sum(values) / len(values) if values else math.nan
            worst[key] = _worst(key, values)
        return {"mean": mean, "worst": worst}


def _worst(key: str, values: list[float]) -> float:
    if not values:
        return math.nan
    metric = key.rsplit(".", 1)[-1]
    if metric in _LOWER_IS_WORSE:
        return min(values)
    if metric.startswith("bias"):
        return max(values, key=abs)
    return max(values)


def expand_logs(args: Sequence[str]) -> list[Path]:
    """The logs named by files, directories and glob patterns, in argument order.

    An existing file is taken as it is; a directory that holds ``metadata.yaml``
    is a ROS 2 bag; any other directory is searched recursively for ``*.mcap``,
    ``*.bag``, ``*.csv`` files and ROS 2 bag directories (files inside a bag
    directory belong to the bag). A glob pattern's matches are taken the same
    way, but a matched file must have a log suffix. Duplicates are dropped.

    Raises:
        UsageError: An argument matches no log.
    """
    found: dict[Path, None] = {}
    for arg in args:
        if Path(arg).exists():
            logs = _logs_in(Path(arg))
        else:
            matches = [Path(m) for m in sorted(glob.glob(arg, recursive=True))]
            logs = [log for m in matches for log in (_logs_in(m) if m.is_dir() else _log_file(m))]
        if not logs:
            what = "an empty folder" if Path(arg).is_dir() else "nothing"
            raise UsageError(
                f"'{arg}' matches {what}; expected log files ({', '.join(LOG_SUFFIXES)}), "
                "ROS 2 bag folders or folders holding them"
            )
        found.update(dict.fromkeys(logs))
    return list(found)


def _log_file(path: Path) -> list[Path]:
    """[path] for a log file outside a ROS 2 bag folder, else []."""
    inside_bag = (path.parent / "metadata.yaml").is_file()
    return [path] if path.suffix.lower() in LOG_SUFFIXES and not inside_bag else []


def _logs_in(path: Path) -> list[Path]:
    if path.is_file():
        return [path]
    if not path.is_dir():
        return []
    if (path / "metadata.yaml").is_file():
        return [path]
    out: list[Path] = []
    for child in sorted(path.iterdir()):
        out.extend(_logs_in(child) if child.is_dir() else _log_file(child))
    return out


def score_logs(
    paths: Sequence[str | Path],
    robot_config_path: str | Path,
    methods: Sequence[str] = ("paper",),
    jobs: int = 1,
    progress: Progress | None = None,
    traces: bool = True,
) -> BatchScore:
    """Estimate and score every log with every method.

    Args:
        paths: The logs (`expand_logs`).
        robot_config_path: The robot.toml (or its folder); each worker loads it.
        methods: Estimators, from `METHODS`.
        jobs: Worker processes; 1 runs in this process.
        progress: Called after each log with ``("score", fraction of logs done)``,
            the `cfest.progress` reporter's signature.
        traces: Keep each scored entry's plot data (`BatchScore.traces`).

    Raises:
        UsageError: An unknown method or jobs < 1.
        ConfigError, ModelMismatch: The robot config or its URDF is unusable.
    """
    methods = tuple(methods)
    for method in methods:
        if method not in METHODS:
            known = ", ".join(METHODS)
            raise UsageError(
                f"unknown method '{method}'; methods: {known}{closest(method, METHODS)}"
            )
    if jobs < 1:
        raise UsageError(f"jobs must be at least 1, found {jobs}")
    config_path = str(Path(robot_config_path).resolve())
    robot = _load_robot(config_path)
    paths = [Path(p) for p in paths]
    args = [(str(p), config_path, methods, traces) for p in paths]
    if jobs == 1 or len(paths) <= 1:
        results = _run_serial(args, progress)
    else:
        results = _run_parallel(args, paths, jobs, progress)
    entries = tuple(e for log_entries, _ in results for e in log_entries)
    kept = tuple(t for _, log_traces in results for t in log_traces)
    return BatchScore(robot.config.name, robot.weight, methods, entries, kept)


_Result = tuple[list[LogEntry], list[PlotTrace]]


def _run_serial(args: list[tuple], progress: Progress | None) -> list[_Result]:
    results = []
    for i, arg in enumerate(args):
        results.append(_score_log(*arg))
        if progress is not None:
            progress("score", (i + 1) / len(args))
    return results


def _run_parallel(
    args: list[tuple], paths: list[Path], jobs: int, progress: Progress | None
) -> list[_Result]:
    results: list[_Result | None] = [None] * len(args)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(jobs, len(args)), mp_context=context) as pool:
        futures = {pool.submit(_score_log, *arg): i for i, arg in enumerate(args)}
        for done, future in enumerate(as_completed(futures), start=1):
            i = futures[future]
            try:
                results[i] = future.result()
            except Exception as err:  # the worker process died (BrokenProcessPool)
                message = f"worker process failed: {type(err).__name__}: {err}"
                results[i] = ([LogEntry(paths[i], m, error=message) for m in args[i][2]], [])
            if progress is not None:
                progress("score", done / len(args))
    return [r for r in results if r is not None]


@lru_cache(maxsize=4)
def _load_robot(config_path: str) -> RobotModel:
    """The model of a config, loaded once per process."""
    return load_model(load_config(config_path))


def _score_log(path: str, config_path: str, methods: tuple[str, ...], traces: bool) -> _Result:
    """Score one log with each method; a failure becomes the entry's error (worker entry point)."""
    entries, kept = [], []
    for method in methods:
        try:
            result = run_estimate(path, _load_robot(config_path), EstimateOptions(method=method))
            score = score_estimate(result)
            trace = plot_trace(result) if traces else None
        except CfestError as err:
            entries.append(LogEntry(Path(path), method, error=str(err)))
            continue
        except Exception as err:  # a bug in one log must not stop the batch
            entries.append(LogEntry(Path(path), method, error=f"{type(err).__name__}: {err}"))
            continue
        entries.append(LogEntry(Path(path), method, score=score))
        kept.extend([trace] if trace is not None else [])
    return entries, kept


def gate(batch: BatchScore | None, rules: Sequence[str]) -> list[str]:
    """Check ``--fail-above`` rules; return a message per violated rule and method.

    A rule is ``METRIC=VALUE``. METRIC is a bare error metric (`GATE_METRICS`),
    meaning ``headline.total.norm.METRIC``, or the dotted path
    ``[mean.|worst.][tracking.]WINDOW.TARGET[.AXIS].METRIC`` with AXIS x, y, z
    or norm (default). ``worst`` (default) checks the worst log, ``mean`` the
    mean over logs; bias is compared by magnitude. A rule is violated when the
    value exceeds VALUE, when no log has a value (e.g. an empty window), or when
    a log failed to score: a gate does not pass what it could not check.

    Called with no batch (None or ``[]``) it only validates the rules, before the work.

    Raises:
        UsageError: A rule does not parse or names an unknown window, target, axis or metric.
    """
    if not isinstance(batch, BatchScore):
        for rule in rules:
            _parse_rule(rule, None)
        return []
    scored = [e.score for e in batch.entries if e.score is not None]
    targets = {TOTAL} | {t for s in scored for t in s.accuracy.get("headline", {})}
    parsed = [_parse_rule(rule, targets if scored else None) for rule in rules]
    aggregates = {method: batch.aggregate(method) for method in batch.methods}
    violations = []
    for rule, stat, key, limit in parsed:
        for method in batch.methods:
            failed = [e for e in batch.failed if e.method == method]
            if failed:
                violations.append(
                    f"{rule}: {len(failed)} {method} log(s) failed to score, e.g. {failed[0].path}"
                )
                continue
            value = aggregates[method][stat].get(key, math.nan)
            if math.isnan(value):
                violations.append(f"{rule}: {key} has no value for method {method}")
            elif abs(value) > limit:
                where = f" ({_worst_log(batch, method, key)})" if stat == "worst" else ""
                violations.append(f"{rule}: {method} {stat} {key} = {value:.4g} > {limit:g}{where}")
    return violations


def _worst_log(batch: BatchScore, method: str, key: str) -> Path:
    scored = [e for e in batch.entries if e.method == method and e.score]
    return max(scored, key=lambda e: abs(e.score.flat().get(key, 0.0)) if e.score else 0.0).path


def _parse_rule(rule: str, targets: set[str] | None) -> tuple[str, str, str, float]:
    """(rule, stat, flat key, limit) of one ``METRIC=VALUE`` rule; targets None: any."""
    names = ", ".join(sorted(targets)) if targets else "total or a contact"

    def bad(reason: str) -> UsageError:
        return UsageError(
            f"bad --fail-above rule '{rule}': {reason}; expected METRIC=VALUE, METRIC one of "
            f"{', '.join(GATE_METRICS)} or [mean.|worst.][tracking.]WINDOW.TARGET[.AXIS].METRIC "
            f"(windows: {', '.join(WINDOWS)}; targets: {names}; axes: {', '.join(AXES)})"
        )

    name, sep, value = rule.partition("=")
    if not sep:
        raise bad("no '='")
    try:
        limit = float(value)
    except ValueError:
        limit = math.nan
    if not math.isfinite(limit):
        raise bad(f"VALUE '{value}' is not a finite number")
    parts = name.strip().split(".")
    stat = parts.pop(0) if parts[0] in ("mean", "worst") and len(parts) > 1 else "worst"
    prefix = parts.pop(0) + "." if parts and parts[0] == "tracking" else ""
    if len(parts) == 1:
        parts = ["headline", TOTAL, *parts]
    if len(parts) == 3:
        parts.insert(2, "norm")
    if len(parts) != 4:
        raise bad(
            f"METRIC '{name}' has {len(parts)} dotted parts besides mean., worst. and tracking.; "
            "expected 1, 3 or 4"
        )
    window, target, axis, metric = parts
    for kind, part, choices in (
        ("metric", metric, GATE_METRICS),
        ("window", window, WINDOWS),
        ("axis", axis, AXES),
        ("target", target, targets),
    ):
        if choices is not None and part not in choices:
            raise bad(f"{kind} '{part}' is unknown{closest(part, choices)}")
    return rule, stat, prefix + ".".join(parts), limit
