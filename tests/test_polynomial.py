import numpy as np
import pytest
from scipy.interpolate import PPoly

from vrbopt.polynomial import PiecewisePolynomial, smoothstep_coefficients, subdivided_bernstein


def random_pp(seed=0, degree=7, shape=(2,)):
    rng = np.random.default_rng(seed)
    breaks = np.cumsum(np.r_[0.0, rng.uniform(0.1, 3.0, 5)])
    coeffs = rng.normal(size=(5, degree + 1) + shape)
    return PiecewisePolynomial(breaks, coeffs)


def to_scipy(pp):
    """An independent oracle: scipy PPoly in raw local time, highest power first."""
    h = pp.durations
    c = np.zeros((pp.degree + 1, pp.n_pieces) + pp.value_shape)
    for s in range(pp.n_pieces):
        for j in range(pp.degree + 1):
            c[pp.degree - j, s] = pp.coefficients[s, j] / h[s] ** j
    return PPoly(c, pp.breaks)


def test_matches_scipy_ppoly_for_every_derivative():
    pp = random_pp()
    oracle = to_scipy(pp)
    t = np.random.default_rng(1).uniform(pp.start, pp.end, (40, 3))
    for k in range(pp.degree + 2):
        ref = oracle(t, nu=k)
        got = pp(t, k)
        assert got.shape == (40, 3, 2)
        assert np.max(np.abs(got - ref)) <= 1e-11 * (1 + np.max(np.abs(ref)))


def test_derivative_object_agrees_with_evaluation():
    pp = random_pp(shape=(2, 3))
    t = np.linspace(pp.start, pp.end, 101)
    for k in range(5):
        assert np.allclose(pp.derivative(k)(t), pp(t, k), rtol=1e-12, atol=1e-9)


def test_left_limits_at_breaks():
    pp = random_pp()
    inner = pp.breaks[1:-1]
    oracle = to_scipy(pp)
    left = pp(inner, 0, side="left")
    assert np.allclose(left, oracle(inner - 1e-13), atol=1e-9)
    # right is the default and uses the next piece
    assert np.allclose(pp(inner), pp.coefficients[1:, 0])


def test_cost_equals_sampled_integral():
    pp = random_pp(degree=9)
    from scipy.integrate import quad

    for k in (2, 4):
        exact = pp.cost(k)
        sampled = [sum(quad(lambda t, k=k, a=a: pp(t, k)[a] ** 2, a0, b0, limit=200)[0]
                       for a0, b0 in zip(pp.breaks[:-1], pp.breaks[1:])) for a in range(2)]
        assert np.allclose(exact, sampled, rtol=1e-9)


def test_outside_domain_raises():
    pp = random_pp()
    with pytest.raises(ValueError):
        pp(pp.end + 1.0)


def test_smoothstep_rest_to_snap():
    s = PiecewisePolynomial(np.array([0.0, 1.0]), smoothstep_coefficients(4)[None, :])
    assert s(0.0) == pytest.approx(0.0) and s(1.0) == pytest.approx(1.0)
    for k in range(1, 5):
        assert abs(s(0.0, k)) < 1e-12 and abs(s(1.0, k)) < 1e-9
    assert np.all(np.diff(s(np.linspace(0, 1, 1001))) >= 0)  # monotone


def test_bernstein_hull_bounds_the_polynomial():
    rng = np.random.default_rng(3)
    a = rng.normal(size=9)
    b = subdivided_bernstein(8, 16) @ a  # (16, 9)
    tau = np.linspace(0, 1, 20001)
    values = np.polynomial.polynomial.polyval(tau, a)
    assert b.min() <= values.min() + 1e-12
    assert values.min() - b.min() < 0.05 * (values.max() - values.min())  # tight with subdivision
    # end coefficients are exact values
    assert np.allclose(b[:, 0], np.polynomial.polynomial.polyval(np.arange(16) / 16, a))


def test_gathered_is_the_diagonal_of_the_whole_evaluation_and_independent_of_the_other_pairs():
    """Column cols[k] at time t[k]: against evaluating every column at every time (the matrix
    path), for positions (N, 3) and yaws (N,), derivatives 0..4, right and left at breaks; a pair's
    numbers are the same bits alone as among 200 others."""
    from vrbopt.polynomial import Gathered

    rng = np.random.default_rng(7)
    breaks = np.array([0.0, 0.5, 1.3, 2.0])
    for value in ((7, 3), (7,)):
        pp = PiecewisePolynomial(breaks, rng.normal(size=(3, 9) + value))
        t = np.concatenate([rng.uniform(0, 2, 197), breaks[1:]])
        cols = rng.integers(0, 7, t.size)
        for side in ("right", "left"):
            got = Gathered(pp, cols).derivatives(t, 4, side)
            want = pp.derivatives(t, 4, side)[:, np.arange(t.size), cols][:, :, None]
            assert got.shape == (5, t.size, 1) + value[1:]
            scale = np.abs(want).max(axis=1, keepdims=True)
            assert np.all(np.abs(got - want) <= 1e-13 * scale)
            alone = Gathered(pp, cols[5:6]).derivatives(t[5:6], 4, side)
            assert np.array_equal(alone[:, 0], got[:, 5])
