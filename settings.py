"""The scene's settings, beneath both the panels that draw them and the operators that read them.

``scene.ffmg``: every FFMG, ray and wave parameter as a Blender property, generated from the core's
parameter dataclasses (``FoilParams``, ``RayParams``, ``WaveParams``), so names, defaults, limits and
descriptions are defined in one place; beside them ``start_object``, the mesh Run Foil starts
from (``SCENE_ONLY``). ``scene.ffmg_sources``: the off-axis light sources.
"""

from __future__ import annotations

import dataclasses

import bpy
import numpy as np
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from .ffmg_addon.foil.params import FoilParams
from .ffmg_addon.optics.errors import OpticsError
from .ffmg_addon.optics.params import RayParams, WaveParams
from .ffmg_addon.optics.sources import Source

PARAM_CLASSES = (FoilParams, RayParams, WaveParams)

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


def _object_pointer(**kwargs) -> PointerProperty:
    """An Object PointerProperty; its ``poll`` (which objects the picker lists) only from Blender
    4.3: the bpy 4.2 module crashes at interpreter exit with a registered pointer poll (measured:
    ``import bpy, ffmg; ffmg.register()`` then exit, a segmentation fault). The operators check
    the object's type themselves, so 4.2 only lists every object in the picker."""
    if bpy.app.version < (4, 3, 0):
        kwargs.pop("poll", None)
    return PointerProperty(type=bpy.types.Object, **kwargs)


def _is_sun(self, obj) -> bool:
    return obj.type == "LIGHT" and obj.data.type == "SUN"


def _annotations():
    out = {}
    for cls in PARAM_CLASSES:
        for f in dataclasses.fields(cls):
            out[f.name] = _property(f.name, f.default, dict(f.metadata))
    out["source_object"] = _object_pointer(
        poll=_is_sun,
        name="Sun Lamp",
        description="A Sun lamp as the light: its beam (along the lamp's local −Z) is fixed in the world, so moving "
        "the mirror does not move the light, and its Angle spreads the rays over the sun's disc. Empty: the beam "
        "runs along the mirror's local −Z",
    )
    return out


def params_from_settings(settings, cls):
    """An instance of a core parameter dataclass filled from ``scene.ffmg``."""
    return cls(**{f.name: getattr(settings, f.name) for f in dataclasses.fields(cls)})


def _is_mesh(_settings, obj) -> bool:
    return obj.type == "MESH"


# Settings that are not the core's parameters: Blender data the operators read.
SCENE_ONLY = {
    "start_object": _object_pointer(
        name="Start From",
        poll=_is_mesh,
        description="A closed mesh around the cloud (a sphere, a shrinkwrapped hull, an earlier foil) for Run "
        "Foil to start from instead of the convex hull, as it is evaluated (modifiers applied), in world space; "
        "it must enclose every point and be a closed, self-intersection-free surface. Empty: the convex hull",
    ),
}


FFMG_SceneSettings = type(
    "FFMG_SceneSettings",
    (bpy.types.PropertyGroup,),
    {
        "__annotations__": {**_annotations(), **SCENE_ONLY},
        "__doc__": "FFMG settings: the paper's foil parameters, the ray-tracing and the wave-optics parameters",
        "__module__": __name__,
    },
)


def foil_params(scene) -> FoilParams:
    return params_from_settings(scene.ffmg, FoilParams)


def ray_params(scene) -> RayParams:
    return params_from_settings(scene.ffmg, RayParams)


def wave_params(scene) -> WaveParams:
    return params_from_settings(scene.ffmg, WaveParams)


def reset_to_defaults(settings, cls=None) -> None:
    """Put the fields of ``cls`` (default: all) back to the paper's values."""
    for c in (cls,) if cls else PARAM_CLASSES:
        for f in dataclasses.fields(c):
            setattr(settings, f.name, f.default)


class FFMG_PG_source(bpy.types.PropertyGroup):
    field_angle: FloatProperty(
        name="Field Angle",
        default=1.0,
        min=0.0,
        max=89.0,
        soft_max=30.0,
        description="Angle between the beam and the mirror's axis (degrees)",
    )
    azimuth: FloatProperty(
        name="Azimuth",
        default=0.0,
        min=-360.0,
        max=360.0,
        description="Direction of the tilt around the axis, counter-clockwise from the mirror's local +X (degrees)",
    )
    lamp: _object_pointer(
        poll=_is_sun,
        name="Lamp",
        description="A Sun lamp whose direction and angle this beam takes (fixed in the world); empty: the field "
        "angle and azimuth, in the mirror's frame",
    )
    ray_count: IntProperty(
        name="Rays",
        default=10000,
        min=1,
        max=50_000_000,
        soft_max=1_000_000,
        description="Rays in this beam",
    )


def lamp_source(obj, ray_count: int, replaces_axis: bool = False) -> Source:
    """The world-fixed beam of a Sun lamp: along its local −Z, spread over its ``angle``."""
    if obj.type != "LIGHT" or obj.data.type != "SUN":
        raise OpticsError(f"'{obj.name}' is not a Sun lamp: only a Sun lamp's light is collimated")
    m = np.array(obj.matrix_world, dtype=float)
    d = -m[:3, 2]
    n = float(np.linalg.norm(d))
    if not np.isfinite(n) or n == 0:
        raise OpticsError(f"The Sun lamp '{obj.name}' has no direction (a zero or non-finite scale)")
    angle = float(np.degrees(obj.data.angle))
    return Source(int(ray_count), angular_diameter=angle, world_direction=tuple(d / n), replaces_axis=replaces_axis)


def extra_sources(scene) -> list[Source]:
    """The scene's sources besides the default on-axis beam, as core Source objects: the Sun lamp
    ``scene.ffmg.source_object`` first (it replaces the on-axis beam), then the off-axis list
    (an entry with a lamp takes its direction and angle from the lamp)."""
    out = []
    lamp = getattr(scene.ffmg, "source_object", None)
    if lamp is not None:
        out.append(lamp_source(lamp, scene.ffmg.ray_count, replaces_axis=True))
    for s in getattr(scene, "ffmg_sources", None) or ():
        if getattr(s, "lamp", None) is not None:
            out.append(lamp_source(s.lamp, s.ray_count))
        else:
            out.append(Source(int(s.ray_count), float(s.field_angle), float(s.azimuth)))
    return out


_classes = (FFMG_SceneSettings, FFMG_PG_source)


def register():
    for cls in _classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.ffmg = PointerProperty(type=FFMG_SceneSettings, name="FFMG", description="FFMG settings")
    bpy.types.Scene.ffmg_sources = CollectionProperty(type=FFMG_PG_source, name="Off-Axis Sources")
    bpy.types.Scene.ffmg_source_index = IntProperty(name="Active Source", default=0, min=0)


def unregister():
    del bpy.types.Scene.ffmg_source_index
    del bpy.types.Scene.ffmg_sources
    del bpy.types.Scene.ffmg
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
