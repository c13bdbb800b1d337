"""The spec reference (``docs/spec-reference.md``), generated from the spec's pydantic models and
the registries, so it cannot drift from what ``vrbopt validate`` accepts: a test compares the
file with :func:`spec_reference`. Regenerate with ``python -m vrbopt.specdoc > docs/spec-reference.md``.
"""

from __future__ import annotations

import re
import types
import typing
from typing import Any

from pydantic import BaseModel

from .spec import MAX_KEYFRAMES, MAX_SPEC_BYTES, MAX_STEPS, MAX_VEHICLES, show_model
from .transitions.registry import REGISTRY
from .vehicle import LAYOUTS, PRESETS

_BOUNDS = {"gt": ">", "ge": ">=", "lt": "<", "le": "<=", "min_length": "length >=", "max_length": "length <=",
           "pattern": "matches"}


def _constraints(metadata: list) -> list[str]:
    out = []
    for m in metadata:
        for attr, word in _BOUNDS.items():
            value = getattr(m, attr, None)
            if value is not None:
                unit = ""
                out.append(f"{word} `{value}`{unit}" if attr == "pattern" else f"{word} {value:g}{unit}"
                           if isinstance(value, float) else f"{word} {value}{unit}")
    return out


def _type(tp: Any) -> tuple[str, list[str]]:
    """A readable type and its constraints (from ``Annotated`` metadata, unions flattened)."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        base, *meta = typing.get_args(tp)
        name, cons = _type(base)
        for m in meta:  # FieldInfo or annotated_types
            cons += _constraints(list(getattr(m, "metadata", [m])))
        return name, cons
    if origin in (typing.Union, types.UnionType):
        parts = [_type(a) for a in typing.get_args(tp)]
        names = [p[0] for p in parts if p[0] != "null"]
        nullable = len(names) < len(parts)
        cons = [c for p in parts for c in p[1]]
        return " or ".join(names) + (" or null" if nullable else ""), cons
    if origin is typing.Literal:
        return " or ".join(f"`{a}`" for a in typing.get_args(tp)), []
    if origin is list:
        (item,) = typing.get_args(tp)
        name, cons = _type(item)
        return f"list of {name}", [c if c.startswith("each ") else f"each {c}" for c in cons]
    if origin is dict:
        key, value = typing.get_args(tp)
        return f"mapping of names to {_type(value)[0]}", []
    if tp is type(None):
        return "null", []
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return f"[{tp.__name__}](#{tp.__name__.lower()})", []
    return {float: "number", int: "integer", str: "string", bool: "`true` or `false`"}.get(tp, str(tp)), []


def _models(model: type[BaseModel], seen: dict[str, type[BaseModel]]) -> None:
    """Every model reachable from ``model``, in order of first use."""
    if model.__name__ in seen:
        return
    seen[model.__name__] = model
    for f in model.model_fields.values():
        for tp in _walk(f.annotation):
            if isinstance(tp, type) and issubclass(tp, BaseModel):
                _models(tp, seen)


def _walk(tp: Any):
    yield tp
    for a in typing.get_args(tp):
        yield from _walk(a)


def _table(model: type[BaseModel]) -> list[str]:
    if not model.model_fields:
        return ["(no keys)"]
    rows = ["| key | type | default | constraints |", "| --- | --- | --- | --- |"]
    for name, f in model.model_fields.items():
        tp, cons = _type(f.annotation)
        cons += _constraints(list(f.metadata))
        default = "required" if f.is_required() else (
            "(see its block)" if isinstance(f.default, BaseModel) else f"`{_yaml(f.default)}`")
        rows.append(f"| `{name}` | {tp} | {default} | {'; '.join(dict.fromkeys(cons)) or ''} |")
    return rows


def _yaml(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


def _doc(model: type[BaseModel]) -> str:
    text = (model.__doc__ or "").strip()
    return "" if text.startswith(("Usage docs", "!!!")) or "pydantic" in text.lower() else re.sub(r"\s+", " ", text)


def spec_reference() -> str:
    """The reference page as Markdown."""
    seen: dict[str, type[BaseModel]] = {}
    top = show_model()
    _models(top, seen)
    out = ["# Show spec reference", "",
           "Generated from the spec's models by `python -m vrbopt.specdoc` (a test keeps it equal to them):",
           "every key a spec may hold, its type, default and range. Units are in the key's suffix (`_m`,",
           "`_s`, `_deg`, `_hz`, ...); angles are degrees in the spec and radians inside. Unknown keys are",
           "refused; booleans are only `true` and `false`. Prose and examples: [spec.md](spec.md).", "",
           f"Caps: a spec file of at most {MAX_SPEC_BYTES // 1_000_000} MB; at most {MAX_VEHICLES} vehicles, "
           f"{MAX_KEYFRAMES} keyframes and {MAX_STEPS} sequence steps.", "",
           "Registered names: vehicle presets " + ", ".join(f"`{p}`" for p in PRESETS)
           + "; rotor layouts " + ", ".join(f"`{x}`" for x in LAYOUTS)
           + "; transition methods " + ", ".join(f"`{m}`" for m in REGISTRY) + ".", ""]
    for name, model in seen.items():
        title = "ShowSpec (the top level)" if model is top else name
        out += [f"## {title}" if model is not top else "## ShowSpec", ""]
        if model is top:
            out += ["The top level of a spec file.", ""]
        elif doc := _doc(model):
            out += [doc, ""]
        out += _table(model) + [""]
        del title
    out += ["## Transition methods", ""]
    out += [f"- `{e.name}`: {e.summary} (options: [{e.options.__name__}](#{e.options.__name__.lower()}))"
            for e in REGISTRY.values()]
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    print(spec_reference(), end="")
