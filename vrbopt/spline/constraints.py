"""The equality constraints of the min-snap QP: their layout, cached per problem shape.

Rows are grouped by keyframe (values at both ends of each segment, continuity of derivatives
1..c at interior keyframes, fixed derivatives), and the structure (which entries exist, their
base values and where they sit in the banded KKT system) depends only on the problem's shape:
it is built once per shape and cached, so repeated solves of one shape only fill in numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from math import comb, factorial
from typing import Any

import numpy as np
from scipy.sparse import csr_matrix

from ..polynomial import subdivided_bernstein
from .problem import MinSnapProblem, segment_cost_matrix


@lru_cache(maxsize=64)
def _binomials(degree: int) -> np.ndarray:
    """(degree+1, degree+1) table comb(i, k), read-only."""
    table = np.array([[comb(i, k) for k in range(degree + 1)] for i in range(degree + 1)], dtype=float)
    table.setflags(write=False)
    return table


@dataclass(frozen=True, eq=False)
class EqualitySystem:
    """Constraints ``A x = b`` in natural variable order ``x = [a_0; a_1; ...]`` (segment-major).

    Rows are grouped by keyframe: ``row_start[j]`` is the first row of keyframe j. ``rows, cols,
    vals`` are COO triplets; ``rhs`` is ``(n_rows, n_axes_in_group)``.
    """

    rows: np.ndarray
    cols: np.ndarray
    vals: np.ndarray
    rhs: np.ndarray
    row_start: np.ndarray  # (M+2,)
    n_vars: int


@dataclass(frozen=True, eq=False)
class Structure:
    """What the constraints and the KKT system look like, independent of the times and values.

    Built once per (segments, degree, continuity, cost order, pattern of fixed derivatives) and
    cached, so repeated solves of one shape only fill in numbers. Constraint entry e has value
    ``base[e] * (hmin / h_side)^power[e]`` (continuity rows) or ``base[e]``; ``knot[e]`` and
    ``seg[e]`` say where it sits.
    """

    rows: np.ndarray
    cols: np.ndarray
    base: np.ndarray
    power: np.ndarray  # 0 except on continuity entries
    knot: np.ndarray  # keyframe whose row holds the entry
    seg: np.ndarray  # segment whose coefficient the entry multiplies
    row_start: np.ndarray
    start_rows: np.ndarray  # (S,) rows "segment s starts at value s"
    end_rows: np.ndarray  # (S,) rows "segment s ends at value s+1"
    fixed_rows: np.ndarray  # rows of fixed derivatives
    fixed_knot: np.ndarray
    fixed_k: np.ndarray
    fixed_factorial: np.ndarray
    matrix: Any  # scipy CSR of A with data in the order of the entries (see ``csr_order``)
    csr_order: np.ndarray
    # banded KKT
    ki: np.ndarray
    kj: np.ndarray
    n_q: int  # the first n_q KKT entries are the (constant, scaled) cost blocks
    q_vals: np.ndarray
    lam_rows: np.ndarray  # KKT position of each natural constraint row
    seg_rows: np.ndarray  # KKT positions of the coefficients, segment-major
    size: int
    kl: int
    ku: int
    ab_index: tuple[np.ndarray, np.ndarray]


@lru_cache(maxsize=32)
def _structure(n_seg: int, degree: int, cost_order: int, continuity: int, pattern_bits: bytes, pattern_shape: tuple) -> Structure:
    pattern = np.unpackbits(np.frombuffer(pattern_bits, dtype=np.uint8), count=int(np.prod(pattern_shape))).reshape(pattern_shape).astype(bool)
    n = degree + 1
    c = continuity
    binomials = _binomials(degree)
    n_fixed = pattern.sum(axis=1)
    base_count = np.full(n_seg + 1, 2 + c)
    base_count[0] = base_count[-1] = 1
    m = base_count + n_fixed
    row_start = np.concatenate([[0], np.cumsum(m)])
    seg = np.arange(n_seg)
    parts = []  # (rows, cols, base, power, knot, seg)

    def add(rows, cols, base, power, knot, segs):
        size = np.broadcast(rows, cols).size
        parts.append([np.broadcast_to(np.asarray(a), (size,)) for a in (rows, cols, base, power, knot, segs)])

    start_rows = row_start[seg] + np.where(seg == 0, 0, 1)
    add(start_rows, seg * n, 1.0, 0, seg, seg)
    end_rows = row_start[seg + 1]
    add(np.repeat(end_rows, n), (seg[:, None] * n + np.arange(n)[None, :]).ravel(), 1.0, 0, np.repeat(seg + 1, n), np.repeat(seg, n))
    if n_seg > 1:
        knots = np.arange(1, n_seg)
        for k in range(1, c + 1):
            r_k = row_start[knots] + 2 + (k - 1)
            i_k = np.arange(k, n)
            add(np.repeat(r_k, i_k.size), ((knots - 1)[:, None] * n + i_k[None, :]).ravel(),
                np.tile(binomials[k:, k], knots.size), k, np.repeat(knots, i_k.size), np.repeat(knots - 1, i_k.size))
            add(r_k, knots * n + k, -1.0, k, knots, knots)
    fixed_rows: list[int] = []
    fixed_knot: list[int] = []
    fixed_k: list[int] = []
    for j in np.flatnonzero(n_fixed):
        for q, k_np in enumerate(np.flatnonzero(pattern[j]) + 1):
            k = int(k_np)
            row = int(row_start[j] + base_count[j] + q)
            fixed_rows.append(int(row))
            fixed_knot.append(int(j))
            fixed_k.append(int(k))
            if j < n_seg:
                add(row, j * n + k, 1.0, 0, j, j)
            else:
                i_k = np.arange(k, n)
                add(np.full(i_k.size, row), (n_seg - 1) * n + i_k, binomials[k:, k], 0, j, n_seg - 1)
    rows, cols, base, power, knot, segs = (np.concatenate([p[i] for p in parts]) for i in range(6))
    power = power.astype(int)

    # KKT ordering: multipliers of knot 0, coefficients of segment 0, multipliers of knot 1, ...
    n_rows = int(row_start[-1])
    lam_off = row_start[:-1] + np.arange(n_seg + 1) * n
    var_off = row_start[1:-1] + np.arange(n_seg) * n
    lam_rows = np.arange(n_rows) + np.repeat(lam_off - row_start[:-1], m)
    seg_rows = (var_off[:, None] + np.arange(n)[None, :]).ravel()
    qhat = segment_cost_matrix(degree, cost_order)
    qi, qj = np.nonzero(qhat)
    lam_pos, var_pos = lam_rows[rows], seg_rows[cols]
    ki = np.concatenate([(var_off[:, None] + qi[None, :]).ravel(), lam_pos, var_pos])
    kj = np.concatenate([(var_off[:, None] + qj[None, :]).ravel(), var_pos, lam_pos])
    kl, ku = int(np.max(ki - kj)), int(np.max(kj - ki))
    q_vals = np.tile(qhat[qi, qj] / float(np.max(np.abs(qhat))), n_seg)
    fixed_k_arr = np.array(fixed_k, dtype=int)
    # the constraint matrix as CSR, filled later with each problem's values in the stored order
    order = np.lexsort((cols, rows))
    matrix = csr_matrix((np.ones(rows.size), (rows[order], cols[order])), shape=(n_rows, n_seg * n))
    if matrix.nnz != rows.size:
        raise AssertionError("constraint entries must be unique")
    return Structure(
        rows, cols, base.astype(float), power, knot.astype(int), segs.astype(int), row_start, start_rows, end_rows,
        np.array(fixed_rows, dtype=int), np.array(fixed_knot, dtype=int), fixed_k_arr,
        np.array([float(factorial(int(k))) for k in fixed_k_arr]), matrix, order,
        ki, kj, q_vals.size, q_vals, lam_rows, seg_rows, n_rows + n_seg * n, kl, ku, (kl + ku + ki - kj, kj),
    )


def clear_caches() -> None:
    """Forget every cached problem structure (the next solve of any shape is a cold one)."""
    _structure.cache_clear()


def structure_for(problem: MinSnapProblem, axes: np.ndarray) -> Structure:
    pattern = ~np.isnan(problem.fixed[:, :, axes[0]])
    return _structure(problem.n_segments, problem.degree, problem.cost_order, problem.continuity,
                      np.packbits(pattern).tobytes(), pattern.shape)


def constraint_values(st: Structure, problem: MinSnapProblem, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Constraint values (entries) and right-hand sides (rows, axes) for this problem's numbers.

    Continuity rows are scaled by hmin^k / k! and fixed-derivative rows by h^k / k!, so every
    entry is at most a binomial coefficient and every unknown a plain coefficient.
    """
    h = np.diff(problem.breaks)
    h_pad = np.concatenate([[np.inf], h, [np.inf]])
    hmin = np.minimum(h_pad[:-1], h_pad[1:])  # per knot
    vals = st.base * (hmin[st.knot] / h[st.seg]) ** st.power
    rhs = np.zeros((st.row_start[-1], axes.size))
    rhs[st.start_rows] = problem.values[:-1][:, axes]
    rhs[st.end_rows] = problem.values[1:][:, axes]
    if st.fixed_rows.size:
        h_fix = h[np.minimum(st.fixed_knot, h.size - 1)]
        scale = h_fix**st.fixed_k / st.fixed_factorial
        rhs[st.fixed_rows] = problem.fixed[st.fixed_knot, st.fixed_k - 1][:, axes] * scale[:, None]
    return vals, rhs


def equality_system(problem: MinSnapProblem, axes: np.ndarray) -> EqualitySystem:
    """The constraints for a group of axes that share one pattern of fixed derivatives."""
    st = structure_for(problem, axes)
    vals, rhs = constraint_values(st, problem, axes)
    return EqualitySystem(st.rows, st.cols, vals, rhs, st.row_start, problem.n_segments * (problem.degree + 1))


def axis_groups(problem: MinSnapProblem) -> list[np.ndarray]:
    """Axes grouped by their pattern of fixed derivatives (one factorisation per group)."""
    given = problem.fixed == problem.fixed  # not NaN
    if (given == given[:, :, :1]).all():
        return [np.arange(problem.n_axes)]  # the usual case: one pattern
    groups: dict[bytes, list[int]] = {}
    for a in range(problem.n_axes):
        key = np.packbits(~np.isnan(problem.fixed[:, :, a])).tobytes()
        groups.setdefault(key, []).append(a)
    return [np.array(g) for g in groups.values()]


def residual(eq: EqualitySystem, x: np.ndarray, st: Structure | None = None) -> float:
    """Largest violation of ``A x = b`` relative to the largest right-hand side; x (n_vars, G).

    With the problem's structure the product runs through its cached CSR matrix."""
    if st is not None:
        st.matrix.data[:] = eq.vals[st.csr_order]  # the cached pattern, this problem's numbers
        ax = st.matrix @ x
    else:
        n_rows, n_axes = eq.rhs.shape
        rows = (eq.rows[None, :] + n_rows * np.arange(n_axes)[:, None]).ravel()
        ax = np.bincount(rows, weights=(x[eq.cols].T * eq.vals[None, :]).ravel(),
                         minlength=n_rows * n_axes).reshape(n_axes, n_rows).T
    worst = float(np.max(np.abs(ax - eq.rhs)))
    return worst / (1.0 + float(np.max(np.abs(eq.rhs))))


def constraint_residual(problem: MinSnapProblem, x: np.ndarray) -> float:
    """Largest relative violation of the equality constraints by coefficients x (S*(d+1), D)."""
    return max(residual(equality_system(problem, axes), x[:, axes]) for axes in axis_groups(problem))


def bounds_certified(problem: MinSnapProblem, x: np.ndarray, subdivisions: int = 4) -> bool:
    """Whether coefficients x (S*(d+1), D) keep every bounded axis within its bounds at every time.

    Uses the Bernstein hull of each segment split into ``subdivisions`` parts (sufficient).
    """
    d = problem.degree
    hull = subdivided_bernstein(d, subdivisions).reshape(-1, d + 1)
    b = np.einsum("ij,sjd->sid", hull, x.reshape(problem.n_segments, d + 1, problem.n_axes))
    lo = -np.inf if problem.lower is None else np.where(np.isfinite(problem.lower), problem.lower, -np.inf)
    hi = np.inf if problem.upper is None else np.where(np.isfinite(problem.upper), problem.upper, np.inf)
    return bool(np.all(b >= lo - 1e-12) and np.all(b <= hi + 1e-12))
