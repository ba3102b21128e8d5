"""What a foil remembers, on its object: the core's state, the cloud it wraps, and its history.

Everything is an ID property group (saved with the .blend): numpy arrays are written through the
buffer protocol (float64 kept exact, integers and booleans as int32), so storing and loading a
40,000-vertex state takes about a millisecond. The group's name starts with an underscore, which
keeps it out of the Custom Properties panel.

Layout of ``obj["_ffmg"]``:

* ``state``: ``FoilState.to_dict()`` (normalised, float64), arrays flattened, shapes in ``shapes``;
* ``cloud``: the cloud's world-space points the run started on (N×3, float64), so a step after
  a reload continues on exactly the same points;
* ``history``: per-iteration scalars (``volume``, ``area``, …), one value per iteration 0..K;
* ``tests``: the test-point records in long form: ``iteration``, ``vertex`` and per component
  ``pressure``, ``elastic``, ``total``, ``displacement`` (rows × 3);
* ``births``: for the vertices the core added during the contraction (after the refined hull's
  ``v0``), their parent edge (``parents``, B×2) and the iteration that added them (``born``);
* ``frame_start``: the frame of iteration 0.

A tension foil (``membrane`` = ``"TENSION"`` in the group) stores ``TensionRecord``'s layout
instead: its last iteration's mesh in the normalised cloud (float64, so a step goes on from the
exact state, not from Blender's float32 copy), the iteration, whether it converged and its
warnings, beside the same ``cloud``, ``history`` and ``frame_start``; its iterations' meshes are
Blender data (``iterations``). ``FoilRecord.load`` returns whichever the foil holds.
"""

from __future__ import annotations

import numpy as np

from ..ffmg_addon.foil import FoilState

KEY = "_ffmg"
CLOUD_KEY = "ffmg_cloud"  # the cloud object (an ID pointer property, visible to the user)
HISTORY_FIELDS = (
    "volume",
    "area",
    "min_angle",
    "max_point_distance",
    "mean_nn_distance",
    "max_displacement",
    "n_fixed",
    "n_vertices",
    "n_faces",
    "ramp",
    "dt",
    "omega_max",
)
TEST_FIELDS = ("pressure", "elastic", "total", "displacement")


def _put(group: dict, shapes: dict, name: str, value) -> None:
    if isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value):
        group[name] = "\n".join(value)
        shapes[name] = [-1]  # a list of strings
        return
    a = np.asarray(value)
    if a.dtype.kind in "US":
        group[name] = "\n".join(str(v) for v in a.ravel())
        shapes[name] = [-1]
        return
    if a.ndim == 0:
        group[name] = a.item()
        return
    shapes[name] = list(a.shape) if a.shape else [0]
    if a.dtype.kind == "f":
        group[name] = np.ascontiguousarray(a, dtype=np.float64).ravel() if a.size else []
    else:
        group[name] = np.ascontiguousarray(a, dtype=np.int32).ravel() if a.size else []


def _get(group, shapes, name):
    value = group[name]
    shape = list(shapes[name]) if name in shapes else None
    if shape == [-1]:
        return [s for s in str(value).split("\n") if s]
    if shape is None:
        return value
    if len(value) == 0:
        return np.zeros(shape)
    typecode = getattr(value, "typecode", "d")
    dtype = np.float64 if typecode == "d" else np.float32 if typecode == "f" else np.int32
    return np.frombuffer(memoryview(value), dtype=dtype).copy().reshape(shape)


def _write_group(arrays: dict) -> dict:
    group, shapes = {}, {}
    for name, value in arrays.items():
        _put(group, shapes, name, value)
    group["shapes"] = shapes
    return group


def _read_group(group) -> dict:
    shapes = {k: list(v) for k, v in group["shapes"].items()} if "shapes" in group else {}
    return {name: _get(group, shapes, name) for name in group.keys() if name != "shapes"}


class FoilRecord:
    """The foil's stored run: state, cloud, history and test-point records."""

    def __init__(self, state: FoilState, cloud: np.ndarray, history: dict, tests: dict, frame_start: int, births=None):
        self.state = state
        self.births = births if births is not None else empty_births()
        self.cloud = cloud
        self.history = history
        self.tests = tests
        self.frame_start = frame_start

    @property
    def iterations(self) -> int:
        return self.state.iteration

    def save(self, obj) -> None:
        obj[KEY] = {
            "state": _write_group(self.state.to_dict()),
            "cloud": _write_group({"points": self.cloud}),
            "history": _write_group(self.history),
            "tests": _write_group(self.tests),
            "births": _write_group(self.births),
            "frame_start": int(self.frame_start),
        }

    membrane = "EDGE_SPRINGS"

    @classmethod
    def load(cls, obj) -> FoilRecord | TensionRecord | None:
        data = obj.get(KEY) if obj is not None else None
        if data is None:
            return None
        if data.get("membrane") == "TENSION":
            return TensionRecord.load(obj)
        state = FoilState.from_dict(_read_group(data["state"]))
        cloud = _read_group(data["cloud"])["points"].astype(np.float64)
        history = {k: np.asarray(v, dtype=np.float64) for k, v in _read_group(data["history"]).items()}
        tests = _read_group(data["tests"])
        births = _read_group(data["births"]) if "births" in data else empty_births()
        births = {
            "parents": np.asarray(births["parents"], dtype=np.int64).reshape(-1, 2),
            "born": np.asarray(births["born"], dtype=np.int64).reshape(-1),
        }
        return cls(state, cloud, history, tests, int(data["frame_start"]), births)


def is_foil(obj) -> bool:
    return obj is not None and obj.type == "MESH" and KEY in obj


def empty_births() -> dict:
    return {"parents": np.zeros((0, 2), dtype=np.int64), "born": np.zeros(0, dtype=np.int64)}


def empty_tests() -> dict:
    out = {"iteration": np.zeros(0, dtype=np.int32), "vertex": np.zeros(0, dtype=np.int32)}
    for name in TEST_FIELDS:
        out[name] = np.zeros((0, 3))
    return out


# The history of a tension foil: what its iterations report (no snapped vertices, no time step).
TENSION_HISTORY_FIELDS = (
    "volume",
    "area",
    "min_angle",
    "max_point_distance",
    "mean_nn_distance",
    "max_displacement",
    "n_vertices",
    "n_faces",
    "ramp",
)


class TensionStored:
    """What a stored tension foil's run needs to go on: its last mesh (normalised cloud, as the
    core's ``TensionState`` holds it), iteration, convergence and warnings."""

    def __init__(self, vertices, faces, centre, half, iteration: int, converged: bool, warnings):
        self.vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
        self.faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self.centre = np.asarray(centre, dtype=np.float64)
        self.half = np.asarray(half, dtype=np.float64)
        self.iteration = int(iteration)
        self.converged = bool(converged)
        self.warnings = list(warnings)

    @classmethod
    def of(cls, state) -> TensionStored:
        return cls(
            state.vertices, state.faces, state.centre, state.half, state.iteration, state.converged, state.warnings
        )

    def to_cloud(self) -> np.ndarray:
        return self.vertices * self.half + self.centre


class TensionRecord:
    """A tension foil's stored run (see the module's docstring)."""

    membrane = "TENSION"

    def __init__(self, state: TensionStored, cloud: np.ndarray, history: dict, frame_start: int):
        self.state = state
        self.cloud = cloud
        self.history = history
        self.frame_start = frame_start
        self.tests = empty_tests()  # the tension foil records no test points
        self.births = empty_births()

    @property
    def iterations(self) -> int:
        return self.state.iteration

    def save(self, obj) -> None:
        s = self.state
        obj[KEY] = {
            "membrane": "TENSION",
            "state": _write_group(
                {
                    "vertices": s.vertices,
                    "faces": s.faces,
                    "centre": s.centre,
                    "half": s.half,
                    "iteration": s.iteration,
                    "converged": int(s.converged),
                    "warnings": list(s.warnings),
                }
            ),
            "cloud": _write_group({"points": self.cloud}),
            "history": _write_group(self.history),
            "frame_start": int(self.frame_start),
        }

    @classmethod
    def load(cls, obj) -> TensionRecord:
        data = obj[KEY]
        d = _read_group(data["state"])
        state = TensionStored(
            d["vertices"],
            d["faces"],
            d["centre"],
            d["half"],
            int(d["iteration"]),
            bool(d["converged"]),
            d.get("warnings", []),
        )
        cloud = _read_group(data["cloud"])["points"].astype(np.float64)
        history = {k: np.asarray(v, dtype=np.float64) for k, v in _read_group(data["history"]).items()}
        return cls(state, cloud, history, int(data["frame_start"]))
