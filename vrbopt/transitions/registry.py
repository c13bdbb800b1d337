"""Transition methods by the names a spec uses (the only module that imports every method)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ..errors import SpecError
from .base import TransitionMethod
from .optimized import OptimizedTransition
from .straight import StraightTransition
from .vector_field import VectorFieldTransition

#: Method name -> constructor taking the method's options (the spec's ``transitions.NAME`` keys).
METHODS: dict[str, Callable[..., Any]] = {  # each returns a TransitionMethod
    "straight": StraightTransition,
    "vector_field": VectorFieldTransition,
    "optimized": OptimizedTransition,
}
METHOD_NAMES = tuple(METHODS)


def method(name: str, options: dict | None = None) -> TransitionMethod:
    """A transition method by name, with its options."""
    if name not in METHODS:
        raise SpecError(f"unknown transition method {name!r} (choose from {', '.join(METHODS)})")
    return METHODS[name](**(options or {}))
