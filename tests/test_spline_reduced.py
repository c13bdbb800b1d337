"""The reduced min-snap back-end against the banded one and an exact rational-arithmetic oracle."""

from fractions import Fraction
from math import factorial

import numpy as np
import pytest

from vrbopt import SolverError, SpecError, make_problem, solve
from vrbopt.spline.constraints import constraint_residual
from vrbopt.spline.problem import MinSnapProblem, trajectory
from vrbopt.spline.reduced import applies, forward_error, solve_reduced
from vrbopt.spline.solve import REDUCED_ACCEPT


def falling(i, k):
    return Fraction(factorial(i), factorial(i - k)) if i >= k else Fraction(0)


def exact_min_snap(t, v, degree, r, c, rest_order, fixed=()):
    """The min-snap QP written from its definition (physical-time monomials per piece, values,
    continuity 1..c, rest derivatives 1..rest_order at both ends, ``fixed`` (knot, order, value)),
    its KKT system solved exactly in rationals from the float inputs. Returns per-piece
    coefficients of (t - t_s)^i."""
    t = [Fraction(x) for x in t]
    v = [Fraction(x) for x in v]
    s_n, n = len(t) - 1, degree + 1
    size = s_n * n
    rows, rhs = [], []

    def deriv(s, k, at_end):
        row = [Fraction(0)] * size
        h = t[s + 1] - t[s]
        for i in range(k, n):
            row[s * n + i] = falling(i, k) * (h ** (i - k) if at_end else int(i == k))
        return row

    for s in range(s_n):
        rows += [deriv(s, 0, False), deriv(s, 0, True)]
        rhs += [v[s], v[s + 1]]
    for j in range(1, s_n):
        for k in range(1, c + 1):
            rows.append([a - b for a, b in zip(deriv(j - 1, k, True), deriv(j, k, False))])
            rhs.append(Fraction(0))
    for k in range(1, rest_order + 1):
        rows += [deriv(0, k, False), deriv(s_n - 1, k, True)]
        rhs += [Fraction(0), Fraction(0)]
    for j, k, value in fixed:
        rows.append(deriv(j, k, False) if j < s_n else deriv(s_n - 1, k, True))
        rhs.append(Fraction(value))
    hess = [[Fraction(0)] * size for _ in range(size)]
    for s in range(s_n):
        h = t[s + 1] - t[s]
        for i in range(r, n):
            for j in range(r, n):
                e = i + j - 2 * r + 1
                hess[s * n + i][s * n + j] = falling(i, r) * falling(j, r) * h**e / e
    m = len(rows)
    kkt = [hess[i] + [rows[q][i] for q in range(m)] for i in range(size)] + [row + [Fraction(0)] * m for row in rows]
    z = _solve_exact(kkt, [Fraction(0)] * size + rhs)
    return [z[s * n : (s + 1) * n] for s in range(s_n)]


def _solve_exact(a, b):
    n = len(a)
    aug = [row[:] + [b[i]] for i, row in enumerate(a)]
    for col in range(n):
        piv = next(i for i in range(col, n) if aug[i][col] != 0)
        aug[col], aug[piv] = aug[piv], aug[col]
        pivot_row = aug[col]
        for i in range(n):
            if i != col and aug[i][col] != 0:
                f = aug[i][col] / pivot_row[col]
                aug[i] = [x - f * y if y else x for x, y in zip(aug[i], pivot_row)]
    return [aug[i][n] / aug[i][i] for i in range(n)]


def exact_eval(coeffs, t, tt, k):
    s = np.clip(np.searchsorted(t, tt, side="right") - 1, 0, len(coeffs) - 1)
    return np.array([float(sum(falling(i, k) * c * (Fraction(x) - Fraction(t[si])) ** (i - k)
                               for i, c in enumerate(coeffs[si]) if i >= k)) for x, si in zip(tt, s)])


def keyframes(m, d, seed):
    rng = np.random.default_rng(seed)
    return np.cumsum(np.r_[0.0, rng.uniform(0.5, 3.0, m - 1)]), rng.normal(size=(m, d))


@pytest.mark.parametrize("rest_order,continuity,seed", [(3, 4, 0), (0, 4, 1), (2, 5, 2), (3, 6, 3)])
def test_reduced_matches_the_exact_optimum(rest_order, continuity, seed):
    t, v = keyframes(6, 1, seed)
    problem = make_problem(t, v, rest_order=rest_order, degree=7, continuity=continuity)
    assert applies(problem) and solve(problem).backend == "reduced"
    pp = solve(problem, "reduced").trajectory
    exact = exact_min_snap(t, v[:, 0], 7, 4, continuity, rest_order)
    tt = np.linspace(t[0], t[-1], 61)
    for k in range(5):
        ref = exact_eval(exact, t, tt, k)
        assert np.max(np.abs(pp(tt, k)[:, 0] - ref)) <= 1e-11 * np.max(np.abs(ref)), k


def test_reduced_matches_the_exact_optimum_with_interior_pins():
    """Velocity and acceleration pinned at interior keyframes (the jerk stays free: snap is
    continuous there by optimality), and an end velocity that overrides the rest condition."""
    t, v = keyframes(6, 1, 7)
    der = np.full((6, 3, 1), np.nan)
    der[2, 0, 0], der[3, 1, 0], der[5, 0, 0] = 0.7, -2.0, 0.3
    problem = make_problem(t, v, der, rest_order=3, degree=7, continuity=4)
    assert applies(problem)
    pp = solve(problem, "reduced").trajectory
    exact = exact_min_snap(t, v[:, 0], 7, 4, 4, 0, fixed=[(0, 1, 0), (0, 2, 0), (0, 3, 0), (5, 1, 0.3), (5, 2, 0), (5, 3, 0),
                                                         (2, 1, 0.7), (3, 2, -2.0)])
    tt = np.linspace(t[0], t[-1], 61)
    for k in range(5):
        ref = exact_eval(exact, t, tt, k)
        assert np.max(np.abs(pp(tt, k)[:, 0] - ref)) <= 1e-11 * np.max(np.abs(ref)), k


@pytest.mark.parametrize("kwargs", [
    {"rest_order": 3, "degree": 7, "continuity": 4},
    {"rest_order": 0, "degree": 7},
    {"cost_order": 3, "degree": 5, "rest_order": 2},
    {"rest_order": 3, "degree": 7, "continuity": 3},
])
def test_reduced_and_banded_agree(kwargs):
    """30 keyframes x 4 axes, one axis with its own pattern of pinned derivatives."""
    t, v = keyframes(30, 4, 11)
    der = np.full((30, 2, 4), np.nan)
    der[7, 0, 2] = 1.5
    if kwargs.get("cost_order", 4) == 4:  # with snap, the acceleration may be pinned inside too
        der[20, 1, 2] = -0.4
    problem = make_problem(t, v, der, **kwargs)
    assert applies(problem)
    a, b = solve(problem, "reduced"), solve(problem, "banded")
    tt = np.linspace(t[0], t[-1], 3001)
    for k in range(problem.cost_order + 1):
        ya, yb = a.trajectory(tt, k), b.trajectory(tt, k)
        tol = 1e-12 if k == 0 else 1e-10
        assert np.max(np.abs(ya - yb)) <= tol * np.max(np.abs(yb)), k
    assert np.allclose(a.cost, b.cost, rtol=1e-11)
    # its own residual and the general constraint rows, computed independently of it
    assert a.max_constraint_residual < 1e-12
    assert constraint_residual(problem, a.trajectory.coefficients.reshape(-1, 4)) < 1e-11


def test_pieces_of_very_different_lengths_fall_back_to_banded():
    """50 ms beside 1000 s pieces: the reduced Hessian loses the long pieces' share in the short
    ones' rounding, and with data this smooth its residual (a backward error) stays small. The
    bound from the lengths sends auto to the banded back-end, which meets the exact optimum, and
    the reduced back-end asked for by name is refused."""
    t = np.array([0.0, 0.05, 0.1, 1000.1, 1000.15, 2000.15, 3000.15])
    v = np.sin(2 * np.pi * t / 4000.0)
    problem = make_problem(t, v[:, None], rest_order=0)
    assert applies(problem)
    assert forward_error(problem) > 1.0  # rho = 2e4: eps * rho^5 ~ 7e5
    sol = solve(problem)
    assert sol.backend == "banded" and "rounding could reach" in sol.status
    exact = exact_min_snap(t, v, 7, 4, 4, 0)
    ref = exact_eval(exact, t, t, 1)
    assert np.max(np.abs(sol.trajectory(t, 1)[:, 0] - ref)) < 1e-4 * np.max(np.abs(ref))
    with pytest.raises(SolverError, match="lengths"):  # asked for by name, the reduced back-end is refused
        solve(problem, "reduced")


@pytest.mark.parametrize("rho", [3.0, 10.0, 13.0, 30.0, 100.0])
def test_the_length_bound_bounds_the_reduced_error(rho):
    """Smooth data on pieces 1 s and rho s long in turn, where the residual cannot see the
    rounding: against the exact optimum, the reduced solve's error stays within twice its
    estimate eps * rho^5 plus 1e-11, and auto takes it only where the estimate is below REDUCED_ACCEPT."""
    h = np.where(np.arange(6) % 2 == 0, 1.0, rho)
    t = np.r_[0.0, np.cumsum(h)]
    v = np.sin(np.pi * t / t[-1])
    problem = make_problem(t, v[:, None], rest_order=0)
    bound = forward_error(problem)
    assert bound == pytest.approx(np.finfo(float).eps * rho**5)
    x, residual = solve_reduced(problem)
    assert residual < 1e-12  # blind to it
    tt = np.linspace(t[0], t[-1], 121)
    ref = exact_eval(exact_min_snap(t, v, 7, 4, 4, 0), t, tt, 0)
    got = trajectory(problem, x)(tt)[:, 0]
    assert np.max(np.abs(got - ref)) <= 2 * bound + 1e-11
    assert (solve(problem).backend == "reduced") == (bound <= REDUCED_ACCEPT)


def test_residual_certifies_optimality_not_only_the_constraints(monkeypatch):
    """A wrong solve of the reduced system still meets every constraint (the Hermite data are
    shared by construction), so only the optimality rows of the residual can catch it: perturb
    the Cholesky solve's result by 1e-6 and the residual must say so."""
    import vrbopt.spline.reduced as reduced

    t, v = keyframes(10, 2, 9)
    problem = make_problem(t, v, rest_order=3, degree=7, continuity=3)  # continuity from the form alone
    x, residual = solve_reduced(problem)
    assert residual < 1e-12
    exact_pbsv = reduced._pbsv

    def perturbed(*args, **kwargs):
        c, u, info = exact_pbsv(*args, **kwargs)
        return c, u + 1e-6, info

    monkeypatch.setattr(reduced, "_pbsv", perturbed)
    x_bad, residual_bad = solve_reduced(problem)
    assert np.max(np.abs(x_bad - x)) > 1e-7
    assert constraint_residual(problem, x_bad) < 1e-12  # every constraint row still met
    assert residual_bad > 1e-8


@pytest.mark.parametrize("why,kwargs,der", [
    ("degree 9", {"degree": 9, "rest_order": 3}, None),
    ("snap fixed at the ends (not a Hermite datum of degree 7)", {"degree": 7, "rest_order": 4}, None),
    ("jerk pinned at an interior keyframe with snap continuous", {"degree": 7, "rest_order": 3}, (3, 2, 0.5)),
])
def test_auto_uses_banded_where_the_reduced_form_is_not_the_problem(why, kwargs, der):
    t, v = keyframes(8, 2, 5)
    d = None
    if der is not None:
        d = np.full((8, 3, 2), np.nan)
        d[der[0], der[1], :] = der[2]
    problem = make_problem(t, v, d, **kwargs)
    assert not applies(problem), why
    assert not applies(make_problem(t, v, degree=7, rest_order=3, continuity=7))  # beyond optimality's C^6
    assert solve(problem).backend == "banded"
    with pytest.raises(SpecError):
        solve(problem, "reduced")


def test_the_rule_matters_interior_jerk():
    """Where the rule says no (jerk pinned inside, snap to be continuous), the Hermite form is a
    different problem: forced, its optimum breaks snap continuity and the residual says so."""
    t, v = keyframes(8, 1, 6)
    d = np.full((8, 3, 1), np.nan)
    d[3, 2, 0] = 0.5
    problem = make_problem(t, v, d, degree=7, rest_order=3)
    _, residual = solve_reduced(problem)
    assert residual > 1e-4
    assert solve(problem).max_constraint_residual < 1e-10


def test_undetermined_problem_is_refused():
    """Two keyframes and free ends leave a cubic family of zero cost: pbsv refuses it (make_problem
    would already; the back-end is asked directly)."""
    problem = MinSnapProblem(np.array([0.0, 1.0]), np.array([[0.0], [1.0]]), np.full((2, 0, 1), np.nan), 4, 7, 4)
    with pytest.raises(SolverError, match="positive definite"):
        solve_reduced(problem)


def test_auto_falls_back_when_the_cholesky_fails(monkeypatch):
    """A reduced Hessian that is not positive definite in floating point: auto says so and
    solves the KKT form instead."""
    import vrbopt.spline.reduced as reduced

    t, v = keyframes(10, 2, 4)
    problem = make_problem(t, v, rest_order=3, degree=7, continuity=4)
    expected = solve(problem, "banded").trajectory.coefficients
    monkeypatch.setattr(reduced, "_pbsv", lambda ab, b, **kw: (ab, b, 3))
    sol = solve(problem)
    assert sol.backend == "banded" and "reduced solve failed" in sol.status and "info=3" in sol.status
    assert np.array_equal(sol.trajectory.coefficients, expected)
