"""vrbopt: coordinated agile flight for quadrotor teams with virtual rigid bodies.

Public entry points: :func:`min_snap` and :class:`PiecewisePolynomial` (trajectories),
:func:`load_show` (specs), :func:`solve_show` (the whole pipeline, giving a :class:`ShowResult`)
and :func:`evaluate` (sampling a plan). The pipeline, in the folder names: ``spec`` ->
``spline`` -> ``vrb`` -> ``formation`` / ``transitions`` -> ``sampling`` (``flatness``) ->
``checks`` -> ``outputs``; ``sim`` flies a plan in closed loop.
"""

from .errors import InputError, SolverError, SpecError, UsageError, VrbOptError
from .pipeline import ShowResult, solve_show
from .polynomial import PiecewisePolynomial
from .sampling import Samples, evaluate
from .spec import Show, load_show, parse_show
from .spline import make_problem, min_snap, solve

__all__ = [
    "InputError", "PiecewisePolynomial", "Samples", "Show", "ShowResult", "SolverError", "SpecError", "UsageError",
    "VrbOptError", "evaluate", "load_show", "make_problem", "min_snap", "parse_show", "solve", "solve_show",
]
__version__ = "0.1.0"
