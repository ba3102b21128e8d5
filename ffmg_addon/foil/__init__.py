"""FFMG, the flexible foil: parameters and the wrap itself (bpy-free)."""

from .params import PRESSURE_MODES, FoilParams

__all__ = ["FoilParams", "PRESSURE_MODES"]
