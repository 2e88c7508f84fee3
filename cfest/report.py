"""Score reports: JSON, CSV, a Markdown report with plots, and a terminal table.

Every file is written atomically: to a temporary file in the target folder,
then renamed, so a failed run leaves no half-written report behind. Plots use
matplotlib's Agg canvas through `matplotlib.figure.Figure` (no pyplot state).
Body weight percentages are value / weight * 100; NaN (an empty window) is
``null`` in JSON and an empty cell in CSV.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cfest.errors import DataError, OutputError
from cfest.logs.atomic import atomic_output
from cfest.pipeline import EstimateResult
from cfest.scoring import (
    AXES,
    Metrics,
    frame_poses_world,
    measured_force_world,
    score_windows,
    timeline_rows,
)

if TYPE_CHECKING:
    from rich.console import Console

    from cfest.batch import BatchScore


@dataclass(frozen=True, slots=True)
class PlotTrace:
    """What a log's plot shows of one foot over a time span.

    Attributes:
        path: The log.
        method: The estimator.
        contact: The foot plotted.
        time_s: (N,) seconds since the log's first sample.
        body_height: (N,) base link height, world [m].
        estimate: (N, 3) the foot's estimated force, world [N].
        actual: (N, 3) the force sensor's, world [N]; NaN without a sensor.
        desired: (N, 3) the controller's desired force, world [N], or None.
        swing: (N,) bool, the foot is in swing (by its sensor, else the estimate's contact).
    """

    path: str
    method: str
    contact: str
    time_s: np.ndarray
    body_height: np.ndarray
    estimate: np.ndarray
    actual: np.ndarray
    desired: np.ndarray | None
    swing: np.ndarray


def plot_trace(
    result: EstimateResult, contact: str | None = None, span_s: float = 2.0
) -> PlotTrace:
    """The plot data of a result: `span_s` seconds from the middle of the log.

    Args:
        result: An estimate.
        contact: The foot to plot; None: the first reported foot with a force sensor.
        span_s: Length of the plotted span [s].
    """
    signals, forces, robot = result.signals, result.forces, result.robot
    sensed = [s.contact for s in robot.config.force_sensors if s.contact in forces.contact_names]
    name = contact or (sensed[0] if sensed else forces.contact_names[0])
    if name not in forces.contact_names:
        raise DataError(
            f"contact '{name}' is not in the estimate; contacts: {', '.join(forces.contact_names)}"
        )
    c, cs = forces.contact_names.index(name), signals.contact_names.index(name)
    rows = timeline_rows(signals.stamp_ns, forces.stamp_ns)
    time_s = (forces.stamp_ns - signals.stamp_ns[0]) * 1e-9
    mid = 0.5 * (time_s[0] + time_s[-1])
    sel = np.abs(time_s - mid) <= 0.5 * span_s
    actual = np.full((int(sel.sum()), 3), np.nan)
    swing = ~forces.contact[sel, c]
    if signals.force_sensor is not None and name in sensed:
        measured = measured_force_world(signals, robot, result.state)
        stance = score_windows(
            measured, None, signals.stamp_ns, robot.config.windows, robot.weight
        )["stance"]
        actual, swing = measured[rows[sel], cs], ~stance[rows[sel], cs]
    desired = None if signals.desired_force is None else signals.desired_force[rows[sel], cs]
    state_time = (result.state.stamp_ns - signals.stamp_ns[0]) * 1e-9
    near = (state_time >= time_s[sel][0] - 0.01) & (state_time <= time_s[sel][-1] + 0.01)
    base = robot.config.base.link
    height = frame_poses_world(robot, result.state.q[near], [base])[base][1][:, 2]
    return PlotTrace(
        path=str(result.path),
        method=forces.method,
        contact=name,
        time_s=time_s[sel],
        body_height=np.interp(time_s[sel], state_time[near], height),
        estimate=forces.split_force_world[sel, c],
        actual=actual,
        desired=desired,
        swing=swing,
    )


def _text(path: str | Path, text: str) -> Path:
    """Write a UTF-8 file atomically (replacing an existing one)."""
    with atomic_output(Path(path), overwrite=True) as tmp:
        try:
            tmp.write_text(text, encoding="utf-8")
        except OSError as err:
            raise OutputError(f"cannot write '{path}': {err.strerror or err}") from err
    return Path(path)


def _clean(value: Any) -> Any:
    """NaN to None, recursively, for strict JSON."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    return value


def _table(table: dict[str, dict[str, Metrics]]) -> dict[str, Any]:
    return {
        window: {
            target: {"n": m.n, **{axis: m.axis(axis).as_dict() for axis in AXES}}
            for target, m in row.items()
        }
        for window, row in table.items()
    }


def batch_dict(batch: BatchScore) -> dict[str, Any]:
    """The batch as plain JSON-ready data (NaN as None)."""
    logs = []
    for e in batch.entries:
        entry: dict[str, Any] = {"path": str(e.path), "method": e.method, "error": e.error}
        if e.score is not None:
            entry |= {
                "samples": e.score.samples,
                "duration_s": e.score.duration_s,
                "accuracy": _table(e.score.accuracy),
                "tracking": _table(e.score.tracking),
            }
        logs.append(entry)
    aggregate = {}
    for method in batch.methods:
        count = sum(1 for e in batch.entries if e.method == method)
        failed = sum(1 for e in batch.failed if e.method == method)
        aggregate[method] = {"logs": count, "failed": failed, **batch.aggregate(method)}
    data = {"robot": batch.robot, "weight_n": batch.weight, "methods": list(batch.methods)}
    return _clean(data | {"logs": logs, "aggregate": aggregate})


def write_json(batch: BatchScore, path: str | Path) -> Path:
    """Write `batch_dict` as JSON: per-log ``accuracy``/``tracking`` tables, ``aggregate``."""
    return _text(path, json.dumps(batch_dict(batch), indent=2, allow_nan=False) + "\n")


def write_csv(batch: BatchScore, path: str | Path) -> Path:
    """Write one row per log and method, then a ``mean`` and a ``worst`` row per method.

    Columns: ``kind`` (log, mean, worst), ``path``, ``method``, ``error``,
    ``samples``, ``duration_s``, then every `LogScore.flat` key.
    """
    rows, keys = [], {}
    for e in batch.entries:
        flat = e.score.flat() if e.score else {}
        keys |= dict.fromkeys(flat)
        head = {"kind": "log", "path": str(e.path), "method": e.method, "error": e.error or ""}
        extra = {"samples": e.score.samples, "duration_s": e.score.duration_s} if e.score else {}
        rows.append(head | extra | flat)
    for method in batch.methods:
        for kind, values in batch.aggregate(method).items():
            rows.append({"kind": kind, "method": method} | values)
    columns = ["kind", "path", "method", "error", "samples", "duration_s", *keys]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(v) for k, v in row.items()})
    return _text(path, buffer.getvalue())


def _cell(value: Any) -> Any:
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return value


def _num(value: float, digits: int = 3) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:.{digits}g}"


# Total force, error vector norm; RMSE unless said, in the headline window unless said.
_COLUMNS = (
    ("RMSE [N]", "headline.total.norm.rmse"),
    ("RMSE [%BW]", "headline.total.norm.rmse_pct"),
    ("max [N]", "headline.total.norm.max_abs"),
    ("touchdown [N]", "touchdown.total.norm.rmse"),
    ("flight [N]", "flight.total.norm.rmse"),
    ("tracking [N]", "tracking.headline.total.norm.rmse"),
)
_LEGEND = (
    "Total force, error vector norm, RMSE in the headline window (sensor stance leaving out "
    "the touchdown and liftoff windows) unless said: max = largest error; touchdown and "
    "flight = RMSE in those windows; tracking = desired vs actual force."
)


def summary_rows(batch: BatchScore) -> list[tuple[str, str, list[str]]]:
    """(label, method, cells of `_COLUMNS`) per log and per aggregate; errors in the label."""
    rows = []
    for e in batch.entries:
        flat = e.score.flat() if e.score else {}
        label = str(e.path) if e.score else f"{e.path} (failed)"
        rows.append((label, e.method, [_num(flat.get(k, math.nan)) for _, k in _COLUMNS]))
    for method in batch.methods:
        for kind, values in batch.aggregate(method).items():
            rows.append(
                (f"**{kind}**", method, [_num(values.get(k, math.nan)) for _, k in _COLUMNS])
            )
    return rows


def _md_cell(text: str) -> str:
    """`text` in a Markdown table cell: its pipes escaped, so that they do not end the cell."""
    return text.replace("|", "\\|")


def _file_name(stem: str) -> str:
    """`stem` with runs of anything but letters, digits, ``.``, ``-`` and ``_`` made one
    ``_``: a plot's name that a Markdown link (no spaces, no parentheses) and a shell take as is."""
    return re.sub(r"[^\w.-]+", "_", stem, flags=re.ASCII).strip("_") or "log"


def write_markdown(
    batch: BatchScore,
    folder: str | Path,
    traces: Sequence[PlotTrace | EstimateResult] | None = None,
) -> Path:
    """Write ``report.md`` and ``plots/NNN_<log>.png`` (one per log, `_file_name`) into a folder.

    Each plot follows Zhang et al.'s Fig. 4: body height on top, then one foot's
    horizontal (x) and vertical (z) force, reference (desired), estimate (one
    line per method) and actual (sensor), swing phases shaded grey.

    Args:
        batch: The scores.
        folder: The report folder (created if needed).
        traces: Traces or estimate results to plot; default `batch.traces`.

    Returns:
        The path of ``report.md``.

    Raises:
        OutputError: The folder or a file in it cannot be written.
    """
    folder = Path(folder)
    results = list(batch.traces if traces is None else traces)
    try:
        (folder / "plots").mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputError(f"cannot create report folder '{folder}': {err.strerror or err}") from err
    by_log: dict[str, list[PlotTrace]] = {}
    for r in results:
        trace = r if isinstance(r, PlotTrace) else plot_trace(r)
        by_log.setdefault(trace.path, []).append(trace)
    plots = []
    for i, (log, group) in enumerate(by_log.items()):
        name = f"plots/{i:03d}_{_file_name(Path(log).stem)}.png"
        with atomic_output(folder / name, overwrite=True) as tmp:
            _plot_log(group, tmp)
        plots.append((log, name))
    return _text(folder / "report.md", _markdown(batch, plots))


def _markdown(batch: BatchScore, plots: list[tuple[str, str]]) -> str:
    lines = [
        f"# Contact force accuracy: {batch.robot}",
        "",
        f"Body weight {batch.weight:.1f} N; {len({e.path for e in batch.entries})} logs; "
        f"methods {', '.join(batch.methods)}; {len(batch.failed)} failed.",
        "",
        _LEGEND,
        "",
        "| log | method | " + " | ".join(title for title, _ in _COLUMNS) + " |",
        "|---|---|" + "---:|" * len(_COLUMNS),
    ]
    lines += [
        f"| {_md_cell(label)} | {method} | " + " | ".join(cells) + " |"
        for label, method, cells in summary_rows(batch)
    ]
    if batch.failed:
        lines += ["", "## Failures", ""]
        lines += [f"- `{e.path}` ({e.method}): {e.error}" for e in batch.failed]
    if plots:
        lines += ["", "## Plots", ""]
        for log, name in plots:
            alt = re.sub(r"([\\\[\]])", r"\\\1", Path(log).name)
            lines += [f"### {Path(log).name}", "", f"![{alt}]({name})", ""]
    return "\n".join(lines).rstrip() + "\n"


def _plot_log(traces: list[PlotTrace], out: Path) -> None:
    """Draw a log's Fig. 4 style plot as a PNG file."""
    from matplotlib.figure import Figure

    first = traces[0]
    fig = Figure(figsize=(8.0, 7.0), dpi=100, layout="constrained")
    height, fx, fz = fig.subplots(3, 1, sharex=True)
    t = first.time_s
    height.plot(t, first.body_height, color="k")
    height.set_ylabel("body height [m]")
    height.set_title(f"{Path(first.path).name}: {first.contact}")
    for ax, axis, label in ((fx, 0, "horizontal"), (fz, 2, "vertical")):
        if first.desired is not None:
            ax.plot(t, first.desired[:, axis], "--", color="tab:green", label="reference")
        for trace in traces:
            ax.plot(trace.time_s, trace.estimate[:, axis], label=f"estimate ({trace.method})")
        if np.any(np.isfinite(first.actual[:, axis])):
            ax.plot(t, first.actual[:, axis], color="k", lw=0.8, label="actual")
        ax.set_ylabel(f"{label} force [N]")
    for ax in (height, fx, fz):
        ax.fill_between(
            t, 0, 1, where=first.swing, color="0.85", transform=ax.get_xaxis_transform(), lw=0
        )
    fz.set_xlabel("time [s]")
    fx.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncols=4, fontsize="small", frameon=False)
    fig.savefig(out, format="png")


def render_table(batch: BatchScore, console: Console) -> None:
    """Print the summary (per log, then mean and worst per method) as a rich table."""
    from rich.markup import escape
    from rich.table import Table

    from cfest.terminal import print_table

    table = Table(title=f"{batch.robot}: contact force accuracy", caption=_LEGEND)
    table.add_column("log", overflow="fold")  # a narrow terminal wraps a long path, never cuts it
    table.add_column("method")
    for title, _ in _COLUMNS:
        table.add_column(title, justify="right")
    for label, method, cells in summary_rows(batch):
        table.add_row(escape(label.replace("**", "")), method, *cells)  # a path may hold "[s]"
    print_table(console, table)
    for e in batch.failed:  # one line each, however long: the terminal wraps it, a pipe keeps it
        console.print(
            f"[red]failed[/red] {escape(f'{e.path} ({e.method}): {e.error}')}",
            highlight=False,
            soft_wrap=True,
        )
