"""Two baselines for the min-snap back-ends, written from the problem statement alone (no vrbopt code).

Both solve: degree-7 pieces through values y_j at times t_j, the first three derivatives zero at
both ends, continuous through snap at interior keyframes, minimising the integrated squared snap.

- :func:`floor`: the reduced formulation: the unknowns are velocity, acceleration and jerk at the
  interior keyframes (each piece is the Hermite interpolant of its end data; the optimum is C^6 by
  optimality), whose Hessian is block tridiagonal: one banded Cholesky, nothing cached between
  calls (the unit segment's 8 x 8 tables are module constants).
- :func:`cvxpy_clarabel`: the plain QP over the monomial coefficients in cvxpy, solved by Clarabel,
  built from scratch on every call.

Both return coefficients (S, 8, D) in ascending powers of tau = (t - t_s) / h_s.
"""

from __future__ import annotations

from math import factorial

import numpy as np
from scipy.linalg.lapack import dpbsv


def _unit_tables() -> tuple[np.ndarray, np.ndarray]:
    n = 8
    e = np.zeros((n, n))
    for k in range(4):
        e[k, k] = factorial(k)
        e[4 + k, k:] = [factorial(i) / factorial(i - k) for i in range(k, n)]
    inv = np.linalg.inv(e)
    i = np.arange(n)
    f = np.where(i >= 4, i * (i - 1) * (i - 2) * (i - 3), 0).astype(float)
    with np.errstate(divide="ignore"):
        qhat = np.where((i[:, None] >= 4) & (i[None, :] >= 4), np.outer(f, f) / np.maximum(i[:, None] + i[None, :] - 7, 1), 0.0)
    return inv, inv.T @ qhat @ inv


_INV, _HESS = _unit_tables()
_D = np.r_[1:4, 5:8]  # derivative slots: left end, right end


def floor(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Reduced min-snap, t (M+1,) s, y (M+1, D): coefficients (S, 8, D)."""
    h = np.diff(t)
    s, n_in = h.size, h.size - 1
    p = np.arange(4)
    f = np.hstack([h[:, None] ** p, h[:, None] ** p])  # data -> tau-derivatives: h^k
    hs = (h ** -7)[:, None, None] * _HESS * (f[:, :, None] * f[:, None, :])
    # unknowns: (v, a, j) at interior knots 1..M-1, 3 each; band: upper, u = 5
    ab = np.zeros((6, 3 * n_in))
    diag = hs[:-1, 5:, 5:] + hs[1:, 1:4, 1:4]  # (M-1, 3, 3)
    off = hs[1:-1, 1:4, 5:]  # couples knot j (left of piece j) with j+1
    for a in range(3):
        for b in range(a, 3):
            ab[5 + a - b, b::3] = diag[:, a, b]
        for b in range(3):
            ab[5 + a - (b + 3), 3 + b::3] = off[:, a, b]
    # right-hand side: minus the gradient at the values (derivatives zero)
    g_left = hs[:, 1:4, 0][:, :, None] * y[:-1, None] + hs[:, 1:4, 4][:, :, None] * y[1:, None]
    g_right = hs[:, 5:, 0][:, :, None] * y[:-1, None] + hs[:, 5:, 4][:, :, None] * y[1:, None]
    rhs = -(g_right[:-1] + g_left[1:]).reshape(3 * n_in, -1)
    _, x, info = dpbsv(ab, rhs, lower=0)
    assert info == 0
    data = np.zeros((s + 1, 4, y.shape[1]))
    data[:, 0] = y
    data[1:-1, 1:] = x.reshape(n_in, 3, -1)
    local = np.concatenate([data[:-1], data[1:]], axis=1) * f[:, :, None]
    return np.matmul(_INV, local)


def cvxpy_clarabel(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The same QP in cvxpy over the monomial coefficients, solved by Clarabel (built fresh)."""
    import cvxpy as cp
    import scipy.sparse as sp

    h = np.diff(t)
    s, dim = h.size, y.shape[1]
    n = 8
    i = np.arange(n)
    f = np.where(i >= 4, i * (i - 1) * (i - 2) * (i - 3), 0).astype(float)
    qhat = np.where((i[:, None] >= 4) & (i[None, :] >= 4), np.outer(f, f) / np.maximum(i[:, None] + i[None, :] - 7, 1), 0.0)
    chol = np.linalg.cholesky(qhat[4:, 4:]).T
    g = sp.block_diag([h[k] ** -3.5 * np.hstack([np.zeros((4, 4)), chol]) for k in range(s)], format="csr")

    def deriv(seg, k, at_end):  # row of the k-th physical derivative at an end of a piece
        row = np.zeros(s * n)
        if at_end:
            row[seg * n + k: (seg + 1) * n] = [factorial(j) / factorial(j - k) for j in range(k, n)]
        else:
            row[seg * n + k] = factorial(k)
        return row / h[seg] ** k

    rows, rhs = [], []
    for seg in range(s):
        rows += [deriv(seg, 0, False), deriv(seg, 0, True)]
        rhs += [y[seg], y[seg + 1]]
    for j in range(1, s):
        for k in range(1, 5):
            rows.append(deriv(j - 1, k, True) - deriv(j, k, False))
            rhs.append(np.zeros(dim))
    for k in range(1, 4):
        rows += [deriv(0, k, False), deriv(s - 1, k, True)]
        rhs += [np.zeros(dim), np.zeros(dim)]
    a = sp.csr_matrix(np.array(rows))
    x = cp.Variable((s * n, dim))
    problem = cp.Problem(cp.Minimize(cp.sum_squares(g @ x)), [a @ x == np.array(rhs)])
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == cp.OPTIMAL, problem.status
    return x.value.reshape(s, n, dim)

