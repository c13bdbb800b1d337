"""Solving a min-snap problem: a name -> back-end table, and :func:`min_snap`.

Back-ends (each one function ``problem -> (x, status, residual)``):

- ``"banded"``: equality constraints only, the banded KKT solve (:mod:`.banded`);
- ``"clarabel"``: the same QP through cvxpy + Clarabel (:mod:`.clarabel`), which also takes bounds
  on a coordinate over the whole trajectory;
- ``"auto"`` (default): banded, and when the problem has bounds that the banded optimum does not
  provably satisfy, Clarabel. (An optimum that satisfies the bounds is the bounded optimum too.)
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from ..errors import SolverError, SpecError
from ..polynomial import PiecewisePolynomial
from .banded import solve_banded
from .clarabel import solve_clarabel
from .constraints import bounds_certified, constraint_residual
from .problem import MinSnapProblem, MinSnapSolution, cost, make_problem, trajectory

#: Largest relative equality residual accepted from each back-end.
RESIDUAL_TOLERANCE = {"banded": 1e-8, "clarabel": 1e-6}


def _banded(problem: MinSnapProblem) -> tuple[np.ndarray, str, str, float]:
    if problem.has_bounds:
        raise SpecError("the banded back-end takes equality constraints only; use 'clarabel' or 'auto'")
    x, res = solve_banded(problem)
    return x, "banded", "solved", res


def _clarabel(problem: MinSnapProblem) -> tuple[np.ndarray, str, str, float]:
    x, status = solve_clarabel(problem)
    return x, "clarabel", status, constraint_residual(problem, x)


def _auto(problem: MinSnapProblem) -> tuple[np.ndarray, str, str, float]:
    x, res = solve_banded(problem)
    if not problem.has_bounds:
        return x, "banded", "solved", res
    if bounds_certified(problem, x):
        return x, "banded", "solved (bounds inactive, certified)", res
    return _clarabel(problem)


#: Back-end name -> function returning (x, back-end used, status, relative residual).
BACKENDS: dict[str, Callable[[MinSnapProblem], tuple[np.ndarray, str, str, float]]] = {
    "auto": _auto, "banded": _banded, "clarabel": _clarabel,
}


def solve(problem: MinSnapProblem, backend: str = "auto") -> MinSnapSolution:
    """Solve a min-snap problem with a back-end named in :data:`BACKENDS`.

    Raises :class:`~vrbopt.errors.SpecError` for an unknown back-end (the message lists the
    choices) and :class:`~vrbopt.errors.SolverError` when no valid solution is found.
    """
    if backend not in BACKENDS:
        raise SpecError(f"unknown min-snap back-end {backend!r} (choose from {', '.join(BACKENDS)})")
    t0 = time.perf_counter()
    x, used, status, res = BACKENDS[backend](problem)
    elapsed = time.perf_counter() - t0
    if not np.all(np.isfinite(x)):
        raise SolverError(f"min-snap ({used}): the solution is not finite")
    if res > RESIDUAL_TOLERANCE[used]:
        raise SolverError(
            f"min-snap ({used}): constraints violated by {res:.3g} (relative) after solve; "
            "the keyframe conditions are inconsistent or ill-posed"
        )
    return MinSnapSolution(trajectory(problem, x), cost(problem, x), status, used, elapsed, res)


def min_snap(
    breaks: np.ndarray, values: np.ndarray, derivatives: np.ndarray | None = None, *,
    backend: str = "auto", **options,
) -> PiecewisePolynomial:
    """Minimum-snap piecewise polynomial through keyframes at fixed times.

    ``options`` are those of :func:`~vrbopt.spline.make_problem` (cost_order, rest_order, degree,
    continuity, lower, upper); ``backend`` those of :func:`solve`. Returns a
    :class:`~vrbopt.polynomial.PiecewisePolynomial` with breaks at the keyframe times and value
    shape ``(D,)``.

    Example
    -------
    >>> pp = min_snap([0.0, 1.0, 3.0], [[0.0], [1.0], [0.0]])
    >>> float(pp(1.0)[0])
    1.0
    """
    return solve(make_problem(breaks, values, derivatives, **options), backend).trajectory
