"""Transition methods by the names a spec uses: one registration per method.

A method registers a :class:`MethodEntry`: its name, the pydantic model of its options (the spec's
``transitions.NAME`` block, whose defaults are the method's), a function that builds the method
from the validated options of every method (a method may use another's, as ``optimized`` seeds
from ``vector_field``), and a one-line summary. The spec's validation (``sequence[k].method``,
``transitions.default_method``, the ``transitions`` blocks), the command line's ``--methods`` and
the generated spec reference all read this registry, so a new method is one new module and one
``register`` line (see ``docs/extending.md`` and ``transitions/template.py``).
"""

from __future__ import annotations

from typing import Any

from ..errors import SpecError
from . import optimized, scp, straight, vector_field
from .base import MethodEntry, MethodOptions, TransitionMethod

__all__ = ["DEFAULT_METHOD", "REGISTRY", "MethodEntry", "MethodOptions", "method", "method_names", "register"]


#: The method a transition flies when neither it nor ``transitions.default_method`` names one.
DEFAULT_METHOD = "scp"
#: Name -> entry, in registration order (the order the command line and the docs list them).
REGISTRY: dict[str, MethodEntry] = {}
#: Bumped at every registration (the spec's models are rebuilt when it changes).
VERSION = [0]


def register(entry: MethodEntry) -> MethodEntry:
    """Add (or replace) a method; returns the entry."""
    REGISTRY[entry.name] = entry
    VERSION[0] += 1
    return entry


def method_names() -> tuple[str, ...]:
    return tuple(REGISTRY)


def method(name: str, options: dict[str, dict[str, Any]] | None = None) -> TransitionMethod:
    """A transition method by name, built from every method's options (a spec's validated
    ``transitions`` blocks; each method's defaults where missing)."""
    if name not in REGISTRY:
        raise SpecError(f"unknown transition method {name!r} (choose from {', '.join(REGISTRY)})")
    given = options or {}
    full = {n: given.get(n, e.options().model_dump()) for n, e in REGISTRY.items()}
    return REGISTRY[name].build(full)


# the built-in methods, one line each (a new method: its module and one line here)
register(straight.ENTRY)
register(vector_field.ENTRY)
register(optimized.ENTRY)
register(scp.ENTRY)
