"""Formations in the VRB frame: slot assignment and vehicle positions (paper Theorems 1 and 2).

A *local plan* is one piecewise polynomial ``r(t)`` of value shape ``(N, 3)``: vehicle i's
position in the VRB frame over the whole show (constant pieces during holds, moving pieces during
transitions). Theorem 1 is the special case ``r' = 0`` of Theorem 2, and Theorem 2 is the Leibniz
rule, i.e. a jet product: ``p_i = p_v + R_v r_i`` evaluated on jets gives p_i and its derivatives
to snap exactly.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.spatial.distance import cdist

from . import jet
from .auction import auction
from .polynomial import PiecewisePolynomial
from .signals import interruptible
from .vrb import K_MAX, VrbState

#: Vehicles from which the assignment runs in a helper thread (it takes seconds from about 2,000).
INTERRUPTIBLE_N = 1000
#: Vehicles from which the assignment is the auction's (:mod:`.auction`) instead of SciPy's exact
#: one, which is cubic on a show's point clouds (2,500 vehicles: 10-15 s against about 1 s).
AUCTION_N = 2000
#: The auction's tolerance: its total squared distance is within this of the minimum, m^2.
AUCTION_TOL_M2 = 1e-6


def assign_slots(current: np.ndarray, goal_slots: np.ndarray) -> np.ndarray:
    """Minimum total squared distance assignment of vehicles to the next formation's slots: SciPy's
    exact assignment up to :data:`AUCTION_N` vehicles, from there the auction's, within
    :data:`AUCTION_TOL_M2` of the minimum (its duality gap is checked).

    Parameters
    ----------
    current : (N, 3) the vehicles' current local positions, m.
    goal_slots : (N, 3) the next formation's slots, in the formation's own order, m.

    Returns
    -------
    (N,) int: the goal slot index of each vehicle.

    The cost matrix is built with rows in a canonical order (lexicographic in the current
    position), so ties resolve the same way whatever order the vehicles are listed in.
    """
    order = np.lexsort(current.T[::-1])
    # (N, N) squared distances without an (N, N, 3) temporary (10,000 vehicles: 0.8 GB, not 3.2)
    cost = cdist(current[order], goal_slots, "sqeuclidean")
    # minutes at 10,000 vehicles: where it is long, in a helper thread, so Ctrl-C is not held up
    if len(cost) >= AUCTION_N:
        rows, cols = np.arange(len(cost)), interruptible(auction, cost, AUCTION_TOL_M2)[0]
    elif len(cost) >= INTERRUPTIBLE_N:
        rows, cols = interruptible(linear_sum_assignment, cost)
    else:
        rows, cols = linear_sum_assignment(cost)
    slot = np.empty(current.shape[0], dtype=int)
    slot[order[rows]] = cols
    return slot


def hold(slots: np.ndarray, t0: float, t1: float) -> PiecewisePolynomial:
    """A hold: constant local positions ``slots`` (N, 3) over [t0, t1]."""
    return PiecewisePolynomial(np.array([t0, t1]), slots[None, None, :, :])


def vehicle_positions(vrb: VrbState, local: PiecewisePolynomial, side: str = "right") -> np.ndarray:
    """World positions and derivatives 0..4 of every vehicle (Theorem 2).

    Parameters
    ----------
    vrb : the VRB sampled at times t (T,).
    local : local plan with value shape (N, 3).
    side : which one-sided limit of the local plan to take at its breaks (switch times).

    Returns
    -------
    (5, T, N, 3): p_i^(k) = p_v^(k) + sum_j binom(k, j) R_v^(k-j) r_i^(j), k = 0..4.
    """
    # in place on the arrays just made (the same operations, so the same bits): each pass over
    # (5, T, N, 3) saved is an allocation and a copy per vehicle-sample
    r_jet = jet.from_derivatives(local.derivatives(vrb.t, K_MAX, side), in_place=True)  # (5, T, N, 3)
    rot = vrb.rotation_jet()[:, :, None, :, :]  # (5, T, 1, 3, 3)
    p = jet.matvec(rot, r_jet)  # a component-first view: the flatness map reads each component
    p += vrb.position_jet()[:, :, None, :]
    return jet.to_derivatives(p, in_place=True)
