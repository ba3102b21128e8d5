"""FFMG, the flexible foil: parameters and the wrap itself (bpy-free).

``wrap(points, params)`` runs everything; ``start`` / ``step`` with a ``FoilState`` let a caller
(Blender's modal operator) drive the run iteration by iteration and resume it after a reload;
``start(points, params, initial=(vertices, faces))`` starts from a closed mesh of the caller's
and ``continue_from(state, points, vertices, faces)`` goes on from an edited foil (``edited``).

``tension`` (``from ffmg_addon.foil import tension``) is a second membrane model, a soap film
remeshed as it moves; Python only for now (see its docstring and the README).
"""

from .edited import MeshCheck, MeshRefused, check_mesh
from .mesh import FoilError
from .params import PRESSURE_MODES, FoilParams
from .simulate import FoilResult, FoilState, continue_from, initial_stats, start, step, wrap

__all__ = [
    "FoilError",
    "FoilParams",
    "FoilResult",
    "FoilState",
    "MeshCheck",
    "MeshRefused",
    "PRESSURE_MODES",
    "check_mesh",
    "continue_from",
    "initial_stats",
    "start",
    "step",
    "wrap",
]
