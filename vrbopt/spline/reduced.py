"""The reduced back-end: min-snap over the free derivatives at the keyframes (Hermite form).

A piece of degree 2r - 1 (r the cost order: 7 for snap) is fixed by its value and derivatives
1..r-1 at both ends, so a C^(r-1) spline through the keyframes is fixed by the derivatives 1..r-1
at every keyframe. The cost is a quadratic in them whose Hessian is block tridiagonal (r-1
unknowns per keyframe; piece s couples keyframes s and s+1) and positive definite when the problem
is well posed: one banded Cholesky (LAPACK ``dpbsv``) per group of axes that share a pattern of
fixed derivatives, on a third of the unknowns of the general KKT system (:mod:`.banded`).

When it is the same problem (:func:`applies`): orders up to r-1 are continuous by construction;
orders r..2r-2 by optimality (integrating the cost's variation by parts, the jump of derivative m
at a keyframe multiplies the variation of derivative 2r-1-m there, so it vanishes where that
derivative is free). So the continuity c may be r-1..2r-2 as long as those derivatives are free,
and fixed derivatives must be of order r-1 at most. Everything else goes to :mod:`.banded`.

The solve is certified afterwards from the coefficients: the constraints and the optimality
conditions above. With pieces of very different lengths the summed Hessian can lose a long
piece's share in a short one's rounding; the certificate shows it and ``auto`` falls back.
"""

from __future__ import annotations

from fractions import Fraction
from functools import lru_cache
from math import factorial

import numpy as np
from scipy.linalg.lapack import dpbsv as _pbsv

from ..errors import SolverError
from .constraints import axis_groups
from .problem import MinSnapProblem


def applies(problem: MinSnapProblem) -> bool:
    """Whether the reduced form is the problem itself (see the module's docstring)."""
    d, r, c = problem.degree, problem.cost_order, problem.continuity
    if d != 2 * r - 1 or not r - 1 <= c <= 2 * r - 2:
        return False
    given = ~np.isnan(problem.fixed)  # (M+1, K, D): K orders 1..K
    if given[:, r - 1 :].any():
        return False  # a fixed derivative of order >= r is not a Hermite datum
    # order m in r..c is continuous at an interior keyframe where derivative 2r-1-m is free:
    # derivatives r-1 down to 2r-1-c (columns 2r-2-c .. r-2; columns beyond K do not exist)
    return not given[1:-1, 2 * r - 2 - c : r - 1].any()


@lru_cache(maxsize=8)
def _tables(r: int) -> tuple[np.ndarray, ...]:
    """Constants of degree 2r-1 on tau in [0, 1], computed exactly in rational arithmetic (the
    unit segment's Hessian is singular, so its rounding would show in the solution):

    - ``inv`` (2r, 2r): [tau-derivatives 0..r-1 at tau = 0, then at 1] -> ascending coefficients;
    - ``hess_uk`` (2r-2, 2r): rows of the cost ``integral (d^r p / dtau^r)^2`` in those data
      (``inv^T Qhat inv``) at the unknowns (derivatives 1..r-1 at either end), every column;
    - ``powers`` (2r,): the order of each datum; ``unknown`` (2r-2,): the slots of the unknowns;
    - ``ends`` (2 (2r-1), 2r): from the coefficients, the tau-derivatives over k! of orders
      0..r-1 at 0, then at 1 (the Hermite data), then of orders r..2r-2 at 0, then at 1;
    - ``inv_factorial`` (2r-1,): 1 / k! for k = 0..2r-2.
    """
    n = 2 * r
    e = [[Fraction(factorial(k)) if i == k else Fraction(0) for i in range(n)] for k in range(r)]
    e += [[Fraction(factorial(i), factorial(i - k)) if i >= k else Fraction(0) for i in range(n)] for k in range(r)]
    inv = _inverse(e)
    falling = [Fraction(factorial(i), factorial(i - r)) if i >= r else Fraction(0) for i in range(n)]
    qhat = [[falling[i] * falling[j] / (i + j - 2 * r + 1) if i >= r and j >= r else Fraction(0)
             for j in range(n)] for i in range(n)]
    q_inv = [[sum(qhat[i][k] * inv[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
    hess = np.array([[float(sum(inv[k][i] * q_inv[k][j] for k in range(n))) for j in range(n)] for i in range(n)])
    unknown = np.r_[1:r, r + 1 : n]

    def at0(k):  # tau-derivative k at 0 over k!
        return [1 if i == k else 0 for i in range(n)]

    def at1(k):  # ... at 1: binomial(i, k)
        return [factorial(i) // (factorial(i - k) * factorial(k)) if i >= k else 0 for i in range(n)]

    low, high = range(r), range(r, n - 1)
    ends = np.array([at0(k) for k in low] + [at1(k) for k in low] + [at0(k) for k in high] + [at1(k) for k in high],
                    dtype=float)
    inv_factorial = 1.0 / np.array([factorial(k) for k in range(n - 1)], dtype=float)
    out = (np.array(inv, dtype=float), hess[unknown],
           np.tile(np.arange(r), 2).astype(float), unknown, ends, inv_factorial)
    for t in out:
        t.setflags(write=False)
    return out


def _inverse(a: list[list[Fraction]]) -> list[list[Fraction]]:
    """Exact inverse by Gauss-Jordan elimination (a is small and invertible)."""
    n = len(a)
    m = [row[:] + [Fraction(int(i == j)) for j in range(n)] for i, row in enumerate(a)]
    for col in range(n):
        piv = next(i for i in range(col, n) if m[i][col] != 0)
        m[col], m[piv] = m[piv], m[col]
        m[col] = [x / m[col][col] for x in m[col]]
        for i in range(n):
            if i != col and m[i][col] != 0:
                f = m[i][col]
                m[i] = [x - f * y for x, y in zip(m[i], m[col])]
    return [row[n:] for row in m]


def solve_reduced(problem: MinSnapProblem) -> tuple[np.ndarray, float]:
    """Solve a problem for which :func:`applies` holds (bounds are not looked at).

    Returns x ``(S*(d+1), D)`` and the largest relative residual, measured from the coefficients:
    of the constraints (values, fixed derivatives, continuity 1..c) and of optimality (the
    reduced problem's gradient: at a keyframe where derivative k is free, the jump of order
    2r-1-k, or at an end that order itself, vanishes). Both together certify the solve; rows are
    in the units of :mod:`.constraints` (derivative k at keyframe j times hmin_j^k / k!, hmin_j the
    shorter neighbouring piece), relative to 1 + the largest value or fixed derivative.
    Raises :class:`~vrbopt.errors.SolverError` when the Hessian is not positive definite
    (the conditions do not determine the trajectory).
    """
    n_seg, r, c = problem.n_segments, problem.cost_order, problem.continuity
    m, n_knots = r - 1, n_seg + 1  # unknowns: derivatives 1..r-1 at every keyframe
    inv, hess_uk, powers, unknown, ends, inv_factorial = _tables(r)
    t = problem.breaks
    h = t[1:] - t[:-1]
    # The unknowns are the physical derivatives; a piece's tau-derivative k is h^k times them.
    # (Cholesky is insensitive to the diagonal scaling this leaves, van der Sluis.)
    f = h[:, None] ** powers  # (S, 2r)
    wf_u = (h ** (1 - 2 * r))[:, None] * f[:, unknown]  # (S, 2m)
    h_uk = hess_uk * (wf_u[:, :, None] * f[:, None, :])  # (S, 2m, 2r): the cost's gradient rows
    h_uu = h_uk[:, :, unknown]  # (S, 2m, 2m)
    kf = min(m, problem.fixed.shape[1])
    # units of the check: keyframe j's derivative k times hmin_j^k / k!
    hmin = np.empty(n_knots)
    hmin[0], hmin[-1] = h[0], h[-1]
    np.minimum(h[:-1], h[1:], out=hmin[1:-1])
    n_o = 2 * r - 1
    ratio = np.empty((n_seg, 2, 1))  # hmin of the piece's left and right keyframe over its length
    ratio[:, 0, 0] = hmin[:-1] / h
    ratio[:, 1, 0] = hmin[1:] / h
    powered = ratio ** np.arange(n_o)  # (S, 2, n_o): tau-derivative k / k! -> keyframe units
    to_knot = np.concatenate([powered[:, :, :r].reshape(n_seg, 2 * r), powered[:, :, r:].reshape(n_seg, -1)], axis=1)
    knot_scale = hmin[:, None] ** np.arange(r) * inv_factorial[:r]  # (M+1, r)
    local_scale = np.concatenate([knot_scale[:-1], knot_scale[1:]], axis=1)[:, :, None]  # (S, 2r, 1)
    need_constraint = np.zeros((n_knots, r - 1), dtype=bool)
    need_constraint[1:-1] = np.arange(r, n_o) <= c  # orders r..2r-2 that continuity requires inside
    worst = scale = 0.0
    x = np.empty((n_seg, 2 * r, problem.n_axes))
    for axes in axis_groups(problem):
        g = axes.size
        # data per keyframe (M+1, r, G): the values, the fixed derivatives, zero at the unknowns
        data = np.zeros((n_knots, r, g))
        data[:, 0] = problem.values[:, axes]
        fixed = problem.fixed[:, :kf][:, :, axes]
        known = np.zeros((n_knots, m), dtype=bool)
        known[:, :kf] = fixed[:, :, 0] == fixed[:, :, 0]  # not NaN; one pattern in the group
        np.copyto(data[:, 1 : 1 + kf], fixed, where=known[:, :kf, None])
        scale = max(scale, np.abs(data * knot_scale[:, :, None]).max())
        grad = np.matmul(h_uk, np.concatenate([data[:-1], data[1:]], axis=1))  # (S, 2m, G)
        rhs = np.zeros((n_knots, m, g))
        rhs[:-1] = grad[:, :m]
        rhs[1:] += grad[:, m:]
        # Keyframes whose unknowns are all fixed (the rest conditions at the ends) stay out of
        # the system: their data is already in the gradient. The system is keyframes lo..hi-1.
        lo = 1 if known[0].all() else 0
        hi = n_knots - 1 if known[-1].all() else n_knots
        n_sys = hi - lo
        if n_sys:  # else every unknown is fixed (two keyframes, rest at both)
            rhs = -rhs[lo:hi].reshape(n_sys * m, g)
            sys_known = known[lo:hi]
            # Block column J of the Hessian (rows of keyframe J-1, then of J) lands skewed in
            # LAPACK's upper band storage: column J*m + b holds rows m-1-b .. 2m-1 of the band.
            col = np.zeros((n_knots, 2 * m, m))
            col[1:, :m] = h_uu[:, :m, m:]  # piece J-1 couples keyframes J-1 and J
            col[:-1, m:] = h_uu[:, :m, :m]
            col[1:, m:] += h_uu[:, m:, m:]
            col = col[lo:hi]
            col[0, :m] = 0.0  # nothing above the first keyframe of the system
            fixed_any = sys_known.any()
            if fixed_any:  # a fixed unknown leaves the system: its row and column out, u = value
                free = ~sys_known
                col *= free[:, None, :]
                col[:, m:] *= free[:, :, None]
                col[1:, :m] *= free[:-1, :, None]
            band = np.zeros((n_sys, m, 2 * m))  # C order, so ``ab`` below is Fortran-ordered
            for b in range(m):
                band[:, b, m - 1 - b :] = col[:, : m + b + 1, b]
            if fixed_any:
                band[:, :, -1][sys_known] = 1.0
                flat = sys_known.reshape(-1)
                rhs[flat] = data[lo:hi, 1:].reshape(n_sys * m, g)[flat]
            ab = band.reshape(n_sys * m, 2 * m).T
            _, u, info = _pbsv(ab, rhs, lower=0, overwrite_ab=1, overwrite_b=1)
            if info != 0:
                raise SolverError(
                    "min-snap: the keyframe conditions do not determine the trajectory (reduced "
                    f"Hessian not positive definite, LAPACK pbsv info={info})"
                )
            data[lo:hi, 1:] = u.reshape(n_sys, m, g)
        local = np.concatenate([data[:-1], data[1:]], axis=1)  # (S, 2r, G) Hermite data
        a = np.matmul(inv, local * f[:, :, None])
        x[:, :, axes] = a
        at = np.matmul(ends, a) * to_knot[:, :, None]  # (S, 2 n_o, G) in keyframe units
        worst = max(worst, np.abs(at[:, : 2 * r] - local * local_scale).max())  # values, pins, continuity < r
        # orders m = r..2r-2: at a keyframe where derivative 2r-1-m is free, the jump of order m
        # vanishes (at an end, order m itself); continuity may require it as well
        jump = np.zeros((n_knots, r - 1, g))
        jump[1:] = at[:, 2 * r + r - 1 :]
        jump[:-1] -= at[:, 2 * r : 2 * r + r - 1]
        need = ~known[:, ::-1] | need_constraint  # column m - r <-> derivative 2r-1-m
        worst = max(worst, np.abs(jump * need[:, :, None]).max())
    return x.reshape(n_seg * 2 * r, problem.n_axes), float(worst) / (1.0 + float(scale))
