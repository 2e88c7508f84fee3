"""Writing force estimates: a table (Parquet or CSV) and an MCAP to overlay on the log.

The table has one row per sample: ``stamp_ns``, ``time_s``, the total force and
moment (``total_fx`` ... ``total_mz``), and per contact ``<c>_fx/_fy/_fz`` (NaN
where not observable), ``<c>_split_fx/_fy/_fz`` (the labelled modelling
choice), ``<c>_observable``, ``<c>_contact`` and ``<c>_touchdown``. Parquet
carries the metadata (cfest version, config, method, options, the notes the
run printed, and the log's contiguous ``segments``) in its schema under the key
``cfest``; a CSV gets it beside it as ``<name>.meta.json``.

Every file is written to a temporary name beside the target and renamed into
place, so a failed run leaves no half-written output.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cfest.errors import LogFormatError, OutputError, UsageError
from cfest.forces import ForceEstimate
from cfest.logs.atomic import atomic_output

if TYPE_CHECKING:
    import pandas as pd

ROW_GROUP = 65_536  # Parquet rows per group: bounds the writer's copies
TABLE_FORMATS = {".parquet": "parquet", ".pq": "parquet", ".csv": "csv"}


def table_format(path: Path) -> str:
    """The table format a path's suffix asks for.

    Raises:
        UsageError: The suffix is neither .parquet nor .csv.
    """
    try:
        return TABLE_FORMATS[path.suffix.lower()]
    except KeyError:
        raise UsageError(
            f"output '{path}': unknown table suffix '{path.suffix}'; expected .parquet or .csv"
        ) from None


def forces_table(forces: ForceEstimate) -> pd.DataFrame:
    """The estimate as one row per sample (see the module docstring for columns)."""
    import pandas as pd  # here: Parquet is written without it, and it takes 0.3 s to import

    return pd.DataFrame(forces_columns(forces))


def forces_columns(forces: ForceEstimate) -> dict[str, np.ndarray]:
    """The columns of `forces_table`, in order."""
    columns: dict[str, np.ndarray] = {
        "stamp_ns": forces.stamp_ns,
        "time_s": (forces.stamp_ns - forces.stamp_ns[0]) * 1e-9,
    }
    for i, axis in enumerate("xyz"):
        columns[f"total_f{axis}"] = forces.total_force_world[:, i]
    for i, axis in enumerate("xyz"):
        columns[f"total_m{axis}"] = forces.total_moment_world[:, i]
    for c, name in enumerate(forces.contact_names):
        for i, axis in enumerate("xyz"):
            columns[f"{name}_f{axis}"] = forces.contact_force_world[:, c, i]
        for i, axis in enumerate("xyz"):
            columns[f"{name}_split_f{axis}"] = forces.split_force_world[:, c, i]
        columns[f"{name}_observable"] = forces.observable[:, c]
        columns[f"{name}_contact"] = forces.contact[:, c]
        columns[f"{name}_touchdown"] = forces.touchdown[:, c]
    return columns


def estimate_metadata(result: Any) -> dict[str, Any]:
    """What a reader of the outputs needs to know about how they were made."""
    from cfest import __version__

    forces: ForceEstimate = result.forces
    return {
        "cfest_version": __version__,
        "log": str(result.path),
        "robot": result.robot.config.name,
        "config": str(result.robot.config.path),
        "method": forces.method,
        "split": forces.split,
        "moment_point": forces.moment_point,
        "body_weight_n": result.robot.weight,
        "notes": list(result.notes),
        "segments": segment_spans(result.signals.segments, result.signals.stamp_ns),
        **_jsonable({k: v for k, v in forces.metadata.items() if k != "diagnostics"}),
    }


def segment_spans(segments: np.ndarray | None, stamp_ns: np.ndarray) -> list[dict[str, int]]:
    """The contiguous segments of an aligned log: first and last stamp [ns] and sample count."""
    spans = [[0, len(stamp_ns)]] if segments is None else np.asarray(segments).tolist()
    return [
        {"start_ns": int(stamp_ns[a]), "end_ns": int(stamp_ns[b - 1]), "samples": int(b - a)}
        for a, b in spans
        if b > a
    ]


def write_table(path: str | Path, result: Any, overwrite: bool = False) -> None:
    """Write the estimate of an `EstimateResult` as Parquet or CSV (by suffix)."""
    path = Path(path)
    kind = table_format(path)
    meta = json.dumps(estimate_metadata(result), sort_keys=True)
    if kind == "parquet":
        _write(path, overwrite, lambda tmp: _write_parquet(tmp, result.forces, meta))
        return
    table = forces_table(result.forces)
    _write(path, overwrite, lambda tmp: table.to_csv(tmp, index=False, float_format="%.9g"))
    _write(_sidecar(path), True, lambda tmp: tmp.write_text(meta + "\n"))


def _write_parquet(path: Path, forces: ForceEstimate, meta: str) -> None:
    """The table straight from the arrays, in row groups: no DataFrame, no full copy."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns = forces_columns(forces)
    fields = [(k, pa.from_numpy_dtype(v.dtype)) for k, v in columns.items()]
    schema = pa.schema(fields, metadata={b"cfest": meta.encode()})
    # Dictionaries do not pay on float columns: without them the file is smaller and
    # written twice as fast.
    with pq.ParquetWriter(path, schema, compression="zstd", use_dictionary=False) as writer:
        for start in range(0, len(forces), ROW_GROUP):
            rows = slice(start, start + ROW_GROUP)
            arrays = [
                _arrow_array(v[rows], t) for (_, t), v in zip(fields, columns.values(), strict=True)
            ]
            writer.write_table(pa.Table.from_arrays(arrays, schema=schema))


def _arrow_array(values: np.ndarray, kind: Any) -> Any:
    """A column as an Arrow array of type `kind`, made from its bytes: ``pa.array`` would
    import pandas (0.3 s) to check whether the column is one."""
    import pyarrow as pa

    if values.dtype == np.bool_:  # Arrow packs booleans, least significant bit first
        data = np.packbits(values, bitorder="little")
    else:
        data = np.ascontiguousarray(values)
    return pa.Array.from_buffers(kind, len(values), [None, pa.py_buffer(data)])


def read_table_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata `write_table` stored with a table: in a Parquet file's schema,
    or in the ``<name>.meta.json`` beside a CSV file.

    Raises:
        UsageError: The suffix is neither .parquet nor .csv.
        LogFormatError: The file is missing, or holds no cfest metadata.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    kind = table_format(path)
    if kind == "csv":
        path = _sidecar(path)
    expected = "a table written by cfest estimate"
    try:
        if kind == "csv":
            return json.loads(path.read_text())
        stored = (pq.read_schema(path).metadata or {}).get(b"cfest")
    except FileNotFoundError:
        raise LogFormatError(f"'{path}' does not exist; expected {expected}") from None
    except (OSError, ValueError, pa.ArrowException) as err:
        raise LogFormatError(f"'{path}' cannot be read ({err}); expected {expected}") from None
    if stored is None:
        raise LogFormatError(f"'{path}' holds no cfest metadata; expected {expected}")
    return json.loads(stored)


def _sidecar(csv_path: Path) -> Path:
    """Where a CSV table's metadata goes: ``<name>.meta.json`` beside it."""
    return csv_path.with_name(csv_path.name.removesuffix(csv_path.suffix) + ".meta.json")


def _write(path: Path, overwrite: bool, write: Callable[[Path], object]) -> None:
    with atomic_output(path, overwrite=overwrite) as tmp:
        try:
            write(tmp)
        except OSError as err:
            raise OutputError(f"cannot write '{path}': {err}") from err


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return str(value)


def write_forces_mcap(path: Path, result: Any, overwrite: bool = False) -> None:
    """Write the estimates as MCAP: geometry_msgs/WrenchStamped per contact and total,
    and visualization_msgs/MarkerArray arrows, stamped like the source log."""
    from cfest.forces_mcap import write_forces_mcap as write

    write(path, result, overwrite=overwrite)
