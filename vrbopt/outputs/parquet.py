"""The tables as Parquet (``vrbopt solve --table-format parquet``): ``setpoints.parquet`` and
``vrb.parquet``, for shows whose CSV would take gigabytes to store, and for every bit of the plan.

The columns are those of the CSV tables with the same names and units, as float64 with every bit
of the plan (the CSV rounds to 10 significant digits); ``vehicle`` is a dictionary-encoded string.
The setpoints are written one row group per part of the output grid, evaluated as tasks of the
executor (memory bounded by the part, bit-identical whatever runs them); zstd compression, in
this process (so on 2 cores a 1000-vehicle table takes longer than the CSV, whose text the
workers make and write). The same spec gives the same bytes with the same pyarrow version.
Needs the ``parquet`` extra (``pip install "vrbopt[parquet]"``), the only pyarrow importer.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..executor import Serial
from ..pipeline import CHUNK_SAMPLES, ShowResult
from ..progress import progress
from .columns import SETPOINT_COLUMNS, part_samples, row_tasks, setpoint_values, vrb_columns, vrb_values
from .files import HashedWriter, open_atomic


def require_pyarrow():
    """pyarrow and pyarrow.parquet, or a UsageError naming the extra to install."""
    try:
        import pyarrow
        import pyarrow.parquet
    except ImportError:
        raise UsageError("--table-format parquet: pyarrow is not installed (pip install \"vrbopt[parquet]\")") from None
    return pyarrow, pyarrow.parquet


def _setpoint_part(task) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
    """The output grid's samples a..b-1 as columns: times, vehicle indices and the float columns."""
    parts = list(part_samples(task))
    n_v = len(task[3])
    index = np.concatenate([np.tile(np.arange(n_v, dtype=np.int32), p.t.size) for p in parts])
    columns = np.ascontiguousarray(np.concatenate([setpoint_values(p) for p in parts]).T)  # (34, rows)
    return columns[0], index, list(columns[1:])


def write_parquet_tables(result: ShowResult, out_dir: str | Path, executor: Serial | None = None) -> list[Path]:
    """Write ``setpoints.parquet`` and ``vrb.parquet`` into out_dir; returns their paths."""
    pa, pq = require_pyarrow()
    out = Path(out_dir)
    names = pa.array(list(result.show.vehicle_names), type=pa.string())
    floats = SETPOINT_COLUMNS[2:]
    schema = pa.schema([("t_s", pa.float64()), ("vehicle", pa.dictionary(pa.int32(), pa.string())),
                        *[(c, pa.float64()) for c in floats]])
    tasks, n_tasks = row_tasks(result)
    path = out / "setpoints.parquet"
    with open_atomic(path) as f, pq.ParquetWriter(sink := HashedWriter(f), schema, compression="zstd") as writer:
        executor = executor or Serial()
        for t, index, values in progress(executor.map(_setpoint_part, tasks, window=executor.workers + 1),
                                         total=n_tasks, desc="setpoints.parquet"):
            vehicle = pa.DictionaryArray.from_arrays(pa.array(index, type=pa.int32()), names)
            writer.write_table(pa.Table.from_arrays([pa.array(t), vehicle, *map(pa.array, values)], schema=schema))
            pa.default_memory_pool().release_unused()  # pyarrow's own pool keeps freed blocks otherwise
    sink.remember(path)
    vrb_path = out / "vrb.parquet"
    vrb_schema = pa.schema([(c, pa.float64()) for c in vrb_columns()])
    with open_atomic(vrb_path) as f, pq.ParquetWriter(sink := HashedWriter(f), vrb_schema, compression="zstd") as writer:
        for t in result.output_grid.chunks(CHUNK_SAMPLES):
            cols = vrb_values(t, result.vrb.state(t))
            writer.write_table(pa.Table.from_arrays([pa.array(c) for c in cols], schema=vrb_schema))
    sink.remember(vrb_path)
    return [path, vrb_path]
