"""Transitions between formations: one seam, registered methods.

``base`` holds what every method takes and returns (request, plan, typed outcome) and the
registration types; ``straight``, ``vector_field`` (with its ODE integrator in ``ode``),
``scp`` (sequential convex programming: Clarabel QPs) and ``optimized`` (the CasADi NLP, the only
CasADi importer, seeded by ``scp``) are the methods, the last two on the path basis of ``paths``;
``registry`` maps the spec's method names to them. ``template.py`` shows a new method.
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
from .scp import ScpTransition
from .straight import StraightTransition
from .vector_field import VectorFieldTransition

__all__ = [
    "REGISTRY", "MethodEntry", "MethodOptions", "OptimizedTransition", "Outcome", "OutcomeKind", "ScpTransition", "StraightTransition",
    "TransitionMethod", "TransitionPlan", "TransitionRequest", "VectorFieldTransition", "method", "method_names",
    "register", "straight_plan",
]
