"""Transitions between formations: one seam, registered methods.

``base`` holds what every method takes and returns (request, plan, typed outcome) and the
registration types; ``straight``, ``vector_field`` (with its ODE integrator in ``ode``) and
``optimized`` (the CasADi NLP, the only CasADi importer) are the methods; ``registry`` maps the
spec's method names to them. ``template.py`` shows a new method.
"""

from .base import (
    MethodEntry,
    MethodOptions,
    Outcome,
    OutcomeKind,
    TransitionMethod,
    TransitionPlan,
    TransitionRequest,
    straight_plan,
)
from .optimized import OptimizedTransition
from .registry import REGISTRY, method, method_names, register
from .straight import StraightTransition
from .vector_field import VectorFieldTransition

__all__ = [
    "REGISTRY", "MethodEntry", "MethodOptions", "OptimizedTransition", "Outcome", "OutcomeKind", "StraightTransition",
    "TransitionMethod", "TransitionPlan", "TransitionRequest", "VectorFieldTransition", "method", "method_names",
    "register", "straight_plan",
]
