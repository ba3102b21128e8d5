"""FFMG, the flexible foil: parameters and the wrap itself (bpy-free).

``wrap(points, params)`` runs everything; ``start`` / ``step`` with a ``FoilState`` let a caller
(Blender's modal operator) drive the run iteration by iteration and resume it after a reload;
``start(points, params, initial=(vertices, faces))`` starts from a closed mesh of the caller's
and ``continue_from(state, points, vertices, faces)`` goes on from an edited foil (``edited``).

``FoilParams.membrane`` chooses the model ``wrap`` runs: ``'EDGE_SPRINGS'``, the paper's
(``start`` / ``step`` drive it; ``simulate`` lists its modules), or ``'TENSION'``, a soap film
remeshed as it moves (``tension``: its own ``start`` / ``iterate``; see its docstring and the
README).
"""

from .edited import MeshCheck, MeshRefused, check_mesh
from .initial import continue_from, start
from .membranes import wrap
from .mesh import FoilError
from .params import MEMBRANES, PRESSURE_MODES, FoilParams, tension_params
from .run import FoilResult, initial_stats, step
from .state import FoilState

__all__ = [
    "FoilError",
    "FoilParams",
    "FoilResult",
    "FoilState",
    "MEMBRANES",
    "MeshCheck",
    "MeshRefused",
    "PRESSURE_MODES",
    "check_mesh",
    "continue_from",
    "initial_stats",
    "start",
    "step",
    "tension_params",
    "wrap",
]
