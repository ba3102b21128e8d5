"""The paper foil's state: everything needed to continue a run, as plain arrays.

``FoilState.to_dict`` gives numpy arrays, numbers and strings (np.savez-able; Blender stores them
on the foil object) and ``FoilState.from_dict`` reads them back, files saved by older versions
included (a field they lack takes its default). What a run derives from the state (trees,
incidence, the guard and its budgets) is not in it: each guard rebuilds its own work from the
state on demand (``iteration.Work`` and the guards' subclasses).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

# How the foil was moving, kept in FoilState.motion (saved as "motion_<name>") so that a resumed
# run takes the very steps an uninterrupted run takes: name -> dtype. Either guard keeps the
# implicit solve's last solution (the next solve's first guess) and LOCAL_COM's local centres with
# their age; the star guard also each vertex's last step and its reversal damping, the halvings
# its last move started with and needed, and its refused snaps and their wait. The general
# guard's point budgets and pair lists are not kept: a resumed run under it rebuilds them,
# keeping every promise, and its steps may differ from an uninterrupted run's.
MOTION = {
    "last_move": np.float64,
    "damping": np.float64,
    "accepted": np.int64,
    "started": np.int64,
    "solver_guess": np.float64,
    "local_centres": np.float64,
    "local_age": np.int64,
    "snap_refusals": np.int64,
    "snap_wait": np.int64,
}
MOTION_PREFIX = "motion_"
# Saved as 0-d arrays
SCALARS = ("iteration", "ramp", "n_points", "flat", "converged", "initial_vertices")


# eq=False: a state is compared by identity (its arrays have no single truth value), which also
# lets the run keep each state's work in a weak table beside it (run.work_for)
@dataclass(eq=False)
class FoilState:
    """Everything needed to continue a run, as plain arrays (normalised coordinates)."""

    vertices: np.ndarray  # V×3, normalised
    faces: np.ndarray  # F×3, outward
    fixed: np.ndarray  # V bool
    point_id: np.ndarray  # V int, cloud point (in the merged, normalised cloud) or -1
    rest: np.ndarray  # E rest lengths, aligned with mesh.edge_topology(faces)
    iteration: int
    ramp: float  # current pressure ramp fraction in [0, 1]
    centre: np.ndarray  # 3, normalisation: cloud = normalised * half + centre
    half: np.ndarray  # 3
    n_points: int  # size of the original cloud (a sanity check on resume)
    flat: bool = False
    converged: bool = False
    initial_vertices: int = 0
    test_vertices: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    warnings: list = field(default_factory=list)
    # name -> array, see MOTION
    motion: dict = field(default_factory=dict)

    def to_cloud(self, x: np.ndarray | None = None) -> np.ndarray:
        x = self.vertices if x is None else x
        return x * self.half + self.centre

    def warn(self, message: str) -> None:
        """Add a warning for the user, once."""
        if message not in self.warnings:
            self.warnings.append(message)

    def to_dict(self) -> dict:
        """Plain numpy arrays / numbers / strings (np.savez-able): a snapshot, the arrays copied
        (the run goes on changing its own in place)."""
        d = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        d = {k: np.array(v) if isinstance(v, np.ndarray) else v for k, v in d.items()}
        d["warnings"] = np.array(self.warnings, dtype=str)
        for name, value in d.pop("motion").items():
            d[MOTION_PREFIX + name] = np.array(value)
        for k in SCALARS:
            d[k] = np.asarray(d[k])
        return d

    @classmethod
    def from_dict(cls, d) -> FoilState:
        g = {k: np.asarray(d[k]) for k in d}
        return cls(
            vertices=g["vertices"].astype(np.float64),
            faces=g["faces"].astype(np.int64),
            fixed=g["fixed"].astype(bool),
            point_id=g["point_id"].astype(np.int64),
            rest=g["rest"].astype(np.float64),
            iteration=int(g["iteration"]),
            ramp=float(g["ramp"]),
            centre=g["centre"].astype(np.float64),
            half=g["half"].astype(np.float64),
            n_points=int(g["n_points"]),
            flat=bool(g.get("flat", False)),
            converged=bool(g.get("converged", False)),
            initial_vertices=int(g.get("initial_vertices", len(g["vertices"]))),
            test_vertices=g.get("test_vertices", np.zeros(0)).astype(np.int64),
            warnings=[str(w) for w in g.get("warnings", [])],
            motion={
                name: g[MOTION_PREFIX + name].astype(dtype)
                for name, dtype in MOTION.items()
                if MOTION_PREFIX + name in g
            },
        )


__all__ = ["MOTION", "MOTION_PREFIX", "FoilState"]
