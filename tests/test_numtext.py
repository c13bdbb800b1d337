"""The compiled CSV printer against Python's own ``"%.10g" % (x + 0.0)``, the text it must
reproduce byte for byte (setpoint tables are compared with ``cmp`` across versions)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vrbopt.outputs.numtext import Labels, format_rows


def python_text(values: np.ndarray) -> bytes:
    return "".join("%.10g\n" % (x + 0.0) for x in values.tolist()).encode()


def compiled_text(values: np.ndarray) -> bytes:
    return bytes(format_rows(np.asarray(values, dtype=float)[:, None], [0], []))


def test_random_bit_patterns_over_every_exponent():
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2**63 - 2**52, size=400_000, dtype=np.int64)  # every finite magnitude
    values = bits.view(np.float64) * rng.choice([-1.0, 1.0], size=bits.size)
    assert compiled_text(values) == python_text(values)


def test_values_of_a_flight_table():
    rng = np.random.default_rng(8)
    values = np.concatenate([
        rng.standard_normal(300_000) * 10.0 ** rng.integers(-12, 6, 300_000),
        np.concatenate([np.round(rng.standard_normal(5_000), d) for d in range(12)]),  # short decimals
        rng.integers(-10**6, 10**6, 50_000).astype(float) / 8.0,  # exact binary fractions
    ])
    assert compiled_text(values) == python_text(values)


def test_decimal_ties_and_near_ties():
    """x = (m + 1/2) 10^k: the eleventh digit a five, so the rounding is decided by the binary
    value's far digits (or by round-half-even when it is exact)."""
    rng = np.random.default_rng(9)
    m = rng.integers(10**9, 10**10, 100_000).astype(float)
    k = rng.integers(-25, 15, 100_000)
    near = (m + 0.5) * 10.0 ** k
    exact = np.array([1234567890.5, 9999999999.5, 1000000000.5, 2500000000.5, 0.5, 1.5, 2.5, 1e15 + 0.5])
    values = np.concatenate([near, np.nextafter(near, 0), np.nextafter(near, np.inf), exact, -exact])
    assert compiled_text(values) == python_text(values)


def test_powers_of_ten_and_the_notation_boundaries():
    powers = 10.0 ** np.arange(-45, 46)
    edges = np.array([9.9999999995e-5, 9.99999999949e-5, 1e-4, 0.000123456789012, 9999999999.0, 9999999999.4,
                      9999999999.6, 1e10, 12345678901.0, 99999.999995, 99999.99999499, 0.0, -0.0, 1.0, -1.0,
                      1e-35, 9.99e-36, 1e35, 1.01e35, 5e-324, 1e-310, 2.2250738585072014e-308, 1.7976931348623157e308,
                      np.nan, np.inf, -np.inf])
    values = np.concatenate([powers, np.nextafter(powers, 0), np.nextafter(powers, np.inf), edges, -edges])
    assert compiled_text(values) == python_text(values)


def test_every_five_digit_half_at_every_digit_count():
    """The digits come in two halves of five, each printed by fixed-point fractions: every half
    h < 1e5, as the leading and as the trailing half, at each of the three notations."""
    h = np.arange(100_000, dtype=np.int64)
    leading = h[h >= 10_000] * 100_000 + 12_345  # ten-digit integers, exact in binary64
    trailing = 3_000_000_000 + h  # "3" then four zeros, then h's five digits
    integers = np.concatenate([leading, trailing]).astype(float)
    values = np.concatenate([integers, integers * 1e-12, -integers * 1e-9, integers * 1e7])
    assert compiled_text(values) == python_text(values)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=50))
def test_any_double(xs):
    values = np.array(xs, dtype=float)
    assert compiled_text(values) == python_text(values)


def test_rows_with_labels_and_a_row_python_prints():
    rng = np.random.default_rng(10)
    n = 2000
    values = rng.standard_normal((n, 3))
    values[17, 1] = np.nan  # printed by Python's % for that row
    values[18, 2] = 1234567890.5  # an exact tie: also handed to Python
    names = ("cf1", "drone-ü", "x")  # UTF-8 labels
    index = rng.integers(0, 3, n)
    layout = [0, -1, 1, -2, 2]
    got = bytes(format_rows(values, layout, [Labels(names, index), Labels(("a", "bb"), index % 2)]))
    expected = "".join(  # Python's % is the reference
        "%.10g,%s,%.10g,%s,%.10g\n" % (values[i, 0] + 0.0, names[index[i]], values[i, 1] + 0.0,  # noqa: UP031
                                      ("a", "bb")[index[i] % 2], values[i, 2] + 0.0) for i in range(n))
    assert got == expected.encode()


def test_a_number_equal_to_the_one_above_it_is_the_same_text():
    """Numbers equal to the one above them are copied from the row before (the time and the
    VRB's yaw repeat for every vehicle): runs of equal values of every length and notation,
    -0.0 under 0.0, and rows Python prints (a NaN, a tie) inside and between the runs."""
    rng = np.random.default_rng(12)
    n = 6000
    kinds = np.array([1.0, -2.5e-7, 12345.678901234, 3.0e21, -0.0, 0.0, 7.123456789e-3, 1e-300])
    runs = np.repeat(rng.integers(0, kinds.size, n // 3), 3)[:n]
    values = np.stack([kinds[runs], kinds[np.roll(runs, 1)], rng.standard_normal(n), kinds[runs] * 10.0], axis=1)
    values[100:103, 1] = np.nan  # three rows for Python in a run of equal numbers
    values[200, 0] = 1234567890.5  # a tie in a run
    values[201:205, 0] = values[200, 0]
    names = ("cf1", "cf2")
    index = np.arange(n) % 2
    got = bytes(format_rows(values, [0, -1, 1, 2, 3], [Labels(names, index)]))
    expected = "".join("%.10g,%s,%.10g,%.10g,%.10g\n" % (values[i, 0] + 0.0, names[index[i]], values[i, 1] + 0.0,  # noqa: UP031
                                                         values[i, 2] + 0.0, values[i, 3] + 0.0) for i in range(n))
    assert got == expected.encode()


def test_python_path_is_the_same_text():
    rng = np.random.default_rng(12)
    values = rng.standard_normal((500, 2))
    labels = [Labels(("a", "b"), rng.integers(0, 2, 500))]
    assert bytes(format_rows(values, [-1, 0, 1], labels, compiled=False)) == bytes(format_rows(values, [-1, 0, 1], labels))


def test_edge_shapes():
    assert bytes(format_rows(np.zeros((0, 2)), [0, 1], [])) == b""
    assert bytes(format_rows(np.zeros((2, 0)), [-1], [Labels(("a", "b"), np.array([1, 0]))])) == b"b\na\n"


def test_python_prints_only_a_few_rows():
    """The fast path is the rule: on a flight table's numbers, rows handed to Python are rare.
    (Counted through the kernel's own flags, not timed.)"""
    from vrbopt.outputs import numtext

    rng = np.random.default_rng(11)
    values = rng.standard_normal((20_000, 33)) * 10.0 ** rng.integers(-8, 4, (20_000, 33))
    values[::2, ::3] *= 1e-70  # rounding noise of a derivative that is zero in exact arithmetic
    values[::5, 1] = 1e250
    failed = np.zeros(20_000, dtype=np.bool_)
    out = np.empty(20_000 * 33 * 17 + 16, dtype=np.uint8)
    numtext.load_kernel()(values, np.arange(33), np.zeros(1, np.uint8), np.zeros(1, np.int64), np.zeros(1, np.int64),
                        np.zeros((1, 20_000), np.int64), out, np.empty(20_000, np.int64), failed)
    assert failed.mean() < 0.002


def test_a_shows_tables_are_the_same_printed_either_way(tmp_path, monkeypatch, paper_result):
    """The paper show's setpoints.csv and vrb.csv, printed by the kernel and by Python."""
    from vrbopt.outputs import tables

    out = {}
    for name, rows in (("kernel", 0), ("python", 10**12)):
        monkeypatch.setattr(tables, "COMPILED_MIN_ROWS", rows)
        tables.write_outputs(paper_result, tmp_path / name, timings=False)
        out[name] = {f: (tmp_path / name / f).read_bytes() for f in ("setpoints.csv", "vrb.csv")}
    assert out["kernel"] == out["python"]
    assert out["kernel"]["setpoints.csv"].count(b"\n") > 10_000


def test_without_numba_every_table_is_printed_by_python(tmp_path, monkeypatch, paper_result):
    """The fast-csv extra is optional: without Numba a table asked of the kernel is printed by
    Python, the same bytes, and no worker is started ahead to load it."""
    from vrbopt.outputs import numtext, tables

    values = np.random.default_rng(3).normal(size=(500, 4)) * 10.0 ** np.random.default_rng(4).integers(-30, 30, (500, 4))
    kernel = bytes(format_rows(values, [0, 1, 2, 3], [], compiled=True))
    monkeypatch.setattr(numtext, "compiled_available", lambda: False)
    monkeypatch.setattr(tables, "compiled_available", lambda: False)
    monkeypatch.setattr(numtext, "load_kernel", lambda: (_ for _ in ()).throw(AssertionError("numba is not here")))
    assert bytes(format_rows(values, [0, 1, 2, 3], [], compiled=True)) == kernel
    monkeypatch.setattr(tables, "COMPILED_MIN_ROWS", 0)  # a table the kernel would print
    assert not tables.is_big(paper_result.show)
    tables.write_outputs(paper_result, tmp_path / "out", timings=False)
    assert (tmp_path / "out" / "setpoints.csv").stat().st_size > 1_000_000


def test_rows_handed_back_leave_the_kernels_text_in_place():
    """Rows Python prints come back between slices of the kernel's one buffer, not joined into a
    copy of the whole chunk; together they are the text, each handed-back part one whole row."""
    from vrbopt.outputs.numtext import format_parts

    rng = np.random.default_rng(13)
    values = rng.standard_normal((3000, 3))
    values[[7, 1500, 1501, 2999], 1] = [np.nan, 1234567890.5, np.inf, 2.5e-7 + 5e-17]  # Python's rows
    layout = [0, -1, 1, 2]
    labels = [Labels(("cf1", "cf2"), np.arange(3000) % 2)]
    parts = format_parts(values, layout, labels)
    python = [p for p in parts if isinstance(p, bytes)]
    kernel = [p for p in parts if not isinstance(p, bytes)]
    assert len(python) >= 3 and all(p.count(b"\n") == 1 and p.endswith(b"\n") for p in python)
    assert len(kernel) == len(python) + 1 and all(k.base is kernel[0].base is not None for k in kernel)
    expected = "".join("%.10g,%s,%.10g,%.10g\n" % (values[i, 0] + 0.0, labels[0].labels[i % 2], values[i, 1] + 0.0,  # noqa: UP031
                                                 values[i, 2] + 0.0) for i in range(3000))
    assert b"".join(parts) == expected.encode() == bytes(format_rows(values, layout, labels))
