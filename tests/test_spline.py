import numpy as np
import pytest

from vrbopt import SolverError, make_problem, min_snap, solve
from vrbopt.checks import TOLERANCE
from vrbopt.spline.constraints import constraint_residual


def random_keyframes(m=12, d=3, seed=0, lo=0.5, hi=3.0):
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.r_[0.0, rng.uniform(lo, hi, m - 1)])
    return t, rng.normal(size=(m, d))


def left_right(pp, t, k):
    return pp(t, k, side="left"), pp(t, k, side="right")


def test_keyframes_hit_and_rest_at_ends():
    t, v = random_keyframes()
    pp = min_snap(t, v)
    assert np.max(np.abs(pp(t) - v)) < 1e-10
    for k in range(1, 5):
        assert np.max(np.abs(pp(t[[0, -1]], k))) < 1e-8


def test_continuity_through_snap_and_natural_c6_for_degree_7():
    """With the well-posed clamped ends (rest to jerk), the degree-7 optimum is C^6 at free
    interior keyframes (Euler-Lagrange: the 8th derivative vanishes), although only C^4 is imposed."""
    t, v = random_keyframes(seed=1)
    pp = min_snap(t, v, degree=7, rest_order=3)
    inner = t[1:-1]
    for k in range(0, 7):
        left, right = left_right(pp, inner, k)
        scale = 1 + np.max(np.abs(right))
        assert np.max(np.abs(left - right)) / scale < 1e-7, k
    # the 7th derivative is not continuous in general (the optimum is only C^6)
    left, right = left_right(pp, inner, 7)
    assert np.max(np.abs(left - right)) > 1e-3
    # the default (rest to snap at the ends) is C^4 at every keyframe
    pp4 = min_snap(t, v)
    for k in range(5):
        left, right = left_right(pp4, inner, k)
        assert np.max(np.abs(left - right)) / (1 + np.max(np.abs(right))) < 1e-8


def test_analytic_cost_equals_sampled_cost():
    t, v = random_keyframes(seed=2)
    sol = solve(make_problem(t, v))
    tt = np.linspace(t[0], t[-1], 400001)
    snap = sol.trajectory(tt, 4)
    sampled = np.trapezoid(snap**2, tt, axis=0)
    assert np.allclose(sol.cost, sampled, rtol=1e-4)
    assert np.allclose(sol.cost, sol.trajectory.cost(4), rtol=1e-10)


def test_backends_agree_on_equality_problems():
    for seed, kwargs in [(3, {}), (4, {"degree": 9}), (5, {"cost_order": 3}), (6, {"rest_order": 2})]:
        t, v = random_keyframes(m=15, seed=seed)
        problem = make_problem(t, v, **kwargs)
        a = solve(problem, "banded")
        b = solve(problem, "clarabel")
        tt = np.linspace(t[0], t[-1], 2000)
        scale = np.max(np.abs(a.trajectory(tt)))
        assert np.max(np.abs(a.trajectory(tt) - b.trajectory(tt))) / scale < 1e-6
        assert np.allclose(a.cost, b.cost, rtol=1e-6)


def test_optimality_against_feasible_perturbations():
    """Independent of any solver: moving along the constraints' null space raises the cost."""
    import scipy.linalg
    import scipy.sparse as sp

    from vrbopt.spline.constraints import equality_system
    from vrbopt.spline.problem import cost as _cost

    t, v = random_keyframes(m=6, d=1, seed=7)
    problem = make_problem(t, v)
    sol = solve(problem)
    x = sol.trajectory.coefficients.reshape(-1, 1)
    eq = equality_system(problem, np.array([0]))
    a = sp.csr_matrix((eq.vals, (eq.rows, eq.cols)), shape=(eq.rhs.shape[0], eq.n_vars)).toarray()
    null = scipy.linalg.null_space(a)
    rng = np.random.default_rng(0)
    base = _cost(problem, x)[0]
    for _ in range(20):
        dx = null @ rng.normal(size=null.shape[1]) * 1e-3
        assert _cost(problem, x + dx[:, None])[0] > base


def test_time_scaling_scales_derivatives():
    t, v = random_keyframes(seed=8)
    a = 3.7
    p1, p2 = min_snap(t, v), min_snap(a * t, v)
    tt = np.linspace(t[0], t[-1], 333)
    for k in range(5):
        assert np.allclose(p2(a * tt, k), p1(tt, k) * a**-k, rtol=1e-8, atol=1e-10 * a**-k)


def test_translation_invariance():
    t, v = random_keyframes(seed=9)
    shift = np.array([10.0, -3.0, 1e3])
    p1, p2 = min_snap(t, v), min_snap(t, v + shift)
    tt = np.linspace(t[0], t[-1], 100)
    assert np.allclose(p2(tt) - shift, p1(tt), atol=1e-8)
    assert np.allclose(p2(tt, 3), p1(tt, 3), atol=1e-7)


def test_two_keyframes_single_segment():
    # rest to snap at both ends is 10 conditions: degree 9 would be the plain interpolant, so the
    # default leaves one free coefficient (degree 11), and its snap is lower than the interpolant's
    pp = min_snap([0.0, 2.0], [[0.0], [1.0]])
    assert pp.degree == 11
    assert pp.cost(4)[0] < min_snap([0.0, 2.0], [[0.0], [1.0]], degree=9).cost(4)[0]
    assert pp(2.0)[0] == pytest.approx(1.0)
    tt = np.linspace(0.0, 2.0, 201)
    for k in range(1, 5):
        scale = np.max(np.abs(pp(tt, k)))  # the derivative's size inside: rounding is relative to it
        assert abs(pp(0.0, k)[0]) < 1e-10 * scale and abs(pp(2.0, k)[0]) < 1e-10 * scale
    with pytest.raises(SolverError):
        min_snap([0.0, 2.0], [[0.0], [1.0]], degree=7)


@pytest.mark.parametrize("h", [0.05, 1000.0])
def test_extreme_segment_lengths(h):
    rng = np.random.default_rng(10)
    t = np.arange(20) * h
    v = rng.normal(size=(20, 2))
    sol = solve(make_problem(t, v))
    assert sol.max_constraint_residual < 1e-10
    assert np.all(np.isfinite(sol.trajectory.coefficients))
    ref = min_snap(np.arange(20) * 1.0, v)  # the same problem in 1 s units, rescaled
    tt = np.linspace(0, 19, 500)
    assert np.allclose(sol.trajectory(tt * h), ref(tt), atol=1e-8)
    assert np.allclose(sol.trajectory(tt * h, 4) * h**4, ref(tt, 4), rtol=1e-6, atol=1e-6)


def test_mixed_extreme_segment_lengths():
    """0.05 s and 1000 s segments in one problem, on data that is smooth at both scales.

    (With rest conditions next to a 0.05 s segment the exact optimum itself carries snap of
    order 1/h^4 into the long neighbours: that problem is ill-conditioned by nature, not by the
    solver, and the residual check refuses it rather than return a wrong answer.)
    """
    t = np.array([0.0, 0.05, 0.1, 1000.1, 1000.15, 2000.15, 3000.15])
    v = np.sin(2 * np.pi * t / 4000.0)[:, None]
    sol = solve(make_problem(t, v, rest_order=0))
    pp = sol.trajectory
    assert sol.max_constraint_residual < 1e-12
    assert np.max(np.abs(pp(t) - v)) < 1e-12
    for k in range(1, 5):
        left, right = left_right(pp, t[1:-1], k)
        assert np.all(np.abs(left - right) <= 1e-9 * (1 + np.abs(right))), k
    tt = np.linspace(t[0], t[-1], 10001)
    assert np.max(np.abs(pp(tt)[:, 0] - np.sin(2 * np.pi * tt / 4000.0))) < 0.05


def test_fixed_derivatives_are_met():
    t, v = random_keyframes(m=6, d=2, seed=11)
    der = np.full((6, 3, 2), np.nan)
    der[2, 0, 1] = 0.7  # velocity of axis 1 at keyframe 2
    der[3, 1, 0] = -2.0  # acceleration of axis 0 at keyframe 3
    der[5, 0, 0] = 0.3  # end velocity overrides the rest condition
    pp = min_snap(t, v, der)
    assert pp(t[2], 1)[1] == pytest.approx(0.7, abs=1e-9)
    assert pp(t[3], 2)[0] == pytest.approx(-2.0, abs=1e-9)
    assert pp(t[5], 1)[0] == pytest.approx(0.3, abs=1e-9)
    assert pp(t[5], 1)[1] == pytest.approx(0.0, abs=1e-9)


def test_floor_bound_is_enforced_everywhere():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    z = np.array([1.0, 0.05, 1.0, 0.05, 1.0])
    free = min_snap(t, z)
    tt = np.linspace(0, 4, 40001)
    assert free(tt).min() < -0.01  # the unconstrained optimum dips below the floor
    bounded = solve(make_problem(t, z, lower=[0.0]))
    assert bounded.backend == "clarabel"
    assert bounded.trajectory(tt).min() >= -1e-7
    assert np.max(np.abs(bounded.trajectory(t)[:, 0] - z)) < 1e-6
    # an inactive bound keeps the fast back-end and its exact optimum
    loose = solve(make_problem(t, z, lower=[-10.0]))
    assert loose.backend == "banded" and "inactive" in loose.status


def test_bad_problems_raise():
    with pytest.raises(ValueError):
        make_problem([0.0, 1.0, 1.0], [[0], [1], [2]])
    with pytest.raises(ValueError):
        make_problem([0.0, 1.0], [[0.0], [np.nan]])
    with pytest.raises(ValueError):  # free ends and too few keyframes: not unique
        make_problem([0.0, 1.0, 2.0], [[0], [1], [0]], rest_order=0)


def test_linear_banded_structure():
    """The KKT half-bandwidth does not grow with the number of segments."""
    from vrbopt.spline.constraints import equality_system

    widths = []
    for m in (10, 100):
        t, v = random_keyframes(m=m, d=1)
        problem = make_problem(t, v)
        eq = equality_system(problem, np.array([0]))
        widths.append(max(np.max(np.diff(eq.row_start)), 0))
        assert constraint_residual(problem, solve(problem).trajectory.coefficients.reshape(-1, 1)) < 1e-10
    assert widths[0] == widths[1]


def test_a_floor_that_holds_to_the_checks_tolerance():
    """Take off from the floor to 3 m with zero climb rate at 5 s and 15 s and land at 20 s: the
    unbounded spline sags through the floor between 5 and 15 s, the bounded one rests on it.
    Clarabel alone met the bound to ~1e-8 (a 4 nm dip that the 1e-9 checks fail); polished, the
    bound holds to a tenth of the checks' tolerance (1e-12 here; -2e-12 seen on another CPU) and the
    keyframes to 1e-11."""
    times = np.array([0.0, 5.0, 15.0, 20.0])
    values = np.array([[0.0], [3.0], [3.0], [0.0]])
    derivs = np.full((4, 1, 1), np.nan)
    derivs[1, 0, 0] = derivs[2, 0, 0] = 0.0  # velocity at keyframes 1 and 2
    t = np.linspace(0.0, 20.0, 200_001)
    unbounded = solve(make_problem(times, values, derivs)).trajectory(t)[:, 0]
    bounded_problem = make_problem(times, values, derivs, lower=np.array([0.0]))
    bounded = solve(bounded_problem).trajectory
    assert unbounded.min() < -0.1  # the hold sags through the floor without the bound
    assert bounded(t)[:, 0].min() >= -TOLERANCE / 10
    assert np.allclose(bounded(times)[:, 0], values[:, 0], rtol=0.0, atol=1e-11)
    assert np.allclose(bounded(times[1:3], 1)[:, 0], 0.0, rtol=0.0, atol=1e-11)
