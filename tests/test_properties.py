"""Property tests over random problems (hypothesis), kept small enough for CI."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from vrbopt import make_problem, solve
from vrbopt.clearance import certify_clearance
from vrbopt.transitions import StraightTransition, TransitionRequest, VectorFieldTransition

durations = st.lists(st.floats(0.1, 10.0), min_size=1, max_size=10)
seeds = st.integers(0, 2**31 - 1)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(durations, seeds, st.sampled_from([3, 4]))
def test_min_snap_meets_its_conditions(h, seed, cost_order):
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(h)])
    v = rng.normal(size=(t.size, 2)) * rng.uniform(0.1, 10.0)
    sol = solve(make_problem(t, v, cost_order=cost_order))
    pp = sol.trajectory
    scale = 1.0 + np.max(np.abs(v))
    assert np.max(np.abs(pp(t) - v)) <= 1e-8 * scale
    for k in range(1, cost_order + 1):
        assert np.max(np.abs(pp(t[[0, -1]], k, side="left"))) <= 1e-6 * scale * max(1.0, 1.0 / min(h)) ** k
        if t.size > 2:
            left, right = pp(t[1:-1], k, side="left"), pp(t[1:-1], k)
            assert np.max(np.abs(left - right)) <= 1e-6 * (1 + np.max(np.abs(right)))
    # the cost from monomial coefficients is a quadratic form as ill-conditioned as a Hilbert
    # matrix (~1e10 at degree 7): two ways of computing it agree to ~eps * 1e10 at worst, so 1e-6
    assert np.allclose(sol.cost, pp.cost(cost_order), rtol=1e-6, atol=1e-12)


@settings(max_examples=25, deadline=None, derandomize=True)
@given(st.integers(2, 7), seeds)
def test_certificate_never_overstates_clearance(n, seed):
    rng = np.random.default_rng(seed)
    start, goal = rng.uniform(-1, 1, size=(2, n, 3))
    radii = np.full(n, 0.05)
    req = TransitionRequest(start, goal, 0.0, 2.0, radii)
    for method in (StraightTransition(), VectorFieldTransition()):
        local = method.plan(req).local
        rep = certify_clearance(local, radii, [str(i) for i in range(n)])
        t = np.linspace(0.0, 2.0, 2001)
        p = local(t)
        d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1) + np.eye(n) * 1e9
        assert rep.certified_m <= d.min() + 1e-12
        # the achieved distance is attained by the named pair at the named time (evaluated here)
        names = [str(i) for i in range(n)]
        i, j = names.index(rep.pair[0]), names.index(rep.pair[1])
        at = local(rep.time_s)
        assert abs(np.linalg.norm(at[i] - at[j]) - rep.achieved_m) < 1e-9


@settings(max_examples=20, deadline=None, derandomize=True)
@given(st.integers(2, 6), seeds)
def test_vector_field_arrives_exactly_and_rests(n, seed):
    rng = np.random.default_rng(seed)
    start = rng.uniform(-1, 1, size=(n, 3))
    goal = rng.uniform(-1, 1, size=(n, 3))
    req = TransitionRequest(start, goal, 1.0, 4.0, np.full(n, 0.1))
    local = VectorFieldTransition().plan(req).local
    assert np.max(np.abs(local(4.0, side="left") - goal)) < 1e-9
    for k in range(1, 5):
        assert np.max(np.abs(local(1.0, k))) < 1e-6 and np.max(np.abs(local(4.0, k, side="left"))) < 1e-6


@settings(max_examples=40, deadline=None, derandomize=True)
@given(durations, seeds, st.sampled_from([(3, 5), (4, 7)]), st.integers(0, 3), st.booleans())
def test_reduced_and_banded_min_snap_agree(h, seed, order_degree, rest, pin):
    """Wherever auto takes the reduced back-end, the banded KKT solve of the same problem gives
    the same trajectory (durations from 0.1 to 10 s, random pins of derivatives the rule allows)."""
    from vrbopt.spline.reduced import applies

    cost_order, degree = order_degree
    rng = np.random.default_rng(seed)
    t = np.concatenate([[0.0], np.cumsum(h)])
    v = rng.normal(size=(t.size, 2)) * rng.uniform(0.1, 10.0)
    der = None
    if pin and t.size > 2:  # a velocity pinned at an interior keyframe (jerk stays free)
        der = np.full((t.size, 1, 2), np.nan)
        der[int(rng.integers(1, t.size - 1)), 0, int(rng.integers(0, 2))] = rng.normal()
    try:
        problem = make_problem(t, v, der, cost_order=cost_order, degree=degree, rest_order=min(rest, cost_order - 1))
    except ValueError:
        return  # too few conditions for this cost order: make_problem refuses, as it should
    assert applies(problem)
    auto = solve(problem)
    banded = solve(problem, "banded")
    tt = np.linspace(t[0], t[-1], 401)
    scale = np.max(np.abs(banded.trajectory(tt)))
    if auto.backend == "reduced":
        assert np.max(np.abs(auto.trajectory(tt) - banded.trajectory(tt))) <= 1e-10 * scale
    else:  # the certificate refused the reduced solve: auto is the banded one
        assert "exceeded" in auto.status or "failed" in auto.status or "rounding could reach" in auto.status
        assert np.array_equal(auto.trajectory.coefficients, banded.trajectory.coefficients)
