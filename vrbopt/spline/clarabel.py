"""The cvxpy + Clarabel back-end of the min-snap QP (the only module that imports cvxpy, lazily).

It solves the same problem as the banded back-end (same variables, cost and equality rows) and
also takes bounds ``lower <= c(t) <= upper`` on an axis over the whole trajectory. A bound is
enforced on the Bernstein coefficients of every segment split into equal sub-intervals: a
polynomial lies in the convex hull of its Bernstein coefficients, so the bound holds at every
time, not only at samples (to Clarabel's feasibility tolerance, ~1e-8).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from ..polynomial import subdivided_bernstein
from .constraints import equality_system
from .problem import MinSnapProblem, segment_cost_matrix, segment_weights

#: Sub-intervals per segment on which bounds are imposed through Bernstein coefficients.
BOUND_SUBDIVISIONS = 4


def _cost_factor(problem: MinSnapProblem) -> sp.csr_matrix:
    """Sparse G with ``||G x||^2`` equal to the cost of one axis (scaled by 1 / max weight)."""
    r, d = problem.cost_order, problem.degree
    qhat = segment_cost_matrix(d, r)[r:, r:]
    chol = np.linalg.cholesky(qhat).T  # qhat = chol^T chol
    w = segment_weights(problem)
    w = w / np.max(w)
    blocks = [np.sqrt(ws) * np.hstack([np.zeros((d + 1 - r, r)), chol]) for ws in w]
    return sp.block_diag(blocks, format="csr")


def solve_clarabel(problem: MinSnapProblem) -> tuple[np.ndarray, str]:
    """Solve every axis with cvxpy + Clarabel; returns x ``(S*(d+1), D)`` and the status."""
    import cvxpy as cp

    n_seg, d = problem.n_segments, problem.degree
    n_vars = n_seg * (d + 1)
    g = _cost_factor(problem)
    hull = subdivided_bernstein(d, BOUND_SUBDIVISIONS).reshape(-1, d + 1)
    hull_all = sp.block_diag([hull] * n_seg, format="csr")
    x_out = np.zeros((n_vars, problem.n_axes))
    statuses = []
    for a in range(problem.n_axes):
        eq = equality_system(problem, np.array([a]))
        a_eq = sp.csr_matrix((eq.vals, (eq.rows, eq.cols)), shape=(eq.rhs.shape[0], n_vars))
        x = cp.Variable(n_vars)
        constraints = [a_eq @ x == eq.rhs[:, 0]]
        if problem.lower is not None and np.isfinite(problem.lower[a]):
            constraints.append(hull_all @ x >= problem.lower[a])
        if problem.upper is not None and np.isfinite(problem.upper[a]):
            constraints.append(hull_all @ x <= problem.upper[a])
        qp = cp.Problem(cp.Minimize(cp.sum_squares(g @ x)), constraints)
        try:
            with warnings.catch_warnings():  # the status is read below; cvxpy's own warning adds nothing
                warnings.simplefilter("ignore", UserWarning)
                qp.solve(solver=cp.CLARABEL)
        except cp.error.SolverError as exc:
            raise SolverError(f"min-snap (clarabel), axis {a}: {exc}") from None
        if qp.status not in (cp.OPTIMAL,):
            raise SolverError(f"min-snap (clarabel), axis {a}: solver status {qp.status}")
        statuses.append(qp.status)
        x_out[:, a] = x.value
    return x_out, ",".join(sorted(set(statuses)))
