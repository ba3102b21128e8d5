"""``scene.ffmg``: every FFMG and ray parameter as a Blender property.

The properties are generated from the core's parameter dataclasses (``FoilParams``,
``RayParams``), so names, defaults, limits and descriptions are defined in one place.
"""

from __future__ import annotations

import dataclasses

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from ..ffmg_addon.foil.params import FoilParams
from ..ffmg_addon.optics.params import RayParams

PARAM_CLASSES = (FoilParams, RayParams)

_PASSTHROUGH = ("min", "max", "soft_min", "soft_max", "subtype", "unit", "step", "precision")


def _label(name: str) -> str:
    return name.replace("_", " ").title()


def _property(name, default, meta):
    """A bpy property for one dataclass field."""
    kwargs = {"name": meta.get("name") or _label(name), "description": meta["description"]}
    if "items" in meta:
        return EnumProperty(items=list(meta["items"]), default=default, **kwargs)
    if isinstance(default, bool):
        return BoolProperty(default=default, **kwargs)
    if isinstance(default, str):
        return StringProperty(default=default, **kwargs)
    extra = {k: meta[k] for k in _PASSTHROUGH if k in meta}
    if isinstance(default, int):
        extra.pop("precision", None)
        extra.pop("unit", None)
        return IntProperty(default=default, **{k: int(v) if k != "subtype" else v for k, v in extra.items()}, **kwargs)
    if isinstance(default, float):
        if "step" in extra:
            extra["step"] = float(extra["step"])
        return FloatProperty(default=default, **extra, **kwargs)
    raise TypeError(f"No Blender property for {name!r} of type {type(default).__name__}")


def _annotations():
    out = {}
    for cls in PARAM_CLASSES:
        for f in dataclasses.fields(cls):
            out[f.name] = _property(f.name, f.default, dict(f.metadata))
    return out


def params_from_settings(settings, cls):
    """An instance of a core parameter dataclass filled from ``scene.ffmg``."""
    return cls(**{f.name: getattr(settings, f.name) for f in dataclasses.fields(cls)})


FFMG_SceneSettings = type(
    "FFMG_SceneSettings",
    (bpy.types.PropertyGroup,),
    {
        "__annotations__": _annotations(),
        "__doc__": "FFMG settings: the paper's foil parameters and the ray-tracing parameters",
        "__module__": __name__,
    },
)


def foil_params(scene) -> FoilParams:
    return params_from_settings(scene.ffmg, FoilParams)


def ray_params(scene) -> RayParams:
    return params_from_settings(scene.ffmg, RayParams)


def reset_to_defaults(settings, cls=None) -> None:
    """Put the fields of ``cls`` (default: all) back to the paper's values."""
    for c in (cls,) if cls else PARAM_CLASSES:
        for f in dataclasses.fields(c):
            setattr(settings, f.name, f.default)


_classes = (FFMG_SceneSettings,)


def register():
    for cls in _classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.ffmg = PointerProperty(type=FFMG_SceneSettings, name="FFMG", description="FFMG settings")


def unregister():
    del bpy.types.Scene.ffmg
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
