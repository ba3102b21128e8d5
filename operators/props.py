"""Operator properties that several operators share: builders for the common kinds, and mixins.

Blender collects property annotations through a class's bases, so the annotations of a
mixin such as ``SurfaceMixin`` become properties of every operator that inherits it. The
builders keep one definition of each kind of property (a length in scene units, a mirror's
radius of curvature, ...) while each operator keeps its own tooltip and limits; operators
use them as ``from . import props`` and ``aperture: props.aperture("tooltip")``.
"""

from __future__ import annotations

from bpy.props import EnumProperty, FloatProperty, IntProperty

from ..ffmg_addon.mirrors import MirrorSurface


def distance(name: str, description: str, default: float = 0.0, *, soft_max: float = 10.0, **kwargs):
    """A length in scene units: 0 or more unless ``min`` says otherwise."""
    kwargs.setdefault("min", 0.0)
    return FloatProperty(
        name=name,
        default=default,
        soft_max=soft_max,
        subtype="DISTANCE",
        unit="LENGTH",
        description=description,
        **kwargs,
    )


# -- a mirror's surface ------------------------------------------------------------------


def shape(items, description: str):
    return EnumProperty(name="Shape", items=items, default="SPHERICAL", description=description)


def radius_of_curvature(description: str, **kwargs):
    return distance("Radius R", description, 2.0, min=1e-6, soft_max=100.0, **kwargs)


def aperture(description: str, **kwargs):
    return distance("Aperture", description, 1.5, min=1e-6, soft_max=100.0, **kwargs)


def conic_constant(description: str):
    return FloatProperty(name="Conic k", default=0.0, soft_min=-5.0, soft_max=5.0, description=description)


def resolution(description: str, *, min: int, max: int, soft_max: int):
    return IntProperty(name="Resolution", default=32, min=min, max=max, soft_max=soft_max, description=description)


class SurfaceMixin:
    """An operator with ``shape``, ``radius_of_curvature``, ``aperture``, ``conic_constant``
    (and optionally ``length``) properties: the exact surface they describe."""

    def surface(self) -> MirrorSurface:
        return MirrorSurface(
            shape=self.shape,
            radius_of_curvature=self.radius_of_curvature,
            aperture=self.aperture,
            conic_constant=self.conic_constant,
            length=getattr(self, "length", 0.0),
        )


# -- the detector's operators ----------------------------------------------------------


def source(verb: str):
    """Which source's rays a detector operator uses (−1: all of them)."""
    return IntProperty(
        name="Source",
        default=-1,
        min=-1,
        description=f"{verb} only this source's rays (0 is the on-axis beam, 1… the off-axis sources); −1 uses all",
    )


class ObjectModeOperator:
    """Mixin: an operator that changes the file (undoable) and runs in Object Mode."""

    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"
