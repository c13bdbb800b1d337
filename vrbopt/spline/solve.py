"""Solving a min-snap problem: a name -> back-end table, and :func:`min_snap`.

Back-ends (each one function ``problem -> (x, status, residual)``):

- ``"reduced"``: equality constraints only, for problems whose optimum is fixed by the free
  derivatives at the keyframes (odd degree, continuity the Hermite form gives; see
  :func:`.reduced.applies`): one banded Cholesky over those derivatives (:mod:`.reduced`);
- ``"banded"``: equality constraints only, any problem: the banded KKT solve (:mod:`.banded`);
- ``"clarabel"``: the same QP through cvxpy + Clarabel (:mod:`.clarabel`), which also takes bounds
  on a coordinate over the whole trajectory;
- ``"auto"`` (default): reduced where it applies, its rounding bound from the piece lengths
  (:func:`.reduced.forward_error`) and its measured residual are at most :data:`REDUCED_ACCEPT`, banded elsewhere, and when the problem has bounds that the banded optimum does not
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
from .reduced import applies, forward_error, solve_reduced

#: Largest relative equality residual accepted from each back-end.
RESIDUAL_TOLERANCE = {"reduced": 1e-8, "banded": 1e-8, "clarabel": 1e-6}


#: ``auto`` takes the reduced form when the bound on what its rounding can leave in the
#: trajectory (:func:`.reduced.forward_error`: neighbouring pieces up to ~13x apart in length
#: for snap) and its measured residual (constraints and optimality, typically ~1e-13) are at most
#: this; otherwise the banded KKT solve. The reduced Hessian sums cost blocks of neighbouring
#: pieces, and a long piece's share drowns in a short one's rounding, which the residual (a
#: backward error) does not show with smooth data.
REDUCED_ACCEPT = 1e-10


def _equalities(problem: MinSnapProblem) -> tuple[np.ndarray, str, str, float]:
    """The optimum under the equality constraints alone: (x, back-end, status, relative residual)."""
    note = ""
    bound = forward_error(problem) if applies(problem) else None
    if bound is not None and bound > REDUCED_ACCEPT:
        note = f" (the reduced form's rounding could reach {bound:.1e}: neighbouring pieces' lengths too far apart)"
    elif bound is not None:
        try:
            x, res = solve_reduced(problem)
        except SolverError as exc:  # not positive definite in floating point: the KKT form may still solve it
            note = f" (the reduced solve failed: {exc})"
        else:
            if res <= REDUCED_ACCEPT:
                return x, "reduced", "solved", res
            note = f" (the reduced solve's residual {res:.1e} exceeded {REDUCED_ACCEPT:g})"
    x, res = solve_banded(problem)
    return x, "banded", "solved" + note, res


def _reduced(problem: MinSnapProblem) -> tuple[np.ndarray, str, str, float]:
    if problem.has_bounds:
        raise SpecError("the reduced back-end takes equality constraints only; use 'clarabel' or 'auto'")
    if not applies(problem):
        raise SpecError("the reduced back-end needs an odd degree, fixed derivatives of order below "
                        "(degree + 1) / 2 and a continuity the Hermite form gives; use 'banded' or 'auto'")
    bound = forward_error(problem)
    if bound > RESIDUAL_TOLERANCE["reduced"]:
        raise SolverError(f"min-snap (reduced): neighbouring pieces' lengths are too far apart: its rounding could "
                          f"reach {bound:.1e} (relative), which its residual does not show; use 'banded' or 'auto'")
    x, res = solve_reduced(problem)
    return x, "reduced", "solved", res


def _banded(problem: MinSnapProblem) -> tuple[np.ndarray, str, str, float]:
    if problem.has_bounds:
        raise SpecError("the banded back-end takes equality constraints only; use 'clarabel' or 'auto'")
    x, res = solve_banded(problem)
    return x, "banded", "solved", res


def _clarabel(problem: MinSnapProblem) -> tuple[np.ndarray, str, str, float]:
    x, status = solve_clarabel(problem)
    return x, "clarabel", status, constraint_residual(problem, x)


def _auto(problem: MinSnapProblem) -> tuple[np.ndarray, str, str, float]:
    x, used, status, res = _equalities(problem)
    if not problem.has_bounds:
        return x, used, status, res
    if bounds_certified(problem, x):
        return x, used, status + " (bounds inactive, certified)", res
    # only the bounded axes need the QP solver; the others keep the exact banded optimum (Clarabel
    # meets equalities only to its own tolerance, ~1e-9)
    bounded = [a for a in range(problem.n_axes)
               if (problem.lower is not None and np.isfinite(problem.lower[a]))
               or (problem.upper is not None and np.isfinite(problem.upper[a]))]
    xc, qp_status = solve_clarabel(problem, bounded)
    x = x.copy()
    x[:, bounded] = xc[:, bounded]
    return x, "clarabel", f"{qp_status} (axes {', '.join(map(str, bounded))}; the others {used})", \
        constraint_residual(problem, x)


#: Back-end name -> function returning (x, back-end used, status, relative residual).
BACKENDS: dict[str, Callable[[MinSnapProblem], tuple[np.ndarray, str, str, float]]] = {
    "auto": _auto, "reduced": _reduced, "banded": _banded, "clarabel": _clarabel,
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
    if not np.isfinite(x).all():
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
