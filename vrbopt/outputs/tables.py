"""The tables and JSON files of a solved show: ``setpoints.csv``, ``vrb.csv``, ``plan.json``,
``diagnostics.json`` (and the closed loop's ``tracking.csv``), rendered reproducibly.

Numbers are printed with ``%.10g`` after mapping -0.0 to 0.0, so the same spec gives the same
bytes. Files are written through :func:`vrbopt.outputs.files.write_atomic`.
"""

from __future__ import annotations

import hashlib
import json
import mmap
import os
import queue
import shutil
import tempfile
import threading
import time
from collections.abc import Iterator, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from .. import _check_kernel
from ..checks import TOLERANCE
from ..executor import Serial
from ..pipeline import CHUNK_SAMPLES, ShowResult
from ..progress import progress
from ..sampling import Samples
from ..sim.closed_loop import SimulationResult
from ..spec import Show, output_rows
from ..vrb import VrbState
from .columns import SETPOINT_COLUMNS, part_samples, row_tasks, setpoint_values, vrb_columns, vrb_values
from .files import (
    DIRECT_ALIGN,
    aligned_buffer,
    open_atomic,
    pwrite_all,
    remember_digest,
    start_writeback,
    takes_direct_io,
    write_atomic,
)
from .numtext import COMPILED_MIN_ROWS, Labels, compiled_available, format_parts, format_rows, load_kernel
from .parquet import write_parquet_tables


def rows_to_bytes(columns: Sequence[np.ndarray | list[str] | Labels], compiled: bool | None = None) -> memoryview:
    """CSV rows (UTF-8 bytes) from columns of equal length (float arrays, lists of strings or
    :class:`Labels`), numbers as ``"%.10g" % (x + 0.0)``; printed by the compiled kernel or by
    Python (the same bytes, see :mod:`.numtext`), by default the kernel from
    :data:`~.numtext.COMPILED_MIN_ROWS` rows."""
    floats: list[np.ndarray] = []
    labels: list[Labels] = []
    layout: list[int] = []
    for col in columns:
        if isinstance(col, np.ndarray) and col.dtype.kind == "f":
            layout.append(len(floats))
            floats.append(col)
        else:
            if not isinstance(col, Labels):
                position: dict[str, int] = {}
                index = [position.setdefault(str(c), len(position)) for c in col]
                col = Labels(tuple(position), np.array(index, dtype=np.int64))
            layout.append(-1 - len(labels))
            labels.append(col)
    n = len(columns[0])
    if any(len(c) != n for c in columns):
        raise ValueError("columns of unequal length")
    values = np.stack(floats, axis=1) if floats else np.zeros((n, 0))
    return format_rows(values, layout, labels, _by_kernel(n, compiled))


def rows_to_text(header: list[str] | None, columns: Sequence[Any]) -> str:
    """CSV text of :func:`rows_to_bytes`, the header line first unless ``header`` is None."""
    body = str(rows_to_bytes(columns), "utf-8")
    return body if header is None else ",".join(header) + "\n" + body


def setpoint_rows(s: Samples, names: tuple[str, ...], compiled: bool | None = None) -> list[Any]:
    """Rows of the long-format setpoint table (no header) for some samples, time then vehicle
    order, as consecutive buffers (:func:`.numtext.format_parts`: written or joined by the caller)."""
    n_t, n_v = s.t.size, len(names)
    values = setpoint_values(s)
    layout = [0, -1, *range(1, values.shape[1])]  # t_s, the vehicle's name, the rest
    return format_parts(values, layout, [Labels(names, np.tile(np.arange(n_v), n_t))], _by_kernel(n_t * n_v, compiled))


def _by_kernel(rows: int, compiled: bool | None) -> bool:
    """Whether rows are printed by the compiled kernel: as asked, by default from
    :data:`~.numtext.COMPILED_MIN_ROWS` rows."""
    return rows >= COMPILED_MIN_ROWS if compiled is None else compiled


def vrb_rows(t: np.ndarray, state: VrbState, compiled: bool | None = None) -> memoryview:
    """Rows of the VRB table (no header) at the times t (T,)."""
    return rows_to_bytes(vrb_values(t, state), compiled)


_SETPOINT_HEADER = (",".join(SETPOINT_COLUMNS) + "\n").encode()


def setpoints_csv(result: ShowResult, executor: Serial | None = None) -> Iterator[str | bytes | memoryview]:
    """``setpoints.csv`` part by part: the header, then the rows of consecutive parts of the
    output grid, evaluated and formatted as tasks of ``executor`` (the text does not depend on it)."""
    yield _SETPOINT_HEADER
    tasks, n_tasks = row_tasks(result)
    executor = executor or Serial()
    task = partial(_setpoint_task, compiled=is_big(result.show))
    # one finished part waiting beside one per worker: parts are tens of megabytes of text
    yield from progress(executor.map(task, tasks, window=executor.workers + 1), total=n_tasks, desc="setpoints.csv")


def write_setpoints_csv(result: ShowResult, path: str | Path, executor: Serial | None = None) -> Path:
    """Write ``setpoints.csv`` (atomically, see :func:`.files.write_atomic`): the bytes of
    :func:`setpoints_csv`. Tasks on this machine (in local workers or here) write their parts
    into the table themselves, in turn (see :func:`_placed_setpoint_task`): sent back through a
    pipe, the text (about 480 bytes a row) cost this process a third of a core in copies, and
    copied in from part files a second copy of the whole table, on a machine whose cores the
    workers need. A cluster's workers send their parts back.

    Where the file system takes direct I/O (:func:`.files.takes_direct_io`), the parts go to the
    disk past the page cache: a buffered write cost each of two workers 0.9-1.8 core-seconds per
    GB in the kernel here, a direct one 0.03-0.08, on cores the text needs. This process then reads each
    part back from the disk as its task returns, for the manifest's digest
    (:func:`.files.remember_digest`). Otherwise each worker hands its part to the disk as it
    writes it (:func:`.files.start_writeback`) and the part is read back from the page cache.
    Either way publishing neither waits for gigabytes of dirty pages nor reads the table again."""
    executor = executor or Serial()
    tasks, n_tasks = row_tasks(result)
    # one part is written as it comes; without pwrite (not Unix) the parts come back through pipes
    if not executor.shares_files or n_tasks <= 1 or not hasattr(os, "pwrite"):
        return write_atomic(path, setpoints_csv(result, executor))
    path = Path(path)
    turns = Path(tempfile.mkdtemp(prefix=f".{path.name}.turns-", dir=path.parent))
    digest = hashlib.sha256()  # of each part as it is in the file, in turn
    try:
        with open_atomic(path) as f:
            direct = takes_direct_io(f.name)
            if not direct:
                f.write(_SETPOINT_HEADER)
                f.flush()  # at offset 0, before any part
            task = partial(_placed_setpoint_task, compiled=is_big(result.show), table=f.name, turns=str(turns),
                           direct=direct)
            # its own page-aligned block: with one worker the parts are made in this process,
            # in its staging buffer (files.aligned_buffer)
            block = mmap.mmap(-1, _READ_BACK_BYTES)
            read_back = os.open(f.name, os.O_RDONLY | (os.O_DIRECT if direct else 0))
            digester = None
            try:
                digester = _Digester(read_back, block, digest)
                end, tail = 0, b""
                for end, tail in progress(executor.map(task, enumerate(tasks), window=executor.workers + 1),
                                          total=n_tasks, desc="setpoints.csv"):
                    # the part is in the table once its task returns but for its last bytes
                    # short of a whole page (``tail``, written by the next part): read back
                    # while the next parts are made, not all at the end for the manifest
                    digester.upto(end - len(tail))
                size = digester.finish()
            finally:
                if digester is not None:
                    digester.close()  # before the block and the file it reads go
                os.close(read_back)
                block.close()
            if tail:  # the last part's last bytes: nothing comes after them to write them
                pwrite_all(f.fileno(), tail, end - len(tail))
                digest.update(tail)
                size = end
        remember_digest(path, size, digest)
    finally:
        # renamed first: a worker still running after a failure then finds no folder to wait in
        # or to leave its turn in, and stops, once the listing for removal has begun
        gone = turns.with_name(turns.name + "-removed")
        try:
            os.rename(turns, gone)
        except OSError:
            gone = turns
        shutil.rmtree(gone, ignore_errors=True)
    return path


#: Bytes read back at a time for the digest (a multiple of :data:`.files.DIRECT_ALIGN`): a direct
#: read waits for the disk, so few and large (8 MiB read 5-10 % faster tables than 1 MiB here).
_READ_BACK_BYTES = 8 << 20


class _Digester:
    """The table read back and hashed in order by a thread of this process, up to where it is
    told the parts are written: the reads wait for the disk and hashlib lets go of the GIL, so
    the next part is made meanwhile (one process, a 2.9 GB table: 335-385 -> 522-542 MB/s)."""

    def __init__(self, fd: int, block, digest):
        self._fd, self._block, self._digest = fd, block, digest
        self._ends: queue.SimpleQueue = queue.SimpleQueue()
        self._size = 0
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="setpoints digest", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (end := self._ends.get()) is not None:
            if self._error is None:
                try:
                    self._size = _read_back(self._fd, self._block, self._digest, self._size, end)
                except BaseException as error:  # raised in the caller's thread
                    self._error = error

    def upto(self, end: int) -> None:
        """Hash the table up to byte ``end`` (later, in order); raises what a read raised."""
        if self._error is not None:
            raise self._error
        self._ends.put(end)

    def finish(self) -> int:
        """Wait for every byte asked for; returns how many are hashed."""
        self.close()
        if self._error is not None:
            raise self._error
        return self._size

    def close(self) -> None:
        if self._thread.is_alive():
            self._ends.put(None)
            self._thread.join()


def _read_back(fd: int, block, digest, size: int, end: int) -> int:
    """Feed bytes ``size..end-1`` of the table ``fd`` to ``digest`` through ``block`` (a buffer,
    page-aligned for a file opened for direct reads, whose reads are then of whole pages: size
    and end are multiples of a page there); returns ``end``."""
    with memoryview(block) as view:  # released before the block is closed
        while size < end:
            n = os.preadv(fd, [view[: min(end - size, len(view))]], size)
            if not n:
                raise OSError(f"the table being written ends at byte {size}, its part at {end}")
            digest.update(view[:n])
            size += n
    return size


def warm_worker(printer: bool = True, checks: bool = False) -> None:
    """Run by each worker as it starts, for a large show, while the parent solves the spline:
    this module's imports (the pipeline, sampling, flatness) and, with ``printer``, the compiled
    CSV printer (about 100 MB in each process, so only when a big CSV table is coming); with
    ``checks`` the compiled check grid (:mod:`vrbopt._check_kernel`)."""
    if printer and compiled_available():
        load_kernel()
    if checks:
        _check_kernel.warm()


def is_big(show: Show) -> bool:
    """Whether a show's setpoint table is long enough to pay for loading the compiled printer."""
    return compiled_available() and output_rows(show) >= COMPILED_MIN_ROWS


def _part_rows(task, compiled: bool) -> Iterator[Any]:
    """The setpoint rows of the output grid's samples a..b-1, evaluated chunk by chunk, as
    consecutive buffers."""
    return (part for samples in part_samples(task) for part in setpoint_rows(samples, task[3], compiled))


def _setpoint_task(task, compiled: bool) -> bytes:
    return b"".join(_part_rows(task, compiled))


#: Seconds between looks for the previous part's turn file: parts take tenths of a second.
TURN_POLL_S = 0.0005


def _placed_setpoint_task(indexed_task, compiled: bool, table: str, turns: str, direct: bool = False
                          ) -> tuple[int, bytes]:
    """Part ``k`` of the table (``indexed_task`` = (k, task)), written into the file ``table``
    where part ``k - 1`` ended, once that part is written; returns where this part ends and,
    with ``direct``, its last bytes short of a whole page, which the next part writes.

    Parts are computed in any order but written in turn: part ``k - 1``'s end offset is in the
    file ``turns/k-1`` (written aside and renamed, so it is read whole), which this task removes
    and replaces by ``turns/k``. Part 0 starts after the header. The tasks are submitted in
    order and a worker runs one at a time, so part ``k - 1`` is running or done while ``k``
    waits; if the table fails, the folder ``turns`` is renamed away and a waiting task stops.

    With ``direct`` the part is written past the page cache (O_DIRECT), in whole pages from a
    page-aligned buffer: it begins with the bytes part ``k - 1`` left over (kept after its end
    offset in its turn file; part 0's are the header) and leaves its own in its turn file."""
    k, task = indexed_task
    text = list(_part_rows(task, compiled))  # about 15 MB: one part waits in memory for its turn
    folder = Path(turns)
    start, before = len(_SETPOINT_HEADER), (_SETPOINT_HEADER if direct else b"")
    if k:
        previous = folder / str(k - 1)
        while True:
            try:
                line, _, before = previous.read_bytes().partition(b"\n")
                start = int(line)
                break
            except FileNotFoundError:
                if not folder.is_dir():
                    raise RuntimeError("the table was abandoned") from None
                time.sleep(TURN_POLL_S)
        previous.unlink()
    after = b""
    if direct:
        views = [memoryview(rows).cast("B") for rows in text]
        total = len(before) + sum(len(v) for v in views)
        staged = aligned_buffer(total)
        staged[: len(before)] = before
        at = len(before)
        for v in views:
            staged[at: at + len(v)] = v
            at += len(v)
        whole = total - total % DIRECT_ALIGN
        after = bytes(staged[whole:total])
        fd = os.open(table, os.O_WRONLY | os.O_DIRECT)
        try:
            pwrite_all(fd, memoryview(staged)[:whole], start - len(before))
        finally:
            os.close(fd)
        end = start - len(before) + total
    else:
        fd = os.open(table, os.O_WRONLY)
        end = start
        try:
            for rows in text:
                end = pwrite_all(fd, rows, end)
            start_writeback(fd, start, end - start)
        finally:
            os.close(fd)
    aside = folder / f"{k}.tmp"
    aside.write_bytes(b"%d\n" % end + after)
    os.rename(aside, folder / str(k))
    return end, after


def vrb_csv(result: ShowResult) -> Iterator[str | bytes | memoryview]:
    """``vrb.csv`` part by part: the VRB state on the output grid."""
    yield ",".join(vrb_columns()) + "\n"
    compiled = result.output_grid.count >= COMPILED_MIN_ROWS
    for t in result.output_grid.chunks(CHUNK_SAMPLES):
        yield vrb_rows(t, result.vrb.state(t), compiled)


def _vec(a: np.ndarray) -> list[float]:
    return [float(x) + 0.0 for x in a]


def plan_dict(result: ShowResult) -> dict:
    show = result.show
    return {
        "show": show.name,
        "vehicle_model": show.vehicle.as_dict(),
        "vehicles": [
            {"name": n, "clearance_m": float(r),
             **({"color": list(show.colours[n])} if n in show.colours else {}),
             **({} if show.clearance_vertical_m is None else {"clearance_vertical_m": float(show.clearance_vertical_m[k])})}
            for k, (n, r) in enumerate(zip(show.vehicle_names, show.clearance_m))
        ],
        "vrb_spline": {
            "degree": result.vrb.coordinates.degree,
            "cost_order": show.vrb_problem.cost_order,
            "segments": result.vrb.coordinates.n_pieces,
            "cost_per_coordinate": _vec(result.vrb.solution.cost) if result.vrb.solution else None,
        },
        "phases": [
            {
                "index": i,
                "kind": p.phase.kind,
                "start_s": p.phase.start_s,
                "end_s": p.phase.end_s,
                "formation": p.phase.formation,
                "method": p.phase.method,
                "slots": {
                    name: {"start_m": _vec(p.step.start_local[v]), "end_m": _vec(p.step.end_local[v]),
                           "slot": int(p.step.end_slots[v])}
                    for v, name in enumerate(show.vehicle_names)
                },
            }
            for i, p in enumerate(result.phases)
        ],
        "sample_rate_hz": show.rate_hz,
        "samples": result.output_grid.count,
    }


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None  # a lone vehicle has no pair


def margin_dict(m) -> dict:
    return {"margin": _finite_or_none(m.margin), "value": _finite_or_none(m.value), "limit": m.limit, "time_s": m.time_s}


def diagnostics_dict(result: ShowResult, timings: bool = True) -> dict:
    d = result.diagnostics
    c = d.clearance
    out = {
        "passed": d.passed,
        "tolerance": TOLERANCE,
        "min_separation": {  # the pair with the smallest margin (distance minus its own s_i + s_j)
            "certified_m": _finite_or_none(c.certified_m),
            "achieved_m": _finite_or_none(c.achieved_m),
            "margin_m": _finite_or_none(c.margin_m),
            "pair": list(c.pair),
            "time_s": c.time_s,
            "limit_m": c.limit_m,
            **({"horizontal_offset_m": c.offsets_m[0], "vertical_offset_m": c.offsets_m[1], "binding_radius": c.binds}
               if c.offsets_m else {}),
        },
        "worst_margins": {name: {q: margin_dict(m) for q, m in qs.items()} for name, qs in d.margins.items()},
        "certified_between_samples": {q: margin_dict(m) for q, m in d.extremes.items()},
        "check_rate_hz": result.show.check_rate_hz,
        "violations": [v.as_dict() for v in d.all_violations],
        "switch_continuity_max_relative_jump": d.switch_jump,
        "vrb_excursion_m": d.vrb_excursion_m,
        "vrb_spline": d.spline_status,
        "transitions": [{"phase": i, "method": name, "outcome": o.kind.value, "label": o.label, "reason": o.reason,
                         "solver_status": o.solver_status, "iterations": o.iterations, "text": str(o)}
                        for i, (name, o) in d.transitions.items()],
        "warnings": d.warnings,
    }
    if timings:
        out["timings_s"] = d.timings_s
    return out


def json_text(obj: dict) -> str:
    """Indented JSON with a final newline; NaN and infinities are refused (not valid JSON)."""
    return json.dumps(obj, indent=2, sort_keys=False, allow_nan=False) + "\n"


def write_outputs(result: ShowResult, out_dir: str | Path, timings: bool = True,
                  executor: Serial | None = None, table_format: str = "csv") -> list[Path]:
    """Write the tables (streamed: memory bounded whatever the show's length; the setpoints
    evaluated and formatted in tasks of ``executor``), as CSV or (``table_format="parquet"``)
    Parquet, and the JSON files; returns the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if table_format == "parquet":
        paths = write_parquet_tables(result, out, executor)
    else:
        paths = [write_setpoints_csv(result, out / "setpoints.csv", executor),
                 write_atomic(out / "vrb.csv", vrb_csv(result))]
    paths.append(write_atomic(out / "plan.json", json_text(plan_dict(result))))
    paths.append(write_atomic(out / "diagnostics.json", json_text(diagnostics_dict(result, timings))))
    return paths


TRACKING_COLUMNS = ["t_s", "vehicle", "x_plan_m", "y_plan_m", "z_plan_m", "x_m", "y_m", "z_m", "position_error_m",
                    "attitude_error_deg", "f1_n", "f2_n", "f3_n", "f4_n"]


def tracking_csv(sim: SimulationResult, names: tuple[str, ...], rate_hz: float) -> str:
    """The closed loop's long-format table at ``rate_hz`` (a whole divisor of the control rate is
    exact): planned and flown positions, errors and actual rotor forces."""
    stride = max(1, int(round(sim.settings.control_rate_hz / rate_hz)))
    sel = np.arange(0, sim.t.size, stride)
    n_t, n_v = sel.size, len(names)
    cols = [np.repeat(sim.t[sel], n_v), Labels(tuple(names), np.tile(np.arange(n_v), n_t))]
    for src in (sim.planned, sim.position):
        for a in range(3):
            cols.append(src[sel, :, a].ravel())
    cols.append(sim.position_error_m[sel].ravel())
    cols.append(np.degrees(sim.attitude_error_rad[sel]).ravel())
    for a in range(4):
        cols.append(sim.rotor_force_n[sel, :, a].ravel())
    return rows_to_text(TRACKING_COLUMNS, cols)
