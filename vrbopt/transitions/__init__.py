"""Transitions between formations: one seam, three methods.

``base`` holds what every method takes and returns (request, plan, typed outcome); ``straight``,
``vector_field`` (with its ODE integrator in ``ode``) and ``optimized`` (the CasADi NLP, the only
CasADi importer) are the methods; ``registry`` maps the spec's method names to them.
"""

from .base import Outcome, OutcomeKind, TransitionMethod, TransitionPlan, TransitionRequest, straight_plan
from .optimized import OptimizedTransition
from .registry import METHOD_NAMES, METHODS, method
from .straight import StraightTransition
from .vector_field import VectorFieldTransition

__all__ = [
    "METHODS", "METHOD_NAMES", "OptimizedTransition", "Outcome", "OutcomeKind", "StraightTransition",
    "TransitionMethod", "TransitionPlan", "TransitionRequest", "VectorFieldTransition", "method", "straight_plan",
]
