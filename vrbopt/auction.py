"""Big assignments by the auction algorithm with epsilon scaling (Bertsekas 1988; Bertsekas and
Castanon 1991), with its optimality measured by duality.

SciPy's exact assignment (a shortest augmenting path method) is cubic on the point clouds of a
show: a grid to a sphere takes about 5 minutes at 10,000 vehicles, a sphere to a word longer
still. The auction takes 11-17 s there (0.7-1.4 s at 2,500, where SciPy takes 10-15 s).

Each unassigned row ``i`` bids for the column ``j1`` that minimises ``cost[i, j] + price[j]``,
raising its price by the margin over the second best plus ``eps``, and takes it from its owner.
At the end of a phase every row holds a column within ``eps`` of its best (epsilon
complementary slackness), so the total cost is within ``N * eps`` of the minimum. The phases
divide ``eps`` by :data:`THETA`, from an eighth of the largest cost down to ``tol / N``.

The result is certified, not assumed: the prices give a lower bound on every assignment's cost,
``sum_i min_j (cost[i, j] + price[j]) - sum_j price[j]``, and :func:`auction` returns the gap
between it and the cost found. Ties (a lattice to a lattice) are broken by the lowest column in
the Gauss-Seidel order of the bids, the same way on every run.

The kernel is plain Python in the subset Numba compiles (the ``fast`` extra); without Numba the
same bids run with one NumPy scan of the row each, the same additions and comparisons, so both
give the same assignment and prices (a test compares them).
"""

from __future__ import annotations

import importlib.util
import math

import numpy as np

#: The factor between phases' eps (measured at 2,500 vehicles: 4 and 8 about equally fast).
THETA = 8.0

_COMPILED = None


def compiled():
    """The compiled :func:`_bids`, or None without Numba."""
    global _COMPILED
    if _COMPILED is None and importlib.util.find_spec("numba") is not None:
        import numba

        _COMPILED = numba.njit(cache=True, nogil=True)(_bids)
    return _COMPILED


def _bids(cost, eps_schedule, price, slot):
    """Run one auction phase per eps of ``eps_schedule``; ``price`` (N,) is updated in place and
    ``slot`` (N,) receives each row's column. Returns the number of bids."""
    n = cost.shape[0]
    owner = np.empty(n, np.int64)
    stack = np.empty(n, np.int64)
    bids = 0
    for e in range(eps_schedule.shape[0]):
        eps = eps_schedule[e]
        for j in range(n):
            owner[j] = -1
        for i in range(n):
            slot[i] = -1
            stack[i] = n - 1 - i
        top = n
        while top > 0:
            top -= 1
            i = stack[top]
            w1 = np.inf
            w2 = np.inf
            j1 = -1
            for j in range(n):
                w = cost[i, j] + price[j]
                if w < w1:
                    w2 = w1
                    w1 = w
                    j1 = j
                elif w < w2:
                    w2 = w
            price[j1] += (w2 - w1) + eps
            k = owner[j1]
            owner[j1] = i
            slot[i] = j1
            if k >= 0:
                slot[k] = -1
                stack[top] = k
                top += 1
            bids += 1
    return bids


def _bids_numpy(cost, eps_schedule, price, slot):
    """:func:`_bids` with each row's scan done by NumPy: the same sums and the same choices
    (``argmin`` takes the first of equal values, as the loop's strict comparison does)."""
    n = cost.shape[0]
    owner = np.full(n, -1, np.int64)
    bids = 0
    for eps in eps_schedule:
        owner[:] = -1
        slot[:] = -1
        stack = list(range(n))  # popped from the end: row 0 first, as in the kernel
        stack.reverse()
        while stack:
            i = stack.pop()
            w = cost[i] + price
            j1 = int(np.argmin(w))
            w1 = w[j1]
            w[j1] = np.inf
            w2 = w.min()
            price[j1] += (w2 - w1) + eps
            k = int(owner[j1])
            owner[j1] = i
            slot[i] = j1
            if k >= 0:
                slot[k] = -1
                stack.append(k)
            bids += 1
    return bids


def schedule(cost_max: float, n: int, tol: float) -> np.ndarray:
    """The phases' eps: ``cost_max / THETA`` divided by THETA until below ``tol / n``, then
    ``tol / n`` (so the last phase guarantees a gap of at most ``tol``)."""
    final = tol / n
    eps = []
    e = cost_max / THETA
    while e > final:
        eps.append(e)
        e /= THETA
    eps.append(final)
    return np.array(eps)


def auction(cost: np.ndarray, tol: float, chunk: int = 1000) -> tuple[np.ndarray, float, int]:
    """A minimum-cost assignment of the rows of a square ``cost`` (N, N) to its columns, to within
    ``tol`` in total cost.

    Returns
    -------
    slot : (N,) int, the column of each row (a permutation).
    gap : the cost found minus the prices' lower bound on every assignment (at most ``tol`` up to
        rounding; :class:`RuntimeError` if it is not).
    bids : how many bids were made.
    """
    n = cost.shape[0]
    price = np.zeros(n)
    slot = np.empty(n, np.int64)
    kernel = compiled() or _bids_numpy
    bids = kernel(cost, schedule(float(cost.max(initial=0.0)), n, tol), price, slot)
    primal = math.fsum(cost[np.arange(n), slot])
    # the bound row block by row block: no second (N, N) array
    best = np.concatenate([(cost[i: i + chunk] + price).min(axis=1) for i in range(0, n, chunk)])
    gap = primal - (math.fsum(best) - math.fsum(price))
    if not (np.array_equal(np.sort(slot), np.arange(n)) and gap <= 2.0 * tol):
        raise RuntimeError(f"the auction did not reach its tolerance: gap {gap:.3g} > {tol:.3g}")
    return slot, gap, int(bids)
