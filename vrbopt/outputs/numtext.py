"""CSV rows printed by compiled code, byte for byte as Python's ``"%.10g" % (x + 0.0)`` would.

Python's ``%`` formatting costs about 200 ns a number, which made the setpoint table the slowest
stage of a big show. Here a Numba kernel prints whole rows. It rounds each number to 10
significant digits in floating point: ``|x|`` is scaled to s in [1e9, 1e10) by exact powers of
ten (1e0..1e22), and each of those r roundings moves s by at most 1e10 * 2^-53 = 1.11e-6. So
when s's fraction is farther than 2.5e-6 r from one half, s rounds to the integer the exact value
rounds to; %g then lays out the digits (fixed notation for decimal exponents -4..9, trailing
zeros stripped, exponents of at least two digits). Everything else (near-halves, about 5e-6 of
numbers between 1e-13 and 1e32, a little more beyond; subnormals, NaN and infinities) is handed
back, and that row is printed by Python's own ``%`` instead. The text is therefore exactly
Python's whatever the values; the tests compare both on millions of numbers, ties, powers of ten
and the notation boundaries.

The kernel is compiled at first use and cached beside its source (a few seconds, once).
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np

from . import _numtext_kernel


@dataclass(frozen=True)
class Labels:
    """A string column as an index (n,) into a few distinct labels (a CSV's vehicle names)."""

    labels: tuple[str, ...]
    index: np.ndarray

    def __len__(self) -> int:
        return len(self.index)


_kernel = None

#: Tables of fewer rows are printed by Python's ``%`` (about 7 us a row): loading the kernel costs
#: about a second per process (Numba's import and its cached machine code).
COMPILED_MIN_ROWS = 150_000


@lru_cache(maxsize=1)
def compiled_available() -> bool:
    """Whether Numba is installed (the ``fast-csv`` extra); without it every table is printed by
    Python's ``%`` (the same bytes, about five times slower on big tables)."""
    return importlib.util.find_spec("numba") is not None


def load_kernel():
    """The Numba kernel, compiled (or loaded from its cache) on first use."""
    global _kernel
    if _kernel is None:
        import numba

        # nogil: a Dask worker may run tasks in threads
        _kernel = numba.njit(_numtext_kernel.SIGNATURE, cache=True, nogil=True)(_numtext_kernel.format_rows)
    return _kernel


#: Bytes a number can take: sign, 10 digits, point, exponent ("-1.234567891e-100").
_NUMBER_BYTES = 17


def format_rows(values: np.ndarray, layout: list[int], labels: list[Labels], compiled: bool = True) -> memoryview:
    """CSV rows (each ended by a newline; UTF-8 bytes) of ``values`` (n, k) float64 and label
    columns, by the kernel or (``compiled`` False) by Python: :func:`format_parts` in one buffer
    (the kernel's own where Python printed no row).

    ``layout`` lists the row's columns in order: ``j >= 0`` is float column ``values[:, j]``,
    ``-1 - j`` is ``labels[j]``. Numbers are printed as ``"%.10g" % (x + 0.0)``."""
    parts = format_parts(values, layout, labels, compiled)
    return memoryview(parts[0]) if len(parts) == 1 else memoryview(b"".join(parts))


def format_parts(values: np.ndarray, layout: list[int], labels: list[Labels], compiled: bool = True
                 ) -> list[Any]:
    """The text of :func:`format_rows` as consecutive buffers (uint8 arrays and bytes), not
    joined: the kernel's buffer in slices, and between them the rows it handed back to Python.
    A chunk of 16,000 rows of a big team has such a row more often than not, and joining the
    slices copied 8 MB into a new object each time (0.26 us a row, 14 % of printing)."""
    values = np.ascontiguousarray(values, dtype=np.float64)
    n = values.shape[0]
    if any(len(lab.index) != n for lab in labels):
        raise ValueError("columns of unequal length")
    if n == 0:
        return [b""]
    if not compiled or not compiled_available():
        return [b"".join(python_rows(values, layout, labels, np.arange(n)))]
    # every label column's labels in one pool: label j of column c is entry first[c] + j
    encoded = [s.encode() for lab in labels for s in lab.labels]
    pool = np.frombuffer(b"".join(encoded) or b"\0", dtype=np.uint8).copy()
    label_len = np.array([len(b) for b in encoded] or [0], dtype=np.int64)
    label_start = np.concatenate([[0], np.cumsum(label_len)[:-1]]).astype(np.int64)
    first = np.cumsum([0] + [len(lab.labels) for lab in labels])
    label_index = (np.stack([np.asarray(lab.index, dtype=np.int64) + f for lab, f in zip(labels, first)])
                   if labels else np.zeros((1, n), np.int64))
    layout_arr = np.asarray(layout, dtype=np.int64)
    row_bytes = len(layout) * (max(_NUMBER_BYTES, int(label_len.max())) + 1)
    out = np.empty(n * row_bytes + _NUMBER_BYTES, dtype=np.uint8)  # a number's spare writes past the end
    row_end = np.empty(n, dtype=np.int64)
    failed = np.zeros(n, dtype=np.bool_)
    load_kernel()(values, layout_arr, pool, label_start, label_len, label_index, out, row_end, failed)
    if not failed.any():
        return [out[: row_end[-1]]]
    parts: list[Any] = []
    start = 0
    failed_rows = np.flatnonzero(failed)
    for i, text in zip(failed_rows, python_rows(values, layout, labels, failed_rows)):
        parts.append(out[start: row_end[i]])  # the failed row itself wrote nothing
        parts.append(text)
        start = row_end[i]
    parts.append(out[start: row_end[-1]])
    return parts


def python_rows(values: np.ndarray, layout: list[int], labels: list[Labels], rows: np.ndarray) -> list[bytes]:
    """The rows ``rows`` of :func:`format_rows`, one text each, printed by Python's ``%``."""
    line = ",".join("%.10g" if j >= 0 else "%s" for j in layout) + "\n"
    columns = [(values[rows, j] + 0.0).tolist() if j >= 0
               else [labels[-1 - j].labels[k] for k in labels[-1 - j].index[rows]] for j in layout]
    return [(line % row).encode() for row in zip(*columns)]
