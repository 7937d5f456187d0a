"""The scene-spec reference page, generated from the pydantic model.

`python -m sim.spec_docs > docs/scene-spec.md` regenerates it; a test fails when the
committed page and the model disagree, so the two cannot drift apart.
"""

from __future__ import annotations

import math
import types
import typing
from typing import Any, Literal, get_args, get_origin

from annotated_types import Ge, Gt, Le, Lt
from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from . import spec as spec_module
from .units import QuantityKind

HEADER = """# Scene spec reference

Generated from `sim/spec.py` by `python -m sim.spec_docs`; do not edit by hand.

A scene is a TOML file in `scenes/`. Every quantity is a string with a unit
(`"15 mm"`, `"20 mm/s"`, `"5 deg"`, `"30 Hz"`); a bare number where a unit is due is an
error, as are unknown keys, wrong types and impossible values. Errors name the file and
the field path, e.g. `scenes/x.toml: pipe.segments[1].radius: expected a length with a
unit such as '15 mm', got 60`. Values are stored in SI (metres, radians, seconds).
"""


def _strip(annotation: Any) -> tuple[Any, bool]:
    """(inner annotation, optional?) for `X | None`."""
    args = get_args(annotation)
    if get_origin(annotation) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return (rest[0] if len(rest) == 1 else typing.Union[tuple(rest)]), True  # noqa: UP007
    return annotation, False


def _models_in(annotation: Any) -> list[type[BaseModel]]:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for a in get_args(annotation) for m in _models_in(a)]


def type_name(annotation: Any) -> str:
    annotation, optional = _strip(annotation)
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is typing.Annotated:
        kinds = [a for a in args[1:] if isinstance(a, QuantityKind)]
        text = f'{kinds[0].kind} (e.g. `"{kinds[0].example}"`)' if kinds else type_name(args[0])
    elif origin is Literal:
        text = " \\| ".join(f'`"{a}"`' for a in args)
    elif origin in (list, tuple):
        inner = ", ".join(type_name(a) for a in args if a is not Ellipsis)
        text = f"list of {inner}" if origin is list or Ellipsis in args else f"[{inner}]"
    elif origin in (typing.Union, types.UnionType):
        text = " or ".join(type_name(a) for a in args)
    elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
        text = f"[{annotation.__name__}](#{annotation.__name__.lower()})"
    elif isinstance(annotation, type):
        text = {"int": "integer", "float": "number", "str": "string", "bool": "boolean"}.get(
            annotation.__name__, annotation.__name__
        )
    else:
        text = str(annotation)
    return text + (" (optional)" if optional else "")


# How defaults and limits are shown: in the units people write specs in.
DISPLAY = {
    "length": ("mm", 1e3),
    "angle": ("deg", 180 / math.pi),
    "time": ("s", 1.0),
    "frequency": ("Hz", 1.0),
    "speed": ("mm/s", 1e3),
    "intensity": ("W/sr", 1.0),
    "radiance": ("W/m^2/sr", 1.0),
    "resolution": ("px/mm", 1e-3),
    "power": ("mW", 1e3),
}


def _kind_of_field(field) -> str | None:
    # Pydantic moves a plain field's Annotated metadata onto the field itself.
    for m in field.metadata:
        if isinstance(m, QuantityKind):
            return m.kind
    return _kind(field.annotation)


def _field_type(field) -> str:
    kind = next((m for m in field.metadata if isinstance(m, QuantityKind)), None)
    if kind is not None:
        return f'{kind.kind} (e.g. `"{kind.example}"`)'
    return type_name(field.annotation)


def _kind(annotation: Any) -> str | None:
    annotation, _ = _strip(annotation)
    if get_origin(annotation) is typing.Annotated:
        for a in get_args(annotation)[1:]:
            if isinstance(a, QuantityKind):
                return a.kind
    return None


def _show(value: Any, kind: str | None) -> str:
    if kind is not None and isinstance(value, int | float):
        unit, scale = DISPLAY[kind]
        return f'`"{value * scale:.6g} {unit}"`'
    if isinstance(value, float):
        return f"`{value:g}`"
    return f"`{value}`"


def _bounds(field) -> str:
    kind = _kind_of_field(field)
    parts = []
    for m in field.metadata:
        for cls, attr, sym in ((Gt, "gt", ">"), (Ge, "ge", "≥"), (Lt, "lt", "<"), (Le, "le", "≤")):
            if isinstance(m, cls):
                parts.append(f"{sym} {_show(getattr(m, attr), kind)}")
    return ", ".join(parts)


def _default(field) -> str:
    if field.default is PydanticUndefined and field.default_factory is None:
        return "required"
    if field.default_factory is list:
        return "empty"
    if field.default_factory is not None:
        return "its defaults"
    if field.default is None:
        return "none"
    return _show(field.default, _kind_of_field(field))


def model_section(model: type[BaseModel], path: str) -> tuple[list[str], list[tuple]]:
    lines = [f"## {model.__name__}", "", f"`{path}` — {(model.__doc__ or '').strip()}", ""]
    lines += ["| field | type | default | limits | meaning |", "|---|---|---|---|---|"]
    nested = []
    for name, field in model.model_fields.items():
        lines.append(
            f"| `{name}` | {_field_type(field)} | {_default(field)} | {_bounds(field)} "
            f"| {field.description or ''} |"
        )
        for sub in _models_in(_strip(field.annotation)[0]):
            list_like = get_origin(_strip(field.annotation)[0]) is list
            nested.append((sub, f"{path}.{name}" + ("[]" if list_like else "")))
    return lines + [""], nested


def reference() -> str:
    out = [HEADER]
    queue = [(spec_module.Spec, "(top level)")]
    seen = set()
    while queue:
        model, path = queue.pop(0)
        if model in seen:
            continue
        seen.add(model)
        lines, nested = model_section(model, path.removeprefix("(top level)."))
        out += lines
        queue += nested
    return "\n".join(out).rstrip() + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(reference(), end="")
