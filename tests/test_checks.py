import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from vrbopt.clearance import certify_clearance
from vrbopt.polynomial import PiecewisePolynomial
from vrbopt.transitions import StraightTransition, TransitionRequest


def crossing(offset_z=0.05, t0=0.0, t1=2.0):
    start = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, offset_z], [3.0, 3.0, 0.0]])
    goal = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, offset_z], [3.0, 4.0, 0.0]])
    return StraightTransition().plan(TransitionRequest(start, goal, t0, t1, np.full(3, 0.1))).local


def true_min(local, i, j):
    f = lambda t: np.linalg.norm(local(t)[i] - local(t)[j])  # noqa: E731
    grid = np.linspace(local.start, local.end, 20001)
    k = int(np.argmin([f(t) for t in grid]))
    res = minimize_scalar(f, bounds=(grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]), method="bounded",
                          options={"xatol": 1e-12})
    return res.fun, res.x


def test_certificate_finds_a_dip_between_samples():
    local = crossing()
    # samples at 2.5 Hz straddle the crossing (t = 1.0 s is not among them) and miss the dip
    t = np.linspace(0.0, 2.0, 6)
    p = local(t)
    sampled = np.min(np.linalg.norm(p[:, 0] - p[:, 1], axis=1))
    assert sampled > 0.2
    rep = certify_clearance(local, np.full(3, 0.1), ["a", "b", "c"])
    d_true, t_true = true_min(local, 0, 1)
    assert d_true == pytest.approx(0.05, abs=1e-9)
    assert rep.certified_m <= d_true + 1e-12 <= rep.achieved_m + 1e-9
    assert rep.achieved_m - d_true < 1e-9
    assert rep.pair == ("a", "b") and rep.time_s == pytest.approx(t_true, abs=2e-3)
    assert len(rep.violations) == 1
    v = rep.violations[0]
    assert v.vehicle == "a-b" and v.quantity == "separation_m" and v.limit == pytest.approx(0.2)
    assert v.value == pytest.approx(0.05, abs=2e-3)
    assert "a-b: separation_m" in v.message()


def test_certificate_bound_is_valid_on_random_transitions():
    rng = np.random.default_rng(4)
    for _ in range(20):
        start, goal = rng.normal(size=(2, 6, 3))
        local = StraightTransition().plan(TransitionRequest(start, goal, 0.0, 1.0, np.full(6, 0.05))).local
        rep = certify_clearance(local, np.full(6, 0.05), [str(i) for i in range(6)])
        tt = np.linspace(0, 1, 4001)
        p = local(tt)
        d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1) + np.eye(6) * 1e9
        assert rep.certified_m <= d.min() + 1e-12
        assert rep.achieved_m <= d.min() + 1e-5  # refined-grid resolution


def test_holds_report_exact_constant_distance():
    slots = np.array([[0.0, 0, 0], [0.7, 0, 0], [0, 0.9, 0]])
    local = PiecewisePolynomial(np.array([0.0, 5.0]), slots[None, None])
    rep = certify_clearance(local, np.full(3, 0.3), ["a", "b", "c"])
    assert rep.certified_m == pytest.approx(0.7) and rep.achieved_m == pytest.approx(0.7)
    assert rep.violations == []


def test_certificate_for_a_large_team_against_dense_sampling():
    """60 vehicles (pruned by hull boxes and the k-d tree): the certificate bounds the sampled
    minimum from below and names exactly the pairs that come too close."""
    rng = np.random.default_rng(11)
    n = 60
    start = rng.uniform(0, 6, size=(n, 3)) * [1, 1, 0.1]
    goal = rng.uniform(0, 6, size=(n, 3)) * [1, 1, 0.1]
    radii = np.full(n, 0.1)
    local = StraightTransition().plan(TransitionRequest(start, goal, 0.0, 1.0, radii)).local
    names = [f"v{i}" for i in range(n)]
    rep = certify_clearance(local, radii, names)
    t = np.linspace(0.0, 1.0, 4001)
    p = local(t)
    d = np.linalg.norm(p[:, :, None] - p[:, None, :], axis=-1).min(axis=0) + np.eye(n) * 1e9
    assert rep.certified_m <= d.min() + 1e-12
    found = {tuple(sorted(v.indices)) for v in rep.violations}
    sure = {(i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] < 0.2 - 1e-3}
    maybe = {(i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] < 0.2 + 1e-3}
    assert sure and sure <= found <= maybe
