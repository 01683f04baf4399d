"""The reader: chunk order, stray files, column stacking and its error messages."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from homeokinesis.analysis.logs import (
    agent_matrix,
    agent_vectors,
    chunk_files,
    read_chunk,
    read_meta,
    read_stream,
    stream_columns,
)
from homeokinesis.errors import HomeokinesisError

from .conftest import N_JOINTS, N_STEPS, PARAM_EVERY


def _chunk(path, steps, **cols):
    pq.write_table(pa.table({"step": pa.array(steps, pa.int64()), **cols}), path)


def test_meta_and_columns(snake_run):
    meta = read_meta(snake_run)
    assert meta["agents"][0]["prefix"] == "snake0"
    names = stream_columns(snake_run, "signals")
    assert names[:2] == ["step", "time"]
    assert "snake0/altitude_max" in names


def test_reads_all_chunks_in_step_order(snake_run):
    sig = read_stream(snake_run, "signals", ["snake0/x0", "time"])
    assert set(sig) == {"step", "snake0/x0", "time"}
    np.testing.assert_array_equal(sig["step"], np.arange(N_STEPS))
    assert sig["step"].dtype == np.int64
    assert len(chunk_files(snake_run, "signals")) == 3


def test_orders_by_step_number_and_ignores_stray_files(tmp_path):
    ts = tmp_path / "timeseries"
    ts.mkdir()
    # written newest first, so a directory listing in creation order would be wrong
    _chunk(ts / "signals-0000000010.parquet", [10, 11], v=pa.array([3.0, 4.0]))
    _chunk(ts / "signals-0000000000.parquet", [0, 9], v=pa.array([1.0, 2.0]))
    (ts / "signals-0000000012.parquet.tmp").write_bytes(b"half-written")
    (ts / "signals-12.parquet").write_bytes(b"not a chunk name")
    (ts / "params-0000000000.parquet.tmp").write_bytes(b"")
    sig = read_stream(tmp_path, "signals")
    np.testing.assert_array_equal(sig["step"], [0, 9, 10, 11])
    np.testing.assert_array_equal(sig["v"], [1.0, 2.0, 3.0, 4.0])


def test_overlapping_chunks_are_an_error_naming_the_file(tmp_path):
    ts = tmp_path / "timeseries"
    ts.mkdir()
    _chunk(ts / "signals-0000000000.parquet", [0, 1, 2])
    _chunk(ts / "signals-0000000002.parquet", [2, 3])
    with pytest.raises(HomeokinesisError, match="signals-0000000002.parquet"):
        read_stream(tmp_path, "signals")


def test_unsorted_steps_inside_a_chunk_are_an_error(tmp_path):
    ts = tmp_path / "timeseries"
    ts.mkdir()
    _chunk(ts / "signals-0000000000.parquet", [0, 2, 1])
    with pytest.raises(HomeokinesisError, match=r"not strictly increasing.*signals-0+\.parquet"):
        read_stream(tmp_path, "signals")


def test_missing_things_are_named(tmp_path, snake_run):
    with pytest.raises(HomeokinesisError, match="does not exist"):
        read_stream(tmp_path / "nope", "signals")
    with pytest.raises(HomeokinesisError, match="no meta.json"):
        read_meta(tmp_path)
    with pytest.raises(HomeokinesisError, match="no timeseries"):
        read_stream(tmp_path, "signals")
    with pytest.raises(HomeokinesisError, match=r"no chunk files of stream 'video'.*timeseries"):
        read_stream(snake_run, "video")
    with pytest.raises(HomeokinesisError, match=r"signals-0000000000\.parquet.*snake9/x0"):
        read_stream(snake_run, "signals", ["snake9/x0"])


def test_read_chunk_is_what_pyarrow_reads(tmp_path):
    path = tmp_path / "c.parquet"
    table = pa.table(
        {
            "step": pa.array(np.arange(7, dtype=np.int64)),
            "x": pa.array(np.linspace(-1.0, 1.0, 7)),
            "n": pa.array(np.arange(7, dtype=np.int32)),
            "with_null": pa.array([1.0, None, 3.0, 4.0, 5.0, 6.0, 7.0]),
        }
    )
    pq.write_table(table, path, row_group_size=3)  # three row groups: three chunks a column
    got = read_chunk(path)
    assert list(got) == table.column_names
    for name in table.column_names:
        want = pq.read_table(path).column(name).to_numpy()
        assert got[name].dtype == want.dtype, name
        np.testing.assert_array_equal(got[name], want)
    assert list(read_chunk(path, ["x", "step"])) == ["x", "step"]
    with pytest.raises(pa.ArrowInvalid, match=r"no column\(s\) \['y'\]"):
        read_chunk(path, ["x", "y"])


def test_a_run_and_its_metrics_import_neither_pandas_nor_pyarrow_dataset(tmp_path):
    # both take 0.4-0.7 s at their import, in every process that writes or reads a log
    pytest.importorskip("pandas")  # without it installed the test would say nothing
    code = f"""
import sys
from homeokinesis.sweeps.sweep import Job, plan, run_point
point = plan("snake", seeds=[0], steps=300)[0]
result = run_point(Job(point.cfg, point.name, {str(tmp_path)!r}, True, "", False, ()))
assert result["status"] == "ok" and result["metrics"], result
print(sorted(m for m in ("pandas", "pyarrow.dataset") if m in sys.modules))
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[-2] == "[]"
    assert (tmp_path / "seed0" / "metrics.json").exists()


def test_agent_matrix_and_vectors(snake_run):
    par = read_stream(snake_run, "params")
    C = agent_matrix(par, "snake0", "C", N_JOINTS, N_JOINTS)
    assert C.shape == (N_STEPS // PARAM_EVERY, N_JOINTS, N_JOINTS)
    assert C[0, 2, 2] == 0.1 and C[-1, 2, 2] == 2.0 and C[-1, 4, 0] == -3.0
    assert C[0, 1, 2] == par["snake0/C1_2"][0]
    A = agent_matrix(par, "snake0", "A", N_JOINTS, N_JOINTS)
    np.testing.assert_array_equal(np.diagonal(A, axis1=1, axis2=2), 1.0)
    b = agent_vectors(par, "snake0", "b", N_JOINTS)
    assert b.shape == (len(par["step"]), N_JOINTS)
    assert np.isnan(b[par["step"] == 500]).all()
    with pytest.raises(HomeokinesisError, match="snake0/C5_0"):
        agent_matrix(par, "snake0", "C", 6, 5)
