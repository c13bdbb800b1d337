"""vrbopt: coordinated agile flight for quadrotor teams with virtual rigid bodies.

Public entry points: :func:`min_snap` and :class:`PiecewisePolynomial` (trajectories),
:func:`load_show` (specs) and :func:`solve_show` (the whole pipeline).
"""

from .errors import SolverError, SpecError, VrbOptError
from .minsnap import make_problem, min_snap, solve
from .polynomial import PiecewisePolynomial
from .show import solve_show
from .spec import load_show, parse_show

__all__ = [
    "PiecewisePolynomial", "min_snap", "make_problem", "solve", "load_show", "parse_show",
    "solve_show", "SpecError", "SolverError", "VrbOptError",
]
__version__ = "0.1.0"
