"""Tests of the estimate's outputs: the Parquet/CSV table with metadata, and the MCAP overlay."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import BIPED

from cfest.config import load_config
from cfest.errors import LogFormatError, OutputError, UsageError
from cfest.logs import read_log
from cfest.model import load_model
from cfest.outputs import read_table_metadata, table_format, write_forces_mcap, write_table
from cfest.pipeline import EstimateOptions, run_estimate


@pytest.fixture(scope="module")
def result(biped_jog_log: Path):
    robot = load_model(load_config(BIPED))
    return run_estimate(biped_jog_log, robot, EstimateOptions())


def test_parquet_table_holds_the_estimate_and_its_metadata(result, tmp_path: Path) -> None:
    """Every per-sample array of the estimate is a column; the metadata names method and version."""
    path = tmp_path / "est.parquet"
    write_table(path, result)
    table = pd.read_parquet(path)
    f = result.forces
    assert len(table) == len(f)
    np.testing.assert_array_equal(table["stamp_ns"], f.stamp_ns)
    np.testing.assert_array_equal(table["total_fz"], f.total_force_world[:, 2])
    np.testing.assert_array_equal(table["left_foot_fx"], f.contact_force_world[:, 0, 0])
    np.testing.assert_array_equal(table["right_foot_split_fz"], f.split_force_world[:, 1, 2])
    np.testing.assert_array_equal(table["left_foot_touchdown"], f.touchdown[:, 0])
    meta = read_table_metadata(path)
    assert meta["method"] == "paper" and meta["cfest_version"] == "0.1.0"
    assert meta["robot"] == "planar_biped"
    assert meta["swing_acceleration_source"] == "command_acceleration"
    assert abs(meta["body_weight_n"] - result.robot.weight) < 1e-9


@pytest.mark.parametrize("row_group", [65_536, 333])
def test_parquet_columns_equal_the_arrays(
    result, tmp_path: Path, monkeypatch, row_group: int
) -> None:
    """Every column reads back equal to its array (NaN where unobservable, booleans packed),
    in row groups whose length is not a multiple of 8 too."""
    import cfest.outputs as outputs

    monkeypatch.setattr(outputs, "ROW_GROUP", row_group)
    path = tmp_path / "est.parquet"
    write_table(path, result)
    table = pd.read_parquet(path)
    columns = outputs.forces_columns(result.forces)
    assert list(table.columns) == list(columns)
    for name, values in columns.items():
        assert table[name].dtype == values.dtype, name
        np.testing.assert_array_equal(table[name].to_numpy(), values, err_msg=name)
    assert table["left_foot_fx"].isna().any() and table["left_foot_contact"].any()


def test_csv_table_and_sidecar(result, tmp_path: Path) -> None:
    """The CSV has the same columns as Parquet; the metadata goes to <name>.meta.json,
    which read_table_metadata reads for the CSV. A path may be a string."""
    path = tmp_path / "est.csv"
    write_table(str(path), result)
    table = pd.read_csv(path)
    assert table.shape[0] == len(result.forces)
    np.testing.assert_allclose(table["total_fz"], result.forces.total_force_world[:, 2], rtol=1e-8)
    assert json.loads((tmp_path / "est.meta.json").read_text())["split"] == "min_norm"
    meta = read_table_metadata(str(path))
    assert meta["split"] == "min_norm" and meta["robot"] == "planar_biped"


def test_table_metadata_of_what_is_not_a_cfest_table(tmp_path: Path) -> None:
    """A missing file, a file that is not Parquet and a Parquet file cfest did not
    write are errors that say what was expected."""
    expected = "expected a table written by cfest estimate$"
    with pytest.raises(LogFormatError, match=r"'.*gone.parquet' does not exist; " + expected):
        read_table_metadata(tmp_path / "gone.parquet")
    with pytest.raises(LogFormatError, match=r"'.*gone.meta.json' does not exist"):
        read_table_metadata(tmp_path / "gone.csv")
    (tmp_path / "text.parquet").write_text("stamp_ns,total_fz\n")
    with pytest.raises(
        LogFormatError, match=r"'.*text.parquet' cannot be read \(.*\); " + expected
    ):
        read_table_metadata(tmp_path / "text.parquet")
    pd.DataFrame({"a": [1.0]}).to_parquet(tmp_path / "other.parquet", index=False)
    with pytest.raises(
        LogFormatError, match=r"'.*other.parquet' holds no cfest metadata; " + expected
    ):
        read_table_metadata(tmp_path / "other.parquet")
    with pytest.raises(UsageError, match=r"unknown table suffix '.mcap'"):
        read_table_metadata(tmp_path / "est.mcap")


def test_mcap_overlay_reads_back(result, tmp_path: Path) -> None:
    """The MCAP's WrenchStamped topics carry the estimate with the source stamps; markers at 50 Hz."""
    path = tmp_path / "est.mcap"
    write_forces_mcap(path, result)
    log = read_log(path)
    assert set(log.topics) == {
        "/cfest/force/left_foot",
        "/cfest/force/right_foot",
        "/cfest/force/total",
        "/cfest/markers",
    }
    total = log.streams["/cfest/force/total"]
    np.testing.assert_array_equal(total.header_stamp_ns, result.forces.stamp_ns)
    np.testing.assert_allclose(total.fields["force"], result.forces.total_force_world)
    np.testing.assert_allclose(total.fields["torque"], result.forces.total_moment_world)
    left = log.streams["/cfest/force/left_foot"].fields["force"]
    observable = result.forces.observable[:, 0]
    np.testing.assert_allclose(left[observable], result.forces.contact_force_world[observable, 0])
    duration = (result.forces.stamp_ns[-1] - result.forces.stamp_ns[0]) * 1e-9
    assert abs(log.topics["/cfest/markers"].count - 50 * duration) <= 2


def test_existing_output_is_refused(result, tmp_path: Path) -> None:
    """An existing output stays untouched unless overwrite is asked for."""
    path = tmp_path / "est.parquet"
    path.write_text("keep me")
    with pytest.raises(OutputError, match="exists; pass --force"):
        write_table(path, result)
    assert path.read_text() == "keep me"
    write_table(path, result, overwrite=True)
    assert len(pd.read_parquet(path)) == len(result.forces)


def test_unknown_table_suffix() -> None:
    """A table suffix other than .parquet or .csv is a usage error naming both."""
    with pytest.raises(
        UsageError, match=r"unknown table suffix '.xlsx'; expected .parquet or .csv"
    ):
        table_format(Path("out.xlsx"))
