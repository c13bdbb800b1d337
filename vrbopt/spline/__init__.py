"""Minimum-snap (or any cost order) splines through keyframes at fixed times.

``problem`` holds the problem as plain data (:class:`MinSnapProblem`, :func:`make_problem`);
``constraints`` the equality layout cached per shape; ``banded`` and ``clarabel`` the two
back-ends; ``solve`` the name -> back-end table, :func:`solve` and :func:`min_snap`. Only
``clarabel`` imports cvxpy, and only when a bound needs it.
"""

from .constraints import clear_caches
from .problem import MinSnapProblem, MinSnapSolution, auto_degree, make_problem
from .solve import BACKENDS, min_snap, solve

__all__ = ["BACKENDS", "clear_caches", "MinSnapProblem", "MinSnapSolution", "auto_degree", "make_problem", "min_snap", "solve"]
