"""The min-snap problem as plain data, and what a solve returns.

Vocabulary (as in mav_trajectory_generation): *keyframes* are the times and values a spline passes
through; a *segment* is the polynomial between two keyframes. Coefficients are in ascending powers
of normalised local time per segment (see :mod:`vrbopt.polynomial`); the cost of segment s is
``h_s^(1 - 2r) a^T Qhat a`` with ``Qhat`` on [0, 1], so nothing is raised to large powers of
physical time.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import SpecError
from ..polynomial import PiecewisePolynomial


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
    """Smallest odd degree >= 2r-1 that leaves the optimiser at least one free coefficient per
    segment beyond the conditions.

    ``n_conditions`` counts every equality: values at both ends of every segment, continuity rows
    and fixed derivatives (rest conditions included). With no freedom left the "optimum" is the
    plain interpolant of the conditions, which can swing far from the keyframes (rest to snap at
    both ends of a short spline, or derivatives pinned at interior keyframes).
    """
    degree = 2 * cost_order - 1
    while n_segments * (degree + 1) < n_conditions + n_segments:
        degree += 2
    return degree


def _arrays(breaks, values, derivatives) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Keyframe arrays as floats, checked for shape and finiteness."""
    breaks = np.asarray(breaks, dtype=float)
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    if breaks.ndim != 1 or breaks.size < 2:
        raise SpecError("need at least two keyframe times")
    if not np.isfinite(breaks).all() or not (breaks[1:] > breaks[:-1]).all():
        raise SpecError("keyframe times must be finite and strictly increasing")
    if values.shape[0] != breaks.size or not np.isfinite(values).all():
        raise SpecError("values must be finite with one row per keyframe time")
    if derivatives is not None:
        derivatives = np.asarray(derivatives, dtype=float)
        if derivatives.ndim != 3 or derivatives.shape[0] != breaks.size or derivatives.shape[2] != values.shape[1]:
            raise SpecError("derivatives must have shape (keyframes, K, axes)")
        if np.any(np.isinf(derivatives)):
            raise SpecError("derivatives must be finite or NaN (free)")
    return breaks, values, derivatives


def _fixed_derivatives(n_knots: int, n_axes: int, derivatives: np.ndarray | None, rest_order: int) -> np.ndarray:
    """(M+1, K, D) prescribed derivatives with the rest conditions at both ends filled in."""
    k_max = max(rest_order, 0 if derivatives is None else derivatives.shape[1])
    fixed = np.full((n_knots, k_max, n_axes), np.nan)
    if derivatives is not None:
        fixed[:, : derivatives.shape[1]] = derivatives
    for j in (0, n_knots - 1):
        rest = fixed[j, :rest_order]
        rest[np.isnan(rest)] = 0.0
    return fixed


def _check_conditions(fixed: np.ndarray, degree: int, cost_order: int, continuity: int) -> list[str]:
    """Problems with the conditions at this degree (each one line)."""
    problems = []
    given = ~np.isnan(fixed)
    n_knots = fixed.shape[0]
    if degree < cost_order or degree < continuity:
        problems.append(f"degree {degree} is too low for cost order {cost_order} and continuity {continuity}")
    if given[:, degree:].any():
        problems.append(f"a fixed derivative is of order above the degree {degree}")
    if n_knots > 2 and given[1:-1, continuity:].any():
        problems.append(f"interior keyframes may fix derivatives up to order {continuity} only")
    # A polynomial of degree < r has no cost; the constraints must pin it down (Hermite count).
    pins = n_knots + given[:, : max(cost_order - 1, 0), :].sum(axis=(0, 1))  # (D,)
    for d in np.flatnonzero(pins < cost_order):
        problems.append(
            f"axis {d}: {pins[d]} conditions do not determine a unique trajectory of cost order "
            f"{cost_order} (need {cost_order}); add keyframes, derivatives or rest conditions"
        )
    return problems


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

    Raises :class:`~vrbopt.errors.SpecError` (a ``ValueError``) listing what is wrong.
    """
    breaks, values, derivatives = _arrays(breaks, values, derivatives)
    if cost_order < 1:
        raise SpecError("cost_order must be at least 1")
    rest_order = cost_order if rest_order is None else int(rest_order)
    continuity = cost_order if continuity is None else int(continuity)
    if continuity < cost_order - 1:
        raise SpecError("continuity must be at least cost_order - 1 for a unique optimum")
    n_seg, n_axes = breaks.size - 1, values.shape[1]
    fixed = _fixed_derivatives(breaks.size, n_axes, derivatives, rest_order)
    if degree is None:
        fixed_rows = int((~np.isnan(fixed)).sum(axis=(0, 1)).max())  # the axis with the most fixed derivatives
        degree = auto_degree(n_seg, cost_order, 2 * n_seg + continuity * (n_seg - 1) + fixed_rows)
    degree = int(degree)
    problems = _check_conditions(fixed, degree, cost_order, continuity)
    if problems:
        raise SpecError(problems)

    def _bound(b):
        if b is None:
            return None
        b = np.broadcast_to(np.asarray(b, dtype=float), (n_axes,)).copy()
        return b if np.any(np.isfinite(b)) else None

    return MinSnapProblem(breaks, values, fixed, cost_order, degree, continuity, _bound(lower), _bound(upper))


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


def segment_weights(problem: MinSnapProblem) -> np.ndarray:
    """(S,) cost weights h_s^(1-2r) of each segment in normalised time."""
    return np.diff(problem.breaks) ** (1 - 2 * problem.cost_order)


def trajectory(problem: MinSnapProblem, x: np.ndarray) -> PiecewisePolynomial:
    """The piecewise polynomial of coefficients ``x`` (S*(d+1), D), segment-major."""
    coeffs = x.reshape(problem.n_segments, problem.degree + 1, problem.n_axes)
    return PiecewisePolynomial(problem.breaks, coeffs)


def cost(problem: MinSnapProblem, x: np.ndarray) -> np.ndarray:
    """(D,) cost of coefficients ``x`` (S*(d+1), D)."""
    qhat = segment_cost_matrix(problem.degree, problem.cost_order)
    a = x.reshape(problem.n_segments, problem.degree + 1, -1)
    per_segment = np.sum(a * np.matmul(qhat, a), axis=1)  # (S, D)
    return segment_weights(problem) @ per_segment
