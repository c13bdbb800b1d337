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
conditions above, a backward error. It cannot see what pieces of very different lengths do: the
Hessian at a keyframe sums its two pieces' blocks, and a long piece's share keeps only a fraction
of its digits in a short one's rounding (smooth data with pieces of 1 s beside 100 s: residual
1e-14, trajectory off by 1e-7). :func:`forward_error` estimates that from the lengths alone, and
``auto`` takes the banded KKT form where it is too large.
"""

from __future__ import annotations

from fractions import Fraction
from functools import lru_cache
from math import factorial
from typing import NamedTuple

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


class _Tables(NamedTuple):
    """Constants of degree 2r-1 on tau in [0, 1] (m = r-1 unknowns per keyframe); see :func:`_tables`."""

    inv: np.ndarray  # (2r, 2r): [tau-derivatives 0..r-1 at tau = 0, then at 1] -> ascending coefficients
    hess_uk: np.ndarray  # (2m, 2r): the cost's Hessian in those data, rows at the unknowns
    exponents: np.ndarray  # (3r-1,): the powers 1-2r .. r-1 of a piece's length that scale it
    f_index: np.ndarray  # (2r,): in ``exponents``, the order of each datum
    hess_index: np.ndarray  # (2m, 2r): in ``exponents``, an unknown's order plus a datum's (h^(1-2r+i+j))
    band_left: np.ndarray  # (m, 2m): the entry of a piece's flat ``hess_uk`` in its right keyframe's band
    band_right: np.ndarray  # (m, 2m): ... in its left keyframe's band (index 2m*2r: no term, a zero)
    band_first: np.ndarray  # (m, 2m): 1 where the band of a system's first keyframe stays inside it
    ends: np.ndarray  # (2m+2r, 2r): coefficients -> tau-derivatives 0..r-1 at 0, at 1, then over k! r..2r-2 at 0, at 1
    end_end: np.ndarray  # (2m+2r,): the end (False: 0, True: 1) of a row of ``ends``
    end_power: np.ndarray  # (2m+2r,): its order k
    end_scale: np.ndarray  # (2m+2r,): its factor to keyframe units beside the ratio's power (1/k!, 1 beyond r)
    factorial_scale: np.ndarray  # (r,): 1/k! for k = 0..r-1
    high_orders: np.ndarray  # (m,): r .. 2r-2


def forward_error(problem: MinSnapProblem) -> float:
    """The relative error the reduced form's rounding can leave in the trajectory, estimated from
    the piece lengths: ``eps * rho^(2r-3)``, rho the largest length ratio of two neighbouring
    pieces. (At a keyframe the velocity entries of the pieces' Hessian blocks scale as h^(3-2r) in
    the keyframe's units, so the long piece's share is rho^(3-2r) of the short one's.) Against the
    exact optimum in rational arithmetic, rho = 3..100, the error has stayed within twice this
    plus 1e-11 (``tests/test_spline_reduced.py``)."""
    h = np.diff(problem.breaks)
    if h.size < 2:
        return 0.0
    rho = float(np.max(np.maximum(h[1:], h[:-1]) / np.minimum(h[1:], h[:-1])))
    return float(np.finfo(float).eps) * rho ** (2 * problem.cost_order - 3)


@lru_cache(maxsize=8)
def _tables(r: int) -> _Tables:
    """The constants of degree 2r-1, computed exactly in rational arithmetic (the unit segment's
    Hessian, ``inv^T Qhat inv`` for the cost ``integral (d^r p / dtau^r)^2``, is singular, so its
    rounding would show in the solution)."""
    n, m = 2 * r, r - 1
    e = [[Fraction(factorial(k)) if i == k else Fraction(0) for i in range(n)] for k in range(r)]
    e += [[Fraction(factorial(i), factorial(i - k)) if i >= k else Fraction(0) for i in range(n)] for k in range(r)]
    inv = _inverse(e)
    falling = [Fraction(factorial(i), factorial(i - r)) if i >= r else Fraction(0) for i in range(n)]
    qhat = [[falling[i] * falling[j] / (i + j - 2 * r + 1) if i >= r and j >= r else Fraction(0)
             for j in range(n)] for i in range(n)]
    q_inv = [[sum(qhat[i][k] * inv[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
    hess = np.array([[float(sum(inv[k][i] * q_inv[k][j] for k in range(n))) for j in range(n)] for i in range(n)])
    unknown = np.r_[1:r, r + 1 : n]  # the slots of derivatives 1..r-1 at either end

    # LAPACK's upper band of the reduced Hessian, per keyframe J and its unknown b: rows m-1-b ..
    # 2m-1 hold the coupling to keyframe J-1's unknowns 0..m-1 (piece J-1, its left rows), then
    # keyframe J's own unknowns 0..b (piece J-1's right rows plus piece J's left rows).
    none = 2 * m * n
    band_left = np.full((m, 2 * m), none)
    band_right = np.full((m, 2 * m), none)
    for b in range(m):
        for i in range(m + b + 1):  # piece J-1's row i (its unknown i), column: its right unknown b
            band_left[b, m - 1 - b + i] = i * n + unknown[m + b]
            if i >= m:
                band_right[b, m - 1 - b + i] = (i - m) * n + unknown[b]
    band_first = (np.arange(2 * m)[None, :] >= 2 * m - 1 - np.arange(m)[:, None]).astype(float)

    def at0(k):  # tau-derivative k at 0 over k!
        return [1 if i == k else 0 for i in range(n)]

    def at1(k):  # ... at 1: binomial(i, k)
        return [factorial(i) // (factorial(i - k) * factorial(k)) if i >= k else 0 for i in range(n)]

    rows = [(end, k) for end in (0, 1) for k in range(r)] + [(end, k) for end in (0, 1) for k in range(r, n - 1)]
    powers = np.tile(np.arange(r), 2)
    out = _Tables(
        inv=np.array(inv, dtype=float), hess_uk=hess[unknown],
        exponents=np.arange(1 - 2 * r, r, dtype=float), f_index=powers + 2 * r - 1,
        hess_index=powers[unknown][:, None] + powers[None, :],
        band_left=band_left, band_right=band_right, band_first=band_first,
        ends=np.array([[factorial(k) * v if k < r else v for v in (at1(k) if end else at0(k))] for end, k in rows],
                      dtype=float),
        end_end=np.array([end for end, _ in rows], dtype=bool),
        end_power=np.array([k for _, k in rows], dtype=float),
        end_scale=np.array([1.0 / factorial(k) if k < r else 1.0 for _, k in rows]),
        factorial_scale=1.0 / np.array([factorial(k) for k in range(r)], dtype=float),
        high_orders=np.arange(r, n - 1),
    )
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
    tb = _tables(r)
    t = problem.breaks
    h = t[1:] - t[:-1]
    # The unknowns are the physical derivatives; a piece's tau-derivative k is h^k times them.
    # (Cholesky is insensitive to the diagonal scaling this leaves, van der Sluis.)
    # The cost of piece s is h^(1-2r) times that of [0, 1] in tau-derivatives, so its Hessian entry
    # between data of orders i and j is scaled by h^(1-2r+i+j): one power per exponent, gathered.
    h_power = h[:, None] ** tb.exponents  # (S, 3r-1): h^(1-2r) .. h^(r-1)
    f = h_power[:, tb.f_index]  # (S, 2r): h^order of each datum
    # the cost's gradient rows h_uk (S, 2m, 2r), piece s's flat in row s+1 of ``pieces`` for the
    # band's gather: zero rows before the first piece and after the last, a zero column last (where
    # a band entry has no term)
    pieces = np.zeros((n_seg + 2, 2 * m * 2 * r + 1))
    h_uk = pieces[1:-1, :-1].reshape(n_seg, 2 * m, 2 * r)  # a view
    np.multiply(tb.hess_uk, h_power[:, tb.hess_index], out=h_uk)
    kf = min(m, problem.fixed.shape[1])
    # units of the check: keyframe j's derivative k times hmin_j^k / k!, hmin_j its shorter piece
    hmin = np.empty(n_knots)
    hmin[:-1] = h
    hmin[-1] = h[-1]
    np.minimum(hmin[1:-1], h[:-1], out=hmin[1:-1])
    knot_scale = hmin[:, None] ** tb.exponents[2 * r - 1 :] * tb.factorial_scale  # (M+1, r)
    # a row of ``ends`` at piece s -> keyframe units: (hmin of that end / h_s)^k, times ``end_scale``
    to_knot = np.where(tb.end_end, (hmin[1:] / h)[:, None], (hmin[:-1] / h)[:, None]) ** tb.end_power
    # orders r..2r-2 that continuity does not require inside (m,): their jump is checked only
    # where it is optimality's (the matching derivative free)
    unrequired = tb.high_orders > c
    worst = scale = 0.0
    groups = axis_groups(problem)
    x = np.empty((n_seg, 2 * r, problem.n_axes))
    for axes in groups:
        g = axes.size
        if len(groups) == 1:
            axes = slice(None)  # type: ignore[assignment]  # every axis: views below, not copies
        # data per keyframe (M+1, r, G): the values, the fixed derivatives, zero at the unknowns
        data = np.zeros((n_knots, r, g))
        data[:, 0] = problem.values[:, axes]
        fixed = problem.fixed[:, :kf][:, :, axes]
        known = np.zeros((n_knots, m), dtype=bool)
        known[:, :kf] = fixed[:, :, 0] == fixed[:, :, 0]  # not NaN; one pattern in the group
        np.copyto(data[:, 1 : 1 + kf], fixed, where=known[:, :kf, None])
        scale = max(scale, np.abs(data * knot_scale[:, :, None]).max())
        # piece s's Hermite data (S, 2r, G): keyframes s and s+1, adjacent in memory (a view)
        local = np.ndarray((n_seg, 2 * r, g), float, data, 0, data.strides)
        grad = np.matmul(h_uk, local)  # (S, 2m, G)
        rhs = np.zeros((n_knots, m, g))
        rhs[:-1] = grad[:, :m]
        rhs[1:] += grad[:, m:]
        # Keyframes whose unknowns are all fixed (the rest conditions at the ends) stay out of
        # the system: their data is already in the gradient. The system is keyframes lo..hi-1.
        lo = 1 if known[0].all() else 0
        hi = n_knots - 1 if known[-1].all() else n_knots
        n_sys = hi - lo
        if n_sys:  # else every unknown is fixed (two keyframes, rest at both)
            rhs = -rhs[lo:hi].reshape(n_sys * m, g)  # type: ignore[assignment]  # numpy stubs: the shape changes
            sys_known = known[lo:hi]
            # LAPACK's upper band (2m rows), column J*m + b in band[J, b] (C order, so ``ab`` is
            # Fortran-ordered): keyframe J's from pieces J-1 and J (see :class:`_Tables`)
            band = pieces[lo:hi, tb.band_left] + pieces[lo + 1 : hi + 1, tb.band_right]  # (n_sys, m, 2m)
            band[0] *= tb.band_first  # nothing above the first keyframe of the system
            ab = band.reshape(n_sys * m, 2 * m)
            if sys_known.any():  # a fixed unknown leaves the system: its row and column out, u = value
                free = (~sys_known).reshape(-1).astype(float)
                above = np.zeros(2 * m - 1 + free.size)  # band entry (j, k) is row j + k - (2m-1)
                above[2 * m - 1 :] = free
                ab *= np.ndarray(ab.shape, float, above, 0, (above.itemsize, above.itemsize))
                ab *= free[:, None]
                flat = sys_known.reshape(-1)
                ab[flat, -1] = 1.0
                rhs[flat] = data[lo:hi, 1:].reshape(n_sys * m, g)[flat]
            ab = ab.T
            _, u, info = _pbsv(ab, rhs, lower=0, overwrite_ab=1, overwrite_b=1)
            if info != 0:
                raise SolverError(
                    "min-snap: the keyframe conditions do not determine the trajectory (reduced "
                    f"Hessian not positive definite, LAPACK pbsv info={info})"
                )
            data[lo:hi, 1:] = u.reshape(n_sys, m, g)
        local = local * f[:, :, None]  # the Hermite data, now solved, as tau-derivatives
        a = np.matmul(tb.inv, local)
        x[:, :, axes] = a
        # The certificate, in keyframe units: rows 0..2r-1 the Hermite data recovered (values, pins,
        # continuity below r); orders r..2r-2 (m rows at either end) where derivative 2r-1-order is
        # free at a keyframe: the jump there (at an end, the order itself), unless continuity requires it anyway.
        skip = known[:, ::-1].copy()  # (M+1, m): column i <-> order r+i <-> derivative r-1-i
        skip[1:-1] &= unrequired  # (at the ends no continuity)
        weight = to_knot * tb.end_scale  # ... and a jump not checked weighs 0 on both sides
        weight[:, 2 * r : 2 * r + m][skip[:-1]] = 0.0
        weight[:, 2 * r + m :][skip[1:]] = 0.0
        at = np.matmul(tb.ends, a)  # (S, 2r + 2m, G)
        at[:, : 2 * r] -= local
        at *= weight[:, :, None]
        left, right = at[:, 2 * r : 2 * r + m], at[:, 2 * r + m :]
        left[1:] -= right[:-1]  # minus the jump at keyframes 1..M-1 (at keyframe 0 the order itself)
        right[:-1] = 0.0  # (at the last keyframe the order itself)
        worst = max(worst, np.abs(at, out=at).max())
    return x.reshape(n_seg * 2 * r, problem.n_axes), float(worst) / (1.0 + float(scale))
