"""Run Foil and Step Foil with the tension membrane: the core's ``tension.start`` / ``iterate``
driven iteration by iteration, written to Blender by ``finish``.

``TensionRun`` has ``FoilRun``'s interface (``begin``, ``resume``, ``tick``, ``finish``,
``level``, ``summary``, ``iteration``, ``limit``, ``done``, ``state``), so the operators' modal
driving (``foil_run._FoilModal``: the timer, the progress, Esc keeping what was done) is the
same for both membranes. As there, nothing is written to the file before ``finish``: a refused
input leaves no trace.

The frames are ``iterations``' (one mesh per iteration, shown by Geometry Nodes); the foil's
own mesh is the last iteration. Step Foil goes on from the stored last state (float64) when the
foil's mesh is that state up to float32 rounding; when the user edited it, from the edit, once it
is checked against the three promises (``edited.require``, through ``tension.start``): a refused
edit changes nothing but the selection of the points outside. The edit replaces the last
iteration's frame, and the pressure ramp goes on from the stored iteration.
"""

from __future__ import annotations

import dataclasses
import time

import bpy
import numpy as np

from ..blender_io import foil_material, mesh_from_arrays, mesh_triangles, world_vertices
from ..ffmg_addon.foil import FoilError, MeshRefused, tension, tension_params
from ..ffmg_addon.foil.edited import differs
from ..ffmg_addon.geometry import is_consistently_oriented
from ..ffmg_addon.history import stitch_history
from ..ffmg_addon.params import validate as validate_params
from ..settings import foil_params
from . import frames, iterations
from .store import CLOUD_KEY, TENSION_HISTORY_FIELDS, FoilRecord, TensionRecord, TensionStored


def _check(params) -> None:
    problems = validate_params(params)
    if problems:
        raise FoilError("Invalid foil settings: " + "; ".join(problems))


class TensionRun:
    """One run of the tension foil, iteration by iteration (see the module's docstring)."""

    def __init__(self, state, work, points, params, frame_start, cloud_obj=None, record=None, edit=None):
        self.state = state
        self.work = work
        self.points = points
        self.params = params  # FoilParams (the iteration limit is deformation_max_iterations)
        self.tparams = tension_params(params)
        self.frame_start = int(frame_start)
        self.cloud_obj = cloud_obj
        self.record = record  # the stored run this continues, or None
        self.edit = edit  # the edited mesh (vertices, faces) that replaces the last frame, or None
        self.first = state.iteration
        self.meshes = []  # (vertices float32, faces int32) per iteration of this run, the first's included
        self.stats = []
        self.seconds = 0.0
        self.warned = list(record.state.warnings) if record is not None else []

    # -- construction
    @classmethod
    def begin(cls, scene, cloud_obj, params=None, test_vertices: str = ""):
        """A new run on the vertices of ``cloud_obj`` (world space). Raises FoilError/ValueError."""
        from .foil_run import FoilRun, _refused  # the cloud and start-mesh rules are the paper foil's

        if cloud_obj is None:
            raise FoilError("Select the point cloud to wrap: there is no active object")
        if cloud_obj.type != "MESH":
            raise FoilError(f"'{cloud_obj.name}' is a {cloud_obj.type.lower()}, not a mesh: the cloud must be a mesh")
        params = foil_params(scene) if params is None else params
        _check(params)
        _check(tension_params(params))
        if cloud_obj.mode == "EDIT":
            cloud_obj.update_from_editmode()
        points = world_vertices(cloud_obj)
        t0 = time.perf_counter()
        initial = FoilRun._start_mesh(scene, cloud_obj)
        try:
            state, work, _q = tension.start(points, tension_params(params), initial=initial)
        except MeshRefused as err:
            raise _refused(err, cloud_obj, len(points)) from None
        run = cls(state, work, points, params, scene.frame_start, cloud_obj=cloud_obj)
        run._collect(tension.initial_stats(state, work))
        run.seconds += time.perf_counter() - t0
        return run

    @classmethod
    def resume(cls, foil_obj, params, iterations_more: int):
        """``iterations_more`` more iterations on a stored tension foil with ``params`` (the
        current settings), from its mesh as it stands (see the module's docstring)."""
        from .foil_run import _refused

        record = FoilRecord.load(foil_obj) if foil_obj is not None else None
        if not isinstance(record, TensionRecord):
            raise FoilError("The active object is not a tension foil made by FFMG: run the foil first")
        if iterations_more < 1:
            raise ValueError("Step at least one iteration")
        k = record.state.iteration
        if not iterations.is_remeshed(foil_obj) or iterations.count(foil_obj) != k + 1:
            have = iterations.count(foil_obj) if iterations.is_remeshed(foil_obj) else 0
            raise FoilError(
                f"The foil's iterations were changed: it has {have} iteration meshes for its {k + 1} iterations, "
                "so there is no last iteration to go on from (run the foil again, or make this mesh the start object)"
            )
        # "Advance by N": the limit becomes the current iteration + N, and a converged foil may
        # move again (the settings may have changed)
        params = dataclasses.replace(params, deformation_max_iterations=k + iterations_more)
        _check(params)
        tp = tension_params(params)
        _check(tp)
        vertices, faces = mesh_triangles(foil_obj)
        stored = record.state
        edit = None
        edited = differs(stored.to_cloud(), stored.faces, vertices, faces)
        if edited:
            if not is_consistently_oriented(faces):  # a face the edit flipped: wind them all outward
                vertices, faces = mesh_triangles(foil_obj, recalc_normals=True)
            initial = (vertices, faces)
        else:
            initial = (stored.to_cloud(), stored.faces)  # exact, not Blender's float32 copy
        try:
            state, work, _q = tension.start(record.cloud, tp, initial=initial, iteration=k, what="the edited foil")
        except MeshRefused as err:
            raise _refused(err, foil_obj.get(CLOUD_KEY), len(record.cloud)) from None
        state.warnings = list(stored.warnings)
        if edited:
            edit = (state.to_cloud(), state.faces.copy())
        run = cls(state, work, record.cloud, params, record.frame_start, record=record, edit=edit)
        first = tension.initial_stats(state, work)
        run._collect(first)  # the starting mesh: iteration k, already stored (or the edit replacing it)
        run._edit_stats = first if edit is not None else None
        return run

    # -- running
    def _collect(self, stats):
        self.meshes.append((self.state.to_cloud().astype(np.float32), self.state.faces.astype(np.int32)))
        self.stats.append(stats)

    @property
    def limit(self) -> int:
        return self.tparams.max_iterations

    @property
    def done(self) -> bool:
        return self.state.converged or self.state.iteration >= self.limit

    @property
    def iteration(self) -> int:
        return self.state.iteration

    def tick(self, n: int | None = None, seconds: float | None = None) -> bool:
        """Run n iterations (None: to the end), or iterations for about ``seconds`` (at least
        one). True when done."""
        t0 = time.perf_counter()
        done = 0
        while not self.done:
            if n is not None and done >= n:
                break
            if seconds is not None and done and time.perf_counter() - t0 >= seconds:
                break
            self._collect(tension.iterate(self.state, self.work, self.tparams))
            done += 1
        self.seconds += time.perf_counter() - t0
        return self.done

    # -- writing
    def _history(self) -> dict:
        if self.record is None:
            return stitch_history(self.stats, TENSION_HISTORY_FIELDS)
        old = {name: np.array(values, dtype=np.float64) for name, values in self.record.history.items()}
        if self._edit_stats is not None:  # the last stored iteration's entry describes the edited shape
            for name, values in old.items():
                if len(values) == self.first + 1 and name in self._edit_stats:
                    values[-1] = self._edit_stats[name]
        # this run's first entry is the stored last iteration's (already in the history)
        return stitch_history(self.stats[1:], TENSION_HISTORY_FIELDS, old, self.first)

    _edit_stats = None

    def finish(self, context, foil_obj=None):
        """Write the foil: a new object for a new run, or iterations appended to ``foil_obj``."""
        t0 = time.perf_counter()
        final = self.state.to_cloud()
        faces = self.state.faces
        if self.record is None:
            try:  # the cloud may have been deleted while a modal run went on
                cloud_name = self.cloud_obj.name
            except ReferenceError:
                self.cloud_obj, cloud_name = None, "Cloud"
            mesh = mesh_from_arrays(f"{cloud_name} Foil", final, faces)
            mesh.materials.append(foil_material())
            foil_obj = bpy.data.objects.new(mesh.name, mesh)
            collection = getattr(context, "collection", None) or context.scene.collection
            collection.objects.link(foil_obj)
            if self.cloud_obj is not None:
                foil_obj[CLOUD_KEY] = self.cloud_obj
            iterations.setup(foil_obj, context.scene, self.frame_start)
            iterations.add(foil_obj, 0, self.meshes)
            for other in context.view_layer.objects:
                other.select_set(False)
            foil_obj.select_set(True)
            context.view_layer.objects.active = foil_obj
        else:
            if self.edit is not None:
                iterations.replace(foil_obj, self.first, *self.edit)
            iterations.add(foil_obj, self.first + 1, self.meshes[1:])
            iterations.set_mesh(foil_obj, final, faces)
        history = self._history()
        frames.key_history(foil_obj, history, self.frame_start)
        TensionRecord(TensionStored.of(self.state), self.points, history, self.frame_start).save(foil_obj)
        frames.mark_result(context, foil_obj, final, faces, self.points, self.state, self.frame_start)
        self.write_seconds = time.perf_counter() - t0
        return foil_obj

    level = staticmethod(frames.result_level)

    def size_note(self) -> str:
        return f", {len(self.state.faces)} faces"

    def summary(self, foil_obj, stopped: bool) -> str:
        return frames.result_summary(self, foil_obj, stopped, "Tension foil")
