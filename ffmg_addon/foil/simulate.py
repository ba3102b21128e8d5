"""The paper's foil (membrane 'EDGE_SPRINGS'), under the names it has always had.

The run is split by concern; this module gathers its public names:

- ``state``: ``FoilState``, the plain saveable state (``to_dict`` / ``from_dict``);
- ``initial``: ``start`` (Steps 1–2: the refined hull, or a closed mesh of the caller's) and
  ``continue_from`` (a stored run on an edited foil);
- ``run``: ``step`` (Steps 3–4, guarded), ``initial_stats``, ``wrap`` and ``FoilResult``;
- ``iteration``: what both guards share in an iteration (the proposed move, the statistics);
- ``star_guard`` and ``general_guard``: an iteration under each guard, with its own work.
"""

from .initial import continue_from, start
from .mesh import FoilError
from .run import FoilResult, initial_stats, step, work_for, work_of, wrap
from .state import MOTION, MOTION_PREFIX, FoilState

__all__ = [
    "MOTION",
    "MOTION_PREFIX",
    "FoilError",
    "FoilResult",
    "FoilState",
    "continue_from",
    "initial_stats",
    "start",
    "step",
    "work_for",
    "work_of",
    "wrap",
]
