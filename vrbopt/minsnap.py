"""Minimum-snap (or any cost order) piecewise polynomials through keyframes.

The problem is plain data (:class:`MinSnapProblem`); a back-end turns it into a
:class:`MinSnapSolution`. Two back-ends sit behind :func:`solve`:

- ``"banded"`` (default): equality constraints only. The KKT system, ordered knot by knot
  (multipliers of knot 0, coefficients of segment 0, multipliers of knot 1, ...), is banded with a
  half-bandwidth independent of the number of segments, so LAPACK's banded LU solves it in time
  linear in the number of segments.
- ``"clarabel"``: the same QP through cvxpy and Clarabel (see :mod:`vrbopt.qp`), which also takes
  bounds on a coordinate over the whole trajectory.

Coefficients are in ascending powers of normalised local time per segment (see
:mod:`vrbopt.polynomial`); the cost of segment s is ``h_s^(1 - 2r) a^T Qhat a`` with ``Qhat`` on
[0, 1], so nothing is raised to large powers of physical time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import lru_cache
from math import comb, factorial

import numpy as np
from scipy.linalg.lapack import dgbsv as _gbsv
from scipy.sparse import csr_matrix

from .errors import SolverError
from .polynomial import PiecewisePolynomial


@dataclass(frozen=True, eq=False)
class MinSnapProblem:
    """A minimum-derivative spline problem over fixed times, for D independent axes.

    Attributes
    ----------
    breaks : (M+1,) float, s. Keyframe times, strictly increasing.
    values : (M+1, D) float. Keyframe values (every keyframe fixes every axis).
    fixed : (M+1, K, D) float. ``fixed[j, k-1, d]`` is the prescribed k-th derivative of axis d
        at keyframe j, NaN where free (rest conditions already filled in).
    cost_order : int. r: the cost is the integrated squared r-th derivative (4 = snap).
    degree : int. Polynomial degree of every segment.
    continuity : int. Derivatives 1..continuity are continuous at interior keyframes.
    lower, upper : (D,) float or None. Bounds on each axis over the whole trajectory (NaN = none).
    """

    breaks: np.ndarray
    values: np.ndarray
    fixed: np.ndarray
    cost_order: int
    degree: int
    continuity: int
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None

    @property
    def n_segments(self) -> int:
        return self.breaks.size - 1

    @property
    def n_axes(self) -> int:
        return self.values.shape[1]

    @property
    def has_bounds(self) -> bool:
        return any(b is not None and np.any(np.isfinite(b)) for b in (self.lower, self.upper))


@dataclass(frozen=True, eq=False)
class MinSnapSolution:
    """Result of a solve: the trajectory, its cost per axis, and how the solve went."""

    trajectory: PiecewisePolynomial
    cost: np.ndarray  # (D,) integrated squared r-th derivative per axis
    status: str
    backend: str
    solve_time_s: float
    max_constraint_residual: float


def auto_degree(n_segments: int, cost_order: int, n_conditions: int) -> int:
    """Smallest odd degree >= 2r-1 with at least as many coefficients as conditions.

    ``n_conditions`` counts every equality: values at both ends of every segment, continuity rows
    and fixed derivatives (rest conditions included).
    """
    degree = 2 * cost_order - 1
    while n_segments * (degree + 1) < n_conditions:
        degree += 2
    return degree


def make_problem(
    breaks: np.ndarray,
    values: np.ndarray,
    derivatives: np.ndarray | None = None,
    *,
    cost_order: int = 4,
    rest_order: int | None = None,
    degree: int | None = None,
    continuity: int | None = None,
    lower: np.ndarray | None = None,
    upper: np.ndarray | None = None,
) -> MinSnapProblem:
    """Validate inputs and fill rest conditions into a :class:`MinSnapProblem`.

    Parameters
    ----------
    breaks : (M+1,) keyframe times, s, strictly increasing, M >= 1.
    values : (M+1,) or (M+1, D) keyframe values.
    derivatives : (M+1, K, D) optional; ``derivatives[j, k-1, d]`` fixes the k-th derivative of
        axis d at keyframe j; NaN leaves it free.
    cost_order : r, the derivative whose square is integrated (4 = snap).
    rest_order : derivatives 1..rest_order are zero at the first and last keyframe unless
        ``derivatives`` gives them; default ``cost_order``; 0 leaves the ends free.
    degree : polynomial degree; default :func:`auto_degree` (7 for minimum snap, 9 for a single
        segment with rest to snap at both ends).
    continuity : derivatives 1..continuity continuous at interior keyframes; default ``cost_order``.
    lower, upper : (D,) bounds over the whole trajectory (NaN = none); need the clarabel back-end.
    """
    breaks = np.asarray(breaks, dtype=float)
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    if breaks.ndim != 1 or breaks.size < 2:
        raise ValueError("need at least two keyframe times")
    if not np.all(np.isfinite(breaks)) or not np.all(np.diff(breaks) > 0):
        raise ValueError("keyframe times must be finite and strictly increasing")
    if values.shape[0] != breaks.size or not np.all(np.isfinite(values)):
        raise ValueError("values must be finite with one row per keyframe time")
    if cost_order < 1:
        raise ValueError("cost_order must be at least 1")
    rest_order = cost_order if rest_order is None else int(rest_order)
    continuity = cost_order if continuity is None else int(continuity)
    if continuity < cost_order - 1:
        raise ValueError("continuity must be at least cost_order - 1 for a unique optimum")
    n_seg, n_axes = breaks.size - 1, values.shape[1]
    k_max = max(rest_order, 0 if derivatives is None else np.asarray(derivatives).shape[1])
    fixed = np.full((breaks.size, k_max, n_axes), np.nan)
    if derivatives is not None:
        derivatives = np.asarray(derivatives, dtype=float)
        if derivatives.ndim != 3 or derivatives.shape[0] != breaks.size or derivatives.shape[2] != n_axes:
            raise ValueError("derivatives must have shape (keyframes, K, axes)")
        if np.any(np.isinf(derivatives)):
            raise ValueError("derivatives must be finite or NaN (free)")
        fixed[:, : derivatives.shape[1]] = derivatives
    for j in (0, breaks.size - 1):
        rest = fixed[j, :rest_order]
        rest[np.isnan(rest)] = 0.0
    given = ~np.isnan(fixed)
    if degree is None:
        fixed_rows = int(given.sum(axis=(0, 1)).max())  # the axis with the most fixed derivatives
        degree = auto_degree(n_seg, cost_order, 2 * n_seg + continuity * (n_seg - 1) + fixed_rows)
    degree = int(degree)
    if degree < cost_order or degree < continuity:
        raise ValueError(f"degree {degree} is too low for cost order {cost_order} and continuity {continuity}")
    if np.any(given[:, degree:]):
        raise ValueError(f"a fixed derivative is of order above the degree {degree}")
    if breaks.size > 2 and np.any(given[1:-1, continuity:]):
        raise ValueError(f"interior keyframes may fix derivatives up to order {continuity} only")
    # A polynomial of degree < r has no cost; the constraints must pin it down (Hermite count).
    pins = breaks.size + given[:, : max(cost_order - 1, 0), :].sum(axis=(0, 1))  # (D,)
    for d in np.flatnonzero(pins < cost_order):
        raise ValueError(
            f"axis {d}: {pins[d]} conditions do not determine a unique trajectory of cost order "
            f"{cost_order} (need {cost_order}); add keyframes, derivatives or rest conditions"
        )

    def _bound(b):
        if b is None:
            return None
        b = np.broadcast_to(np.asarray(b, dtype=float), (n_axes,)).copy()
        return b if np.any(np.isfinite(b)) else None

    return MinSnapProblem(breaks, values, fixed, cost_order, degree, continuity, _bound(lower), _bound(upper))


# ---------------------------------------------------------------------------------- structure
@lru_cache(maxsize=64)
def _binomials(degree: int) -> np.ndarray:
    """(degree+1, degree+1) table comb(i, k), read-only."""
    table = np.array([[comb(i, k) for k in range(degree + 1)] for i in range(degree + 1)], dtype=float)
    table.setflags(write=False)
    return table


@lru_cache(maxsize=64)
def segment_cost_matrix(degree: int, cost_order: int) -> np.ndarray:
    """Qhat on tau in [0, 1]: ``a^T Qhat a = integral_0^1 (d^r p / dtau^r)^2 dtau``."""
    r = cost_order
    i = np.arange(degree + 1)
    f = np.ones(degree + 1)
    for m in range(r):
        f = f * (i - m)
    f[i < r] = 0.0
    denom = i[:, None] + i[None, :] - 2 * r + 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(denom > 0, np.outer(f, f) / np.where(denom > 0, denom, 1.0), 0.0)
    q.setflags(write=False)
    return q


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
class _Structure:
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
    matrix: object  # scipy CSR of A with data in the order of the entries (see ``csr_order``)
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
def _structure(n_seg: int, degree: int, cost_order: int, continuity: int, pattern_bits: bytes, pattern_shape: tuple) -> _Structure:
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
    fixed_rows, fixed_knot, fixed_k = [], [], []
    for j in np.flatnonzero(n_fixed):
        for q, k in enumerate(np.flatnonzero(pattern[j]) + 1):
            row = row_start[j] + base_count[j] + q
            fixed_rows.append(row), fixed_knot.append(j), fixed_k.append(k)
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
    fixed_k = np.array(fixed_k, dtype=int)
    # the constraint matrix as CSR, filled later with each problem's values in the stored order
    order = np.lexsort((cols, rows))
    matrix = csr_matrix((np.ones(rows.size), (rows[order], cols[order])), shape=(n_rows, n_seg * n))
    if matrix.nnz != rows.size:
        raise AssertionError("constraint entries must be unique")
    return _Structure(
        rows, cols, base.astype(float), power, knot.astype(int), segs.astype(int), row_start, start_rows, end_rows,
        np.array(fixed_rows, dtype=int), np.array(fixed_knot, dtype=int), fixed_k,
        np.array([float(factorial(int(k))) for k in fixed_k]), matrix, order,
        ki, kj, q_vals.size, q_vals, lam_rows, seg_rows, n_rows + n_seg * n, kl, ku, (kl + ku + ki - kj, kj),
    )


def _structure_for(problem: MinSnapProblem, axes: np.ndarray) -> _Structure:
    pattern = ~np.isnan(problem.fixed[:, :, axes[0]])
    return _structure(problem.n_segments, problem.degree, problem.cost_order, problem.continuity,
                      np.packbits(pattern).tobytes(), pattern.shape)


def _values(st: _Structure, problem: MinSnapProblem, axes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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
    st = _structure_for(problem, axes)
    vals, rhs = _values(st, problem, axes)
    return EqualitySystem(st.rows, st.cols, vals, rhs, st.row_start, problem.n_segments * (problem.degree + 1))


def axis_groups(problem: MinSnapProblem) -> list[np.ndarray]:
    """Axes grouped by their pattern of fixed derivatives (one factorisation per group)."""
    groups: dict[bytes, list[int]] = {}
    for a in range(problem.n_axes):
        key = np.packbits(~np.isnan(problem.fixed[:, :, a])).tobytes()
        groups.setdefault(key, []).append(a)
    return [np.array(g) for g in groups.values()]


def segment_weights(problem: MinSnapProblem) -> np.ndarray:
    """(S,) cost weights h_s^(1-2r) of each segment in normalised time."""
    return np.diff(problem.breaks) ** (1 - 2 * problem.cost_order)


def _to_trajectory(problem: MinSnapProblem, x: np.ndarray) -> PiecewisePolynomial:
    coeffs = x.reshape(problem.n_segments, problem.degree + 1, problem.n_axes)
    return PiecewisePolynomial(problem.breaks, coeffs)


def _cost(problem: MinSnapProblem, x: np.ndarray) -> np.ndarray:
    """(D,) cost of coefficients ``x`` (S*(d+1), D)."""
    qhat = segment_cost_matrix(problem.degree, problem.cost_order)
    a = x.reshape(problem.n_segments, problem.degree + 1, -1)
    per_segment = np.sum(a * np.matmul(qhat, a), axis=1)  # (S, D)
    return segment_weights(problem) @ per_segment


def _residual(eq: EqualitySystem, x: np.ndarray, st: "_Structure | None" = None) -> float:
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
    return max(_residual(equality_system(problem, axes), x[:, axes]) for axes in axis_groups(problem))


# ---------------------------------------------------------------------------------- banded back-end
def _solve_banded(problem: MinSnapProblem) -> tuple[np.ndarray, float]:
    """Solve every axis group's KKT system by banded LU.

    Returns x ``(S*(d+1), D)`` and the largest relative constraint residual.
    """
    n_seg, n = problem.n_segments, problem.degree + 1
    w = segment_weights(problem)
    w_pad = np.concatenate([[np.inf], w, [np.inf]])
    w_knot = np.minimum(w_pad[:-1], w_pad[1:])
    x = np.zeros((n_seg * n, problem.n_axes))
    residual = 0.0
    for axes in axis_groups(problem):
        st = _structure_for(problem, axes)
        vals, rhs = _values(st, problem, axes)
        eq = EqualitySystem(st.rows, st.cols, vals, rhs, st.row_start, n_seg * n)
        # Scaling: the stationarity rows of segment s are divided by w_s * max|Qhat|; the
        # multipliers of knot j are measured in units of min(w_{j-1}, w_j) * max|Qhat|, so every
        # entry of the scaled matrix is at most 1 in magnitude whatever the segment lengths.
        kv = np.concatenate([st.q_vals, vals, vals * (w_knot[st.knot] / w[st.seg])])
        # LAPACK storage with kl extra rows for fill-in, in Fortran order so nothing is copied
        ab = np.zeros((2 * st.kl + st.ku + 1, st.size), order="F")
        ab[st.ab_index] = kv
        b = np.zeros((st.size, axes.size), order="F")
        b[st.lam_rows] = rhs
        _, _, z, info = _gbsv(st.kl, st.ku, ab, b, overwrite_ab=True, overwrite_b=True)
        if info != 0:
            raise SolverError(
                "min-snap: the keyframe conditions are inconsistent or too many for degree "
                f"{problem.degree} (singular KKT system, LAPACK gbsv info={info})"
            )
        xg = z[st.seg_rows]
        res = _residual(eq, xg, st)
        x[:, axes] = xg
        residual = max(residual, res)
    return x, residual


def bounds_certified(problem: MinSnapProblem, x: np.ndarray, subdivisions: int = 4) -> bool:
    """Whether coefficients x (S*(d+1), D) keep every bounded axis within its bounds at every time.

    Uses the Bernstein hull of each segment split into ``subdivisions`` parts (sufficient).
    """
    from .polynomial import subdivided_bernstein

    d = problem.degree
    hull = subdivided_bernstein(d, subdivisions).reshape(-1, d + 1)
    b = np.einsum("ij,sjd->sid", hull, x.reshape(problem.n_segments, d + 1, problem.n_axes))
    lo = -np.inf if problem.lower is None else np.where(np.isfinite(problem.lower), problem.lower, -np.inf)
    hi = np.inf if problem.upper is None else np.where(np.isfinite(problem.upper), problem.upper, np.inf)
    return bool(np.all(b >= lo - 1e-12) and np.all(b <= hi + 1e-12))


def solve(problem: MinSnapProblem, backend: str = "auto") -> MinSnapSolution:
    """Solve a min-snap problem.

    ``backend``: ``"banded"`` (equality constraints only), ``"clarabel"`` (cvxpy + Clarabel, takes
    bounds) or ``"auto"``: banded, and when the problem has bounds that the banded optimum does not
    provably satisfy, Clarabel. (An optimum that satisfies the bounds is the bounded optimum too.)
    Raises :class:`SolverError` when no valid solution is found.
    """
    t0 = time.perf_counter()
    if backend == "auto":
        x, residual = _solve_banded(problem)
        backend, status = "banded", "solved"
        if problem.has_bounds:
            if bounds_certified(problem, x):
                status = "solved (bounds inactive, certified)"
            else:
                backend = "clarabel"
    elif backend == "banded":
        if problem.has_bounds:
            raise ValueError("the banded back-end takes equality constraints only; use 'clarabel' or 'auto'")
        x, residual = _solve_banded(problem)
        status = "solved"
    elif backend != "clarabel":
        raise ValueError(f"unknown min-snap back-end {backend!r}")
    if backend == "clarabel":
        from .qp import solve_min_snap_qp

        x, status = solve_min_snap_qp(problem)
        residual = constraint_residual(problem, x)
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(x)):
        raise SolverError(f"min-snap ({backend}): the solution is not finite")
    tol = 1e-6 if backend == "clarabel" else 1e-8
    if residual > tol:
        raise SolverError(
            f"min-snap ({backend}): constraints violated by {residual:.3g} (relative) after solve; "
            "the keyframe conditions are inconsistent or ill-posed"
        )
    return MinSnapSolution(_to_trajectory(problem, x), _cost(problem, x), status, backend, elapsed, residual)


def min_snap(
    breaks: np.ndarray, values: np.ndarray, derivatives: np.ndarray | None = None, *,
    backend: str = "auto", **options,
) -> PiecewisePolynomial:
    """Minimum-snap piecewise polynomial through keyframes at fixed times.

    ``options`` are those of :func:`make_problem` (cost_order, rest_order, degree, continuity,
    lower, upper); ``backend`` those of :func:`solve`. Returns a :class:`PiecewisePolynomial`
    with breaks at the keyframe times and value shape ``(D,)``.

    Example
    -------
    >>> pp = min_snap([0.0, 1.0, 3.0], [[0.0], [1.0], [0.0]])
    >>> float(pp(1.0)[0])
    1.0
    """
    return solve(make_problem(breaks, values, derivatives, **options), backend).trajectory
