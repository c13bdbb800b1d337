"""The cvxpy + Clarabel back-end of the min-snap QP (the only module that imports cvxpy, lazily).

It solves the same problem as the banded back-end (same variables, cost and equality rows) and
also takes bounds ``lower <= c(t) <= upper`` on an axis over the whole trajectory. A bound is
enforced on the Bernstein coefficients of every segment split into equal sub-intervals: a
polynomial lies in the convex hull of its Bernstein coefficients, so the bound holds at every
time, not only at samples. Clarabel meets a bound to its feasibility tolerance (~1e-8), which is
above the checks' tolerance (1e-9 m: a show taking off from the floor dipped 4 nm below it), so
the solution is polished: the QP is solved again with the bound rows Clarabel left active as
equalities (exactly, in the null space of those rows), and the polished solution replaces Clarabel's when it
meets every bound and equality to 1e-11 at no higher cost (problems of at most
``POLISH_MAX_VARIABLES`` variables per axis; beyond, Clarabel's solution is kept).
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from math import comb

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError, SpecError
from ..polynomial import subdivided_bernstein
from .constraints import equality_system
from .problem import MinSnapProblem, segment_cost_matrix, segment_weights

#: Sub-intervals per segment on which bounds are imposed through Bernstein coefficients.
BOUND_SUBDIVISIONS = 4
#: Bound rows within this of their bound in Clarabel's solution are taken as active by the polish.
ACTIVE_WITHIN = 1e-6
#: What the polished solution must meet its equalities and bounds to, relative to 1 + |rhs|: a
#: hundredth of the checks' tolerance (round-off of the solve is ~1e-12).
POLISH_TOLERANCE = 1e-11
#: Largest problem (variables per axis) polished (dense linear algebra).
POLISH_MAX_VARIABLES = 3000


def _polish(g: sp.csr_matrix, a_eq: sp.csr_matrix, b_eq: np.ndarray, bounds: list, x: np.ndarray) -> np.ndarray:
    """The minimiser of ||g x||^2 subject to the equalities and, as equalities, the bound rows
    active at x (``bounds``: (rows, value, sign) with sign * (rows x - value) >= 0); x itself when
    that is not a feasible point of no higher cost (a wrong active set) or the problem is large."""
    n = x.size
    if n > POLISH_MAX_VARIABLES:
        return x
    rows, target = [a_eq.toarray()], [b_eq]
    for hull, value, sign in bounds:
        active = sign * (hull @ x - value) < ACTIVE_WITHIN
        rows.append(hull[active].toarray())
        target.append(np.full(int(active.sum()), value))
    a = np.vstack(rows)
    b = np.concatenate(target)
    # x = x_p + N z with a x_p = b and a N = 0 (SVD of a: the rows may repeat one another, e.g. a
    # keyframe and the first Bernstein coefficient), then the cost least-squares over z
    u, sv, vt = np.linalg.svd(a)
    rank = int(np.sum(sv > sv[0] * 1e-12)) if sv.size else 0
    x_p = vt[:rank].T @ ((u[:, :rank].T @ b) / sv[:rank])
    null = vt[rank:].T
    gd = g.toarray()
    sol = x_p + null @ np.linalg.lstsq(gd @ null, -(gd @ x_p), rcond=None)[0]
    scale = 1.0 + np.max(np.abs(b_eq), initial=0.0)
    feasible = np.max(np.abs(a_eq @ sol - b_eq), initial=0.0) <= POLISH_TOLERANCE * scale and all(
        np.min(sign * (hull @ sol - value), initial=0.0) >= -POLISH_TOLERANCE * scale for hull, value, sign in bounds)
    cost = lambda v: float(np.sum((g @ v) ** 2))  # noqa: E731
    return sol if feasible and cost(sol) <= cost(x) * (1.0 + 1e-6) + 1e-15 else x  # Clarabel: ~1e-8 optimal


def _cost_factor(problem: MinSnapProblem) -> sp.csr_matrix:
    """Sparse G with ``||G x||^2`` equal to the cost of one axis (scaled by 1 / max weight)."""
    r, d = problem.cost_order, problem.degree
    qhat = segment_cost_matrix(d, r)[r:, r:]
    chol = np.linalg.cholesky(qhat).T  # qhat = chol^T chol
    w = segment_weights(problem)
    w = w / np.max(w)
    blocks = [np.sqrt(ws) * np.hstack([np.zeros((d + 1 - r, r)), chol]) for ws in w]
    return sp.block_diag(blocks, format="csr")


@lru_cache(maxsize=32)
def bernstein_to_monomial(degree: int) -> np.ndarray:
    """Matrix T with ``a = T @ b``: ascending monomial coefficients on [0, 1] from Bernstein ones
    (exact integers: b_j's basis C(d, j) tau^j (1 - tau)^(d - j) has tau^i coefficient
    C(d, j) C(d - j, i - j) (-1)^(i - j))."""
    d = degree
    t = np.zeros((d + 1, d + 1))
    for j in range(d + 1):
        for i in range(j, d + 1):
            t[i, j] = comb(d, j) * comb(d - j, i - j) * (-1) ** (i - j)
    t.setflags(write=False)
    return t


def solve_clarabel(problem: MinSnapProblem, axes: list[int] | None = None) -> tuple[np.ndarray, str]:
    """Solve every axis (or those of ``axes``; the others are left zero) with cvxpy + Clarabel;
    returns x ``(S*(d+1), D)`` and the status.

    The QP's variables are each segment's Bernstein coefficients y (x = T y, T block-diagonal):
    in the monomial basis the cost's Hessian is Hilbert-like (condition ~1e20 at degree 15, where
    Clarabel failed on feasible problems), while the Bernstein basis is well conditioned and its
    sub-interval hulls are averages of y. The polish runs on y too. An infeasible bound is bad
    input (SpecError), not a solver failure."""
    import cvxpy as cp

    n_seg, d = problem.n_segments, problem.degree
    n_vars = n_seg * (d + 1)
    to_mono = sp.block_diag([bernstein_to_monomial(d)] * n_seg, format="csr")
    g = _cost_factor(problem) @ to_mono
    # hull of each sub-interval from the segment's Bernstein coefficients (de Casteljau: entries in [0, 1])
    hull = (subdivided_bernstein(d, BOUND_SUBDIVISIONS).reshape(-1, d + 1) @ bernstein_to_monomial(d))
    hull_all = sp.block_diag([hull] * n_seg, format="csr")
    x_out = np.zeros((n_vars, problem.n_axes))
    statuses = []
    for a in range(problem.n_axes) if axes is None else axes:
        eq = equality_system(problem, np.array([a]))
        a_eq = sp.csr_matrix((eq.vals, (eq.rows, eq.cols)), shape=(eq.rhs.shape[0], n_vars)) @ to_mono
        y = cp.Variable(n_vars)
        constraints = [a_eq @ y == eq.rhs[:, 0]]
        bounds = []
        if problem.lower is not None and np.isfinite(problem.lower[a]):
            constraints.append(hull_all @ y >= problem.lower[a])
            bounds.append((hull_all, float(problem.lower[a]), 1.0))
        if problem.upper is not None and np.isfinite(problem.upper[a]):
            constraints.append(hull_all @ y <= problem.upper[a])
            bounds.append((hull_all, float(problem.upper[a]), -1.0))
        qp = cp.Problem(cp.Minimize(cp.sum_squares(g @ y)), constraints)
        try:
            with warnings.catch_warnings():  # the status is read below; cvxpy's own warning adds nothing
                warnings.simplefilter("ignore", UserWarning)
                qp.solve(solver=cp.CLARABEL)
        except cp.error.SolverError as exc:
            raise SolverError(f"min-snap (clarabel), axis {a}: {exc}") from None
        if qp.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            raise SpecError(f"axis {a}: no trajectory through the keyframes stays within its bounds "
                            f"(Clarabel: {qp.status}): move the keyframes or their pinned derivatives off the bound")
        if qp.status not in (cp.OPTIMAL,):
            raise SolverError(f"min-snap (clarabel), axis {a}: solver status {qp.status}")
        statuses.append(qp.status)
        if y.value is None:
            raise SolverError(f"min-snap (clarabel), axis {a}: status {qp.status} but no solution")
        sol = _polish(g, a_eq, eq.rhs[:, 0], bounds, y.value) if bounds else y.value
        x_out[:, a] = to_mono @ sol
    return x_out, ",".join(sorted(set(statuses)))
