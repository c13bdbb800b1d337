"""vrbopt: coordinated agile flight for quadrotor teams with virtual rigid bodies.

Public entry points: :func:`min_snap` and :class:`PiecewisePolynomial` (trajectories),
:func:`load_show` (specs), :func:`solve_show` (the whole pipeline, giving a :class:`ShowResult`)
and :func:`evaluate` (sampling a plan). The pipeline, in the folder names: ``spec`` ->
``spline`` -> ``vrb`` -> ``formation`` / ``transitions`` -> ``sampling`` (``flatness``) ->
``checks`` -> ``outputs``; ``sim`` flies a plan in closed loop.

The names are loaded on first use (PEP 562): importing ``vrbopt`` itself costs a few
milliseconds, so the command line installs its signal handlers and a worker process its
parent-death signal before numpy, SciPy and CasADi load.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .errors import ExecutionError, InputError, SolverError, SpecError, UsageError, VrbOptError

#: Public name -> the module that defines it.
_LAZY = {
    "ShowResult": "pipeline", "solve_show": "pipeline", "PiecewisePolynomial": "polynomial",
    "Samples": "sampling", "evaluate": "sampling", "Show": "spec", "load_show": "spec", "parse_show": "spec",
    "make_problem": "spline", "min_snap": "spline", "solve": "spline",
}

if TYPE_CHECKING:
    from .pipeline import ShowResult, solve_show
    from .polynomial import PiecewisePolynomial
    from .sampling import Samples, evaluate
    from .spec import Show, load_show, parse_show
    from .spline import make_problem, min_snap, solve


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    try:  # a submodule (``vrbopt.jet``, ``from vrbopt import certificate``)
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None


__all__ = [
    "ExecutionError", "InputError", "PiecewisePolynomial", "Samples", "Show", "ShowResult", "SolverError", "SpecError",
    "UsageError", "VrbOptError", "evaluate", "load_show", "make_problem", "min_snap", "parse_show", "solve",
    "solve_show",
]
__version__ = "0.1.0"
