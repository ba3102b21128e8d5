"""``ffmg.run_foil`` and ``ffmg.step_foil``: drive the core's start/step API and key every iteration.

``FoilRun`` does the work and knows nothing of windows: ``begin`` (a new run on a cloud) or
``resume`` (more iterations on a stored foil), then ``tick`` as often as wanted, then ``finish``,
which writes the foil (frames, history curves, stored state) and can be called at any iteration:
a stopped run is as valid and playable as a finished one. The operators run it synchronously
from scripts and headless (``execute``) and modally from the UI (``invoke``: a window-manager
timer ticks it, a progress bar and the status bar show the iteration, Esc stops it and keeps
what was done). Nothing is written to the file before ``finish``, so a refusal leaves no trace.

Step Foil reads the foil as it stands: its last iteration's shape key, quads and n-gons
triangulated through bmesh (``blender_io.shape_key_mesh``). If that is not the stored state (the
user moved, subdivided, dissolved or filled in Edit Mode) the run goes on from the edited mesh
(``continue_from``), which must keep the three promises; the edited shape replaces the last
iteration's frame, the foil is re-meshed in triangles, and the new frames follow.
Run Foil starts from ``scene.ffmg.start_object`` when it is set, checked the same way. A refused
mesh changes nothing but the selection: the cloud's points outside it are selected.
"""

from __future__ import annotations

import dataclasses
import time

import bpy
import numpy as np
from bpy.props import IntProperty, StringProperty

from ..blender_io import closed_mesh_world, foil_material, mesh_from_arrays, shape_key_mesh, world_vertices
from ..ffmg_addon.foil import FoilError, MeshRefused, continue_from, initial_stats, start, step
from ..ffmg_addon.foil.edited import differs
from ..ffmg_addon.geometry import is_consistently_oriented
from ..ffmg_addon.history import stitch_history, stitch_tests
from ..settings import foil_params
from . import compat, frames
from .store import (
    CLOUD_KEY,
    HISTORY_FIELDS,
    TEST_FIELDS,
    FoilRecord,
    TensionRecord,
    empty_births,
    empty_tests,
    is_foil,
)

# A modal tick computes iterations for about this long before returning to Blender, so Esc is
# answered within about this long plus one redraw.
TICK_SECONDS = 0.2
# At most this share of a modal run's wall time goes to Blender's redraws of the running foil.
REDRAW_SHARE = 1 / 3
PREVIEW_NAME = "FFMG Foil (running)"


def parse_indices(text: str, count: int) -> np.ndarray | None:
    """'3, 17 42' → array([3, 17, 42]); '' → None. Raises ValueError for bad or out-of-range indices."""
    parts = text.replace(",", " ").split()
    if not parts:
        return None
    try:
        idx = np.array([int(p) for p in parts], dtype=np.int64)
    except ValueError:
        raise ValueError(f"Test vertices must be vertex indices separated by commas, got {text!r}") from None
    bad = idx[(idx < 0) | (idx >= count)]
    if len(bad):
        raise ValueError(f"Test vertex {int(bad[0])} does not exist: the foil has {count} vertices")
    return np.unique(idx)


def select_points(cloud_obj, indices, n_points: int) -> bool:
    """Select the points ``indices`` (and only those) of the cloud object, if it still has the
    ``n_points`` vertices the run read from it and is not being edited. True if selected."""
    try:
        ok = cloud_obj is not None and cloud_obj.type == "MESH" and cloud_obj.mode == "OBJECT"
        ok = ok and len(cloud_obj.data.vertices) == n_points
    except ReferenceError:
        return False
    if not ok:
        return False
    selected = np.zeros(n_points, dtype=bool)
    selected[np.asarray(indices, dtype=np.int64)] = True
    cloud_obj.data.vertices.foreach_set("select", selected)
    cloud_obj.data.update()
    return True


def _refused(err: MeshRefused, cloud_obj, n_points: int) -> FoilError:
    """The refusal as the user reads it: the points outside selected in the cloud, and said so."""
    text = str(err)
    if len(err.check.outside) and select_points(cloud_obj, err.check.outside, n_points):
        text += f" (selected in '{cloud_obj.name}')"
    refusal = FoilError(text + "; nothing was changed")
    refusal.check = err.check
    return refusal


class FoilRun:
    """One run of the core, iteration by iteration, written to Blender by ``finish``."""

    def __init__(self, state, points, params, frame_start, cloud_obj=None, record=None, edit=None):
        self.state = state
        self.points = points
        self.params = params
        self.frame_start = int(frame_start)
        self.cloud_obj = cloud_obj
        self.record = record  # the stored run this continues, or None
        # Continuing from an edit: the frames of iterations 0..K on the edited mesh (K's is the
        # edit) and iteration K's history entry for the edited shape; None otherwise.
        self.edit = edit
        self.first = state.iteration  # iterations before this run (0 for a new run)
        self.positions = []  # float32 V×3 per new iteration (world space)
        self.stats = []
        self.test_rows = []  # (iteration, vertices, stats)
        self.seconds = 0.0
        self.warned = list(state.warnings)  # warnings the foil had before this run
        births = record.births if record is not None and edit is None else empty_births()
        self.parents = [births["parents"]]  # parent edges of the vertices added during the contraction
        self.born = [births["born"]]
        self._nv = len(state.vertices)

    # -- construction
    @classmethod
    def begin(cls, scene, cloud_obj, params=None, test_vertices: str = ""):
        """A new run on the vertices of ``cloud_obj`` (world space). Raises FoilError/ValueError."""
        if cloud_obj is None:
            raise FoilError("Select the point cloud to wrap: there is no active object")
        if cloud_obj.type != "MESH":
            raise FoilError(f"'{cloud_obj.name}' is a {cloud_obj.type.lower()}, not a mesh: the cloud must be a mesh")
        params = foil_params(scene) if params is None else params
        if cloud_obj.mode == "EDIT":
            cloud_obj.update_from_editmode()
        points = world_vertices(cloud_obj)
        t0 = time.perf_counter()
        tv = None
        if test_vertices.strip():
            tv = parse_indices(test_vertices, 1 << 62)
        initial = cls._start_mesh(scene, cloud_obj)
        try:
            state = start(points, params, test_vertices=tv, initial=initial)
        except MeshRefused as err:
            raise _refused(err, cloud_obj, len(points)) from None
        if tv is not None and len(tv) and tv.max() >= len(state.vertices):
            raise ValueError(f"Test vertex {int(tv.max())} does not exist: the foil has {len(state.vertices)} vertices")
        run = cls(state, points, params, scene.frame_start, cloud_obj=cloud_obj)
        run._collect(0, state.to_cloud(), initial_stats(state, points, params), new=True)
        run.seconds += time.perf_counter() - t0
        return run

    @staticmethod
    def _start_mesh(scene, cloud_obj):
        """``scene.ffmg.start_object`` as (world vertices, triangles), or None (the convex hull)."""
        obj = getattr(scene.ffmg, "start_object", None)
        if obj is None:
            return None
        if obj == cloud_obj:
            raise FoilError(f"The start mesh '{obj.name}' is the cloud itself: choose a closed mesh around it")
        if obj.type != "MESH":
            raise FoilError(f"The start mesh '{obj.name}' is a {obj.type.lower()}, not a mesh")
        return closed_mesh_world(obj, bpy.context.evaluated_depsgraph_get())

    @classmethod
    def resume(cls, foil_obj, params, iterations: int, test_vertices=None):
        """``iterations`` more iterations on a stored foil with ``params`` (the current settings),
        from the foil's mesh as it stands (see the module's docstring)."""
        record = FoilRecord.load(foil_obj) if foil_obj is not None else None
        if record is None:
            raise FoilError("The active object is not a foil made by FFMG: run the foil first")
        if iterations < 1:
            raise ValueError("Step at least one iteration")
        state = record.state
        k = state.iteration
        if frames.frame_count(foil_obj) != k + 1:
            raise FoilError(
                f"The foil's frames were changed: it has {frames.frame_count(foil_obj)} shape keys for its "
                f"{k + 1} iterations, so there is no last iteration to go on from (run the foil again, or "
                "make this mesh the start object)"
            )
        vertices, faces = shape_key_mesh(foil_obj, k)
        edit = None
        if differs(state.to_cloud(), state.faces, vertices, faces):
            if not is_consistently_oriented(faces):  # a face the edit flipped: wind them all outward
                vertices, faces = shape_key_mesh(foil_obj, k, recalc_normals=True)
            try:
                state = continue_from(state, record.cloud, vertices, faces)
            except MeshRefused as err:
                raise _refused(err, foil_obj.get(CLOUD_KEY), len(record.cloud)) from None
            shapes = [frames.iteration_positions(foil_obj, i) for i in range(k)]
            edit = {
                "frames": shapes + [state.to_cloud().astype(np.float32)],
                "stats": initial_stats(state, record.cloud, params),
            }
        if test_vertices is not None:
            state.test_vertices = np.asarray(test_vertices, dtype=np.int64)
        # "Advance by N": the iteration limit becomes the current iteration + N, and a converged
        # foil is allowed to move again (the settings, e.g. the pressure, may have changed).
        params = dataclasses.replace(params, deformation_max_iterations=state.iteration + iterations)
        state.converged = False
        return cls(state, record.cloud, params, record.frame_start, record=record, edit=edit)

    # -- running
    def _collect(self, k, vertices, stats, new=False):
        if not new:
            self.positions.append(np.asarray(vertices, dtype=np.float32))
        else:
            self.hull = np.asarray(vertices, dtype=np.float32)
        self.stats.append(stats)
        self.test_rows.append((k, self.state.test_vertices.copy(), stats))

    def _on_iteration(self, k, vertices, stats):
        if len(vertices) != self._nv:  # the core split edges: record the new vertices' parents
            self.parents.append(np.asarray(stats["split_parents"], dtype=np.int64).reshape(-1, 2))
            self.born.append(np.full(len(vertices) - self._nv, k, dtype=np.int64))
            self._nv = len(vertices)
        self._collect(k, vertices, stats)

    @property
    def limit(self) -> int:
        return self.params.deformation_max_iterations

    @property
    def done(self) -> bool:
        return self.state.converged or self.state.iteration >= self.limit

    @property
    def iteration(self) -> int:
        return self.state.iteration

    def tick(self, n: int | None = None, seconds: float | None = None) -> bool:
        """Run n iterations (None: to the end), or iterations for about ``seconds``. True when done."""
        t0 = time.perf_counter()
        if seconds is None:
            step(self.state, self.points, self.params, n=n, on_iteration=self._on_iteration)
        else:
            while not self.done and time.perf_counter() - t0 < seconds:
                step(self.state, self.points, self.params, n=1, on_iteration=self._on_iteration)
        self.seconds += time.perf_counter() - t0
        return self.done

    # -- writing
    def _history(self) -> dict:
        old = self.record.history if self.record is not None else None
        if self.edit is not None:  # the last stored iteration's entry describes the edited shape
            old = {name: np.array(values, dtype=np.float64) for name, values in old.items()}
            for name, values in old.items():
                if len(values) == self.first + 1 and name in self.edit["stats"]:
                    values[-1] = self.edit["stats"][name]
        return stitch_history(self.stats, HISTORY_FIELDS, old, self.first)

    def _tests(self) -> dict:
        old = self.record.tests if self.record is not None else empty_tests()
        return stitch_tests(self.test_rows, TEST_FIELDS, old)

    def finish(self, context, foil_obj=None):
        """Write the foil: a new object for a new run, or frames appended to ``foil_obj``."""
        t0 = time.perf_counter()
        faces = self.state.faces
        nv = len(self.state.vertices)
        births = {"parents": np.concatenate(self.parents), "born": np.concatenate(self.born)}

        def full(x):
            return frames.expand(x, births["parents"], births["born"], nv)

        new_frames = [full(x) for x in self.positions]
        if self.record is None:
            try:  # the cloud may have been deleted while a modal run went on
                cloud_name = self.cloud_obj.name
            except ReferenceError:
                self.cloud_obj, cloud_name = None, "Cloud"
            mesh = mesh_from_arrays(f"{cloud_name} Foil", full(self.hull), faces)
            mesh.materials.append(foil_material())
            foil_obj = bpy.data.objects.new(mesh.name, mesh)
            collection = getattr(context, "collection", None) or context.scene.collection
            collection.objects.link(foil_obj)
            if self.cloud_obj is not None:
                foil_obj[CLOUD_KEY] = self.cloud_obj
            for other in context.view_layer.objects:
                other.select_set(False)
            foil_obj.select_set(True)
            context.view_layer.objects.active = foil_obj
        elif self.edit is not None:  # triangles, the edit as the last stored frame, all on the final topology
            frames.rebuild(foil_obj, faces, [full(x) for x in self.edit["frames"]], self.frame_start)
        elif len(foil_obj.data.vertices) != nv:  # this step split edges: re-mesh, re-key the old frames
            old = [full(frames.iteration_positions(foil_obj, k)) for k in range(frames.frame_count(foil_obj))]
            frames.rebuild(foil_obj, faces, old, self.frame_start)
        frames.append_frames(foil_obj, new_frames, self.frame_start)
        history = self._history()
        frames.key_history(foil_obj, history, self.frame_start)
        t1 = time.perf_counter()
        FoilRecord(self.state, self.points, history, self._tests(), self.frame_start, births).save(foil_obj)
        t2 = time.perf_counter()
        frames.mark_result(
            context, foil_obj, self.state.to_cloud(), self.state.faces, self.points, self.state, self.frame_start
        )
        self.timings = {"keying": t1 - t0, "state": t2 - t1, "checks": time.perf_counter() - t2}
        self.write_seconds = time.perf_counter() - t0
        return foil_obj

    level = staticmethod(frames.result_level)

    def size_note(self) -> str:
        return ""

    def summary(self, foil_obj, stopped: bool) -> str:
        return frames.result_summary(self, foil_obj, stopped, "Foil")


class TickPacer:
    """When a modal run refreshes the viewport's preview of the running foil.

    In a window Blender redraws between the ticks. Redrawing after the preview or the status
    bar's text changed is the expensive part (on Mesa's software GL it takes several times a
    tick's compute); the progress number on the cursor costs nothing. A refresh cycle is one
    preview refresh, the gap it cost Blender (``R``), then ticks of compute ``c_i`` with
    their cheap gaps ``g_i``; the next refresh waits until Σc ≥ (1/share − 1)(R + Σg), so Blender
    takes at most ``share`` of each cycle's wall time. The first tick always refreshes.
    ``log`` keeps (start, end, gap before, refreshed) per tick; ``clock`` is injectable."""

    def __init__(self, share: float = REDRAW_SHARE, clock=time.perf_counter):
        self.share = share
        self.clock = clock
        self.log = []
        self._end = None
        self._compute = 0.0  # compute since the last refresh
        self._blender = None  # Blender's time since the last refresh (its redraw included); None: none yet
        self._start = None

    def start(self) -> None:
        now = self.clock()
        self._gap = 0.0 if self._end is None else now - self._end
        if self._blender is not None:
            self._blender += self._gap
        self._start = now

    def refresh(self) -> bool:
        """After a tick's compute: refresh the preview now?"""
        now = self.clock()
        self._compute += now - self._start
        due = self._blender is None or self._compute >= (1.0 / self.share - 1.0) * self._blender
        self.log.append((self._start, now, self._gap, due))
        if due:
            self._compute, self._blender = 0.0, 0.0
        self._end = now
        return due

    def redraw_share(self) -> float:
        """Blender's share of the wall time from the first tick's start to the last tick's end."""
        if len(self.log) < 2:
            return 0.0
        wall = self.log[-1][1] - self.log[0][0]
        return sum(gap for _, _, gap, _ in self.log[1:]) / wall if wall > 0 else 0.0


class _FoilModal:
    """Shared modal driving of a FoilRun: a timer ticks it, Esc stops it keeping what was done."""

    def _prepare(self, context):  # -> FoilRun; raise FoilError/ValueError to refuse
        raise NotImplementedError

    def _target(self, context):  # the foil to append to (None for a new run)
        return None

    def execute(self, context):
        try:
            run = self._prepare(context)
            run.tick(None)
            foil = run.finish(context, self._target(context))
        except (FoilError, ValueError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        self.report(run.level(foil), run.summary(foil, stopped=False))
        return {"FINISHED"}

    def invoke(self, context, event):
        if context.window is None:  # headless: no event loop to drive a modal operator
            return self.execute(context)
        try:
            self._run = self._prepare(context)
        except (FoilError, ValueError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        wm = context.window_manager
        self._pacer = TickPacer()
        self._quiet_viewport(context)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.progress_begin(self._run.iteration, max(self._run.limit, self._run.iteration + 1))
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    _preview_obj = None
    _preview_faces = None

    def _preview(self, context):
        """Show the running foil in the foil's translucent blue (an object removed when the run ends;
        drawn solid, not as a wireframe, whose thousands of black edges hid the cloud)."""
        state = self._run.state
        x = state.to_cloud().astype(np.float32)
        obj = self._preview_obj
        alive = obj is not None and obj.name in bpy.data.objects
        if alive and state.faces is self._preview_faces and len(obj.data.vertices) == len(x):
            obj.data.vertices.foreach_set("co", x.ravel())
            obj.data.update()
            return
        # new triangles (the tension foil remeshes every iteration, the paper's splits edges): a new mesh
        self._preview_faces = state.faces
        mesh = mesh_from_arrays(PREVIEW_NAME, x, state.faces)
        mesh.materials.append(foil_material())
        if obj is None or obj.name not in bpy.data.objects:
            obj = bpy.data.objects.new(PREVIEW_NAME, mesh)
            obj.hide_render = True
            obj.hide_select = True
            (getattr(context, "collection", None) or context.scene.collection).objects.link(obj)
            self._preview_obj = obj
        else:  # contact refinement added vertices, or the tension foil was remeshed
            old = obj.data
            obj.data = mesh
            bpy.data.meshes.remove(old)

    def _remove_preview(self):
        obj = self._preview_obj
        if obj is not None and obj.name in bpy.data.objects:
            mesh = obj.data
            bpy.data.objects.remove(obj)
            if mesh is not None and mesh.users == 0:
                bpy.data.meshes.remove(mesh)
        self._preview_obj = None

    _saved_aa = None

    def _quiet_viewport(self, context):
        """While the foil runs, the viewport draws one anti-aliasing sample a redraw, not eight.

        Blender's viewport accumulates its anti-aliasing samples (8 by default) over one redraw
        each after anything changed: on Mesa's software GL that is most of a second of redrawing
        after every tick for eight ticks, whatever the tick did (next to nothing with the samples
        off). The preference is put back when the run ends (Esc, the end, an error)."""
        system = getattr(getattr(context, "preferences", None), "system", None)
        if system is None or not hasattr(system, "viewport_aa") or system.viewport_aa == "OFF":
            return
        self._saved_aa = (system.viewport_aa, context.preferences.is_dirty)
        system.viewport_aa = "OFF"

    def _restore_viewport(self, context):
        if self._saved_aa is None:
            return
        aa, dirty = self._saved_aa
        self._saved_aa = None
        context.preferences.system.viewport_aa = aa
        context.preferences.is_dirty = dirty

    def _abort(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        compat.set_status_text(context, None)
        self._restore_viewport(context)
        self._remove_preview()

    def _end(self, context, stopped: bool):
        self._abort(context)
        run = self._run
        try:
            foil = run.finish(context, self._target(context))
        except ReferenceError:
            self.report({"ERROR"}, "The foil was deleted while it ran: nothing was written")
            return {"CANCELLED"}
        if stopped:
            self.report({"WARNING"}, run.summary(foil, stopped=True) + ": the foil is kept and plays back")
        else:
            self.report(run.level(foil), run.summary(foil, stopped=False))
        return {"FINISHED"}

    _pacer = None
    # The last modal run's pacer and the time its Esc was handled (read by make test-ui).
    last_pacer = None
    last_escape = None

    def modal(self, context, event):
        if event.type == "ESC":
            _FoilModal.last_escape = time.perf_counter()
            return self._end(context, stopped=True)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        run = self._run
        if self._pacer is None:
            self._pacer = TickPacer()
        _FoilModal.last_pacer = self._pacer
        self._pacer.start()
        try:
            done = run.tick(seconds=TICK_SECONDS)
        except Exception as err:
            # the state may be half-updated: write nothing rather than a foil that cannot continue
            self._abort(context)
            self.report({"ERROR"}, f"The foil stopped on an error, nothing was written: {err}")
            return {"CANCELLED"}
        # The cursor's progress number costs no redraw; the preview and the status bar's text do
        # (the status text alone costs Blender a redraw of the window on software GL), so they wait for the pacer.
        context.window_manager.progress_update(run.iteration)
        if self._pacer.refresh() and not done:
            self._preview(context)
            compat.set_status_text(context, f"FFMG foil: iteration {run.iteration} / {run.limit} (Esc stops)")
        return self._end(context, stopped=False) if done else {"RUNNING_MODAL"}


class FFMG_OT_run_foil(_FoilModal, bpy.types.Operator):
    """Wrap the active mesh's vertices (world space) with the flexible foil, keying every iteration as a frame"""

    bl_idname = "ffmg.run_foil"
    bl_label = "Run Foil"
    bl_options = {"REGISTER", "UNDO"}

    test_vertices: StringProperty(
        name="Test Vertices",
        default="",
        description="Foil vertex indices whose forces are recorded each iteration (comma separated); empty: "
        "the settings' test vertex count, spread over the foil",
    )

    def _prepare(self, context):
        scene = context.scene
        if scene.ffmg.membrane == "TENSION":  # the tension foil records no test vertices
            from .tension_run import TensionRun

            return TensionRun.begin(scene, context.active_object)
        return FoilRun.begin(scene, context.active_object, test_vertices=self.test_vertices)


class FFMG_OT_step_foil(_FoilModal, bpy.types.Operator):
    """Advance the active foil from its stored state with the current settings, appending frames"""

    bl_idname = "ffmg.step_foil"
    bl_label = "Step Foil"
    bl_options = {"REGISTER", "UNDO"}

    iterations: IntProperty(name="Iterations", default=10, min=1, soft_max=200, description="Iterations to add")
    test_vertices: StringProperty(
        name="Test Vertices",
        default="",
        description="Foil vertex indices whose forces are recorded from now on (comma separated); empty: the "
        "foil's selected vertices if any, else the ones recorded so far",
    )

    def _target(self, context):
        return self._foil  # chosen when the step started (the selection may change during a modal run)

    def _prepare(self, context):
        foil = self._foil = context.active_object
        if not is_foil(foil):
            raise FoilError("The active object is not a foil made by FFMG: run the foil first")
        if foil.mode not in ("OBJECT", "EDIT"):
            raise FoilError(f"Leave {foil.mode.replace('_', ' ').title()} Mode before stepping the foil")
        if isinstance(FoilRecord.load(foil), TensionRecord):  # a tension foil goes on as one
            return self._prepare_tension(context, foil)
        last = frames.frame_count(foil) - 1
        if foil.mode == "EDIT" and foil.active_shape_key_index != last:
            frame = FoilRecord.load(foil).frame_start + last
            raise FoilError(
                f"You are editing iteration {foil.active_shape_key_index} of the foil; Step Foil goes on from its "
                f"last iteration, {last}: edit that one (at frame {frame}), or leave Edit Mode"
            )
        if foil.mode == "EDIT":
            foil.update_from_editmode()  # the selection below is the edit's
        nv = len(foil.data.vertices)
        tv = parse_indices(self.test_vertices, nv)
        if tv is None:
            sel = np.zeros(nv, dtype=bool)
            foil.data.vertices.foreach_get("select", sel)
            if 0 < sel.sum() < nv:
                tv = np.flatnonzero(sel)
        run = FoilRun.resume(foil, foil_params(context.scene), self.iterations, tv)
        if foil.mode == "EDIT":  # accepted: the edit is written back, and the frames go on in Object Mode
            bpy.ops.object.mode_set(mode="OBJECT")
        return run

    def _prepare_tension(self, context, foil):
        """A tension foil's own mesh is its last iteration (its earlier ones are other meshes), so
        an edit in Edit Mode is always of the last iteration."""
        from .tension_run import TensionRun

        run = TensionRun.resume(foil, foil_params(context.scene), self.iterations)
        if foil.mode == "EDIT":
            bpy.ops.object.mode_set(mode="OBJECT")
        return run


_classes = (FFMG_OT_run_foil, FFMG_OT_step_foil)
register, unregister = bpy.utils.register_classes_factory(_classes)
