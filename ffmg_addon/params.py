"""Declarative parameter specs shared by the core dataclasses and Blender's settings.

Each parameter is declared once, as a dataclass field whose metadata carries what
Blender needs to build a property (description, limits, unit). The core uses the
dataclasses directly; ``panels.settings`` turns the same fields into bpy properties,
so the two can never drift apart.
"""

from __future__ import annotations

import dataclasses
from typing import Any


def param(
    default: Any,
    description: str,
    *,
    name: str | None = None,
    min: float | None = None,
    max: float | None = None,
    soft_min: float | None = None,
    soft_max: float | None = None,
    subtype: str | None = None,
    unit: str | None = None,
    step: float | None = None,
    precision: int | None = None,
    items: tuple[tuple[str, str, str], ...] | None = None,
) -> Any:
    """A dataclass field carrying the metadata a Blender property needs."""
    meta = {
        "description": description,
        "name": name,
        "min": min,
        "max": max,
        "soft_min": soft_min,
        "soft_max": soft_max,
        "subtype": subtype,
        "unit": unit,
        "step": step,
        "precision": precision,
        "items": items,
    }
    return dataclasses.field(default=default, metadata={k: v for k, v in meta.items() if v is not None})


def spec(cls) -> list[tuple[str, Any, dict]]:
    """(name, default, metadata) for every field of a parameter dataclass."""
    return [(f.name, f.default, dict(f.metadata)) for f in dataclasses.fields(cls)]


def validate(obj) -> list[str]:
    """Messages for every field outside its hard limits or not finite; empty if valid."""
    import math

    problems = []
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        meta = f.metadata
        if isinstance(value, bool) or isinstance(value, str):
            if "items" in meta and value not in [i[0] for i in meta["items"]]:
                problems.append(f"{f.name} must be one of {[i[0] for i in meta['items']]}, got {value!r}")
            continue
        if isinstance(value, (int, float)):
            if not math.isfinite(value):
                problems.append(f"{f.name} must be finite, got {value!r}")
                continue
            if "min" in meta and value < meta["min"]:
                problems.append(f"{f.name} must be at least {meta['min']}, got {value!r}")
            if "max" in meta and value > meta["max"]:
                problems.append(f"{f.name} must be at most {meta['max']}, got {value!r}")
    return problems
