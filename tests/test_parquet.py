"""Parquet tables (``--table-format parquet``): read back with pyarrow, every column against the
pipeline's samples (bit for bit) and against the CSV table (to its 10 printed digits)."""

from __future__ import annotations

import csv
import sys

import numpy as np
import pytest
from conftest import PROBLEMS

from vrbopt.cli import main
from vrbopt.outputs.columns import SETPOINT_COLUMNS, vrb_columns

pq = pytest.importorskip("pyarrow.parquet")


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    base = tmp_path_factory.mktemp("parquet")
    spec = PROBLEMS / "paper_airshow.yaml"
    for fmt in ("csv", "parquet"):
        assert main(["solve", str(spec), "--out", str(base / fmt), "--no-timings", "--quiet", "--table-format", fmt]) == 0
    return base


def test_parquet_columns_are_the_plans_numbers(both, paper_result):
    table = pq.read_table(both / "parquet" / "setpoints.parquet")
    assert table.column_names == SETPOINT_COLUMNS
    s, names = paper_result.samples, list(paper_result.show.vehicle_names)
    n_t, n_v = s.t.size, len(names)
    assert table.num_rows == n_t * n_v
    assert table.column("vehicle").to_pylist() == names * n_t
    assert np.array_equal(table.column("t_s").to_numpy(), np.repeat(s.t, n_v))
    p = s.position.reshape(5, n_t * n_v, 3)
    for k, (x, y, z) in enumerate([("x_m", "y_m", "z_m"), ("vx_mps", "vy_mps", "vz_mps"), ("ax_mps2", "ay_mps2", "az_mps2"),
                                   ("jx_mps3", "jy_mps3", "jz_mps3"), ("sx_mps4", "sy_mps4", "sz_mps4")]):
        for a, name in enumerate((x, y, z)):
            assert np.array_equal(table.column(name).to_numpy(), p[k, :, a]), name
    assert np.array_equal(table.column("thrust_n").to_numpy(), s.state.thrust_n.ravel())
    rotors = s.state.rotor_force_n.reshape(-1, 4)
    for a in range(4):
        assert np.array_equal(table.column(f"f{a + 1}_n").to_numpy(), rotors[:, a])
    assert np.array_equal(table.column("wy_radps").to_numpy(), s.state.body_rate_radps.reshape(-1, 3)[:, 1])


def test_parquet_and_csv_hold_the_same_table(both):
    with open(both / "csv" / "setpoints.csv") as f:
        rows = list(csv.reader(f))
    assert rows[0] == SETPOINT_COLUMNS
    table = pq.read_table(both / "parquet" / "setpoints.parquet")
    for j, name in enumerate(SETPOINT_COLUMNS):
        got = table.column(name).to_pylist()
        printed = [r[j] for r in rows[1:]]
        if name == "vehicle":
            assert got == printed
        else:  # the CSV prints 10 significant digits of the same float64
            assert [("%.10g" % (v + 0.0)) for v in got] == printed, name
    vrb = pq.read_table(both / "parquet" / "vrb.parquet")
    with open(both / "csv" / "vrb.csv") as f:
        vrb_rows = list(csv.reader(f))
    assert vrb.column_names == vrb_columns() == vrb_rows[0]
    assert [["%.10g" % (v + 0.0) for v in row] for row in zip(*(vrb.column(c).to_pylist() for c in vrb_columns()))] == vrb_rows[1:]


def test_same_spec_same_parquet_bytes(both, tmp_path):
    assert main(["solve", str(PROBLEMS / "paper_airshow.yaml"), "--out", str(tmp_path / "again"), "--no-timings",
                 "--quiet", "--table-format", "parquet", "--workers", "1"]) == 0
    for name in ("setpoints.parquet", "vrb.parquet"):
        assert (tmp_path / "again" / name).read_bytes() == (both / "parquet" / name).read_bytes()


def test_parquet_without_pyarrow_is_bad_input_before_any_work(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow now raises ImportError
    out = tmp_path / "out"
    assert main(["solve", str(PROBLEMS / "two_vehicle.yaml"), "--out", str(out), "--table-format", "parquet"]) == 2
    assert 'pip install "vrbopt[parquet]"' in capsys.readouterr().err and not out.exists()


def test_parquet_digests_are_taken_as_pyarrow_writes(both):
    """pyarrow writes through HashedWriter: the digests remembered for the manifest are the files'
    (the manifest was published from them; verification reads the files)."""
    import hashlib

    from vrbopt.outputs import files

    assert files.verify_folder(both / "parquet") == []
    for name in ("setpoints.parquet", "vrb.parquet"):
        path = both / "parquet" / name
        st = path.stat()
        data = path.read_bytes()
        assert files._WRITTEN[(st.st_dev, st.st_ino)][1] == {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}
