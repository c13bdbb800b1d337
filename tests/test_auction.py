"""The auction assignment against SciPy's exact one (an independent oracle), its two paths
against each other, and its use for big teams."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from vrbopt import auction as auction_mod
from vrbopt import formation
from vrbopt.auction import auction, schedule


def _clouds(seed: int, n: int):
    rng = np.random.default_rng(seed)
    return rng.uniform(-10, 10, (n, 3)), rng.normal(0, 5, (n, 3))


@pytest.mark.parametrize("seed", range(4))
def test_random_clouds_get_scipys_optimum(seed):
    """Float clouds have one optimum: the auction finds SciPy's permutation, its cost within the
    tolerance, and its measured gap is the true one up to rounding."""
    p, q = _clouds(seed, 300)
    cost = cdist(p, q, "sqeuclidean")
    slot, gap, bids = auction(cost, 1e-6)
    rows, cols = linear_sum_assignment(cost)
    best = cost[rows, cols].sum()
    assert np.array_equal(slot[rows], cols)
    assert bids >= 300
    assert -1e-9 <= gap <= 1e-6
    assert cost[np.arange(300), slot].sum() - best <= 1e-6


def test_a_lattice_to_a_lattice_with_ties_reaches_the_minimum():
    """A 12 x 12 grid to the same grid turned a quarter turn: many optimal permutations. The one
    found costs the minimum (SciPy's) to within the tolerance."""
    g = np.array([[i, j, 0.0] for j in range(12) for i in range(12)]) - 5.5
    rot = g @ np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]).T + [0.3, 0.0, 0.0]
    cost = cdist(g, rot, "sqeuclidean")
    slot, gap, _ = auction(cost, 1e-6)
    rows, cols = linear_sum_assignment(cost)
    assert sorted(slot.tolist()) == list(range(len(g)))
    assert abs(cost[np.arange(len(g)), slot].sum() - cost[rows, cols].sum()) <= 1e-6
    assert gap <= 1e-6


def test_the_numpy_bids_are_the_compiled_bids():
    """Without Numba the same bids are made: the same permutation and bit-identical prices."""
    kernel = auction_mod.compiled()
    if kernel is None:
        pytest.skip("Numba is not installed (the fast extra)")
    p, q = _clouds(7, 150)
    cost = cdist(p, q, "sqeuclidean")
    eps = schedule(float(cost.max()), 150, 1e-6)
    out = []
    for bids in (kernel, auction_mod._bids_numpy):
        price, slot = np.zeros(150), np.empty(150, np.int64)
        out.append((bids(cost, eps, price, slot), price, slot))
    assert out[0][0] == out[1][0]
    assert np.array_equal(out[0][1], out[1][1]) and np.array_equal(out[0][2], out[1][2])


def test_the_schedule_ends_at_the_tolerance_over_n():
    eps = schedule(800.0, 1000, 1e-6)
    assert eps[0] == 100.0 and eps[-1] == 1e-6 / 1000
    assert np.all(np.diff(eps) < 0)


def test_big_teams_are_assigned_by_the_auction_in_any_listing_order(monkeypatch):
    """From AUCTION_N vehicles (lowered here to 100) the slots are the auction's: SciPy's optimum
    to within the tolerance, and the same slots whatever order the vehicles are listed in."""
    monkeypatch.setattr(formation, "AUCTION_N", 100)
    calls = []
    monkeypatch.setattr(formation, "auction", lambda *a: calls.append(1) or auction(*a))
    p, q = _clouds(11, 400)
    slot = formation.assign_slots(p, q)
    assert calls
    cost = cdist(p, q, "sqeuclidean")
    rows, cols = linear_sum_assignment(cost)
    assert cost[np.arange(400), slot].sum() - cost[rows, cols].sum() <= 1e-6
    perm = np.random.default_rng(1).permutation(400)
    assert np.array_equal(formation.assign_slots(p[perm], q), slot[perm])
