"""Iterations as animation frames: absolute shape keys driven by ``eval_time``.

Iteration k is the shape key "Iteration k" (k = 0 is the basis: the refined hull) and the key's
``eval_time`` is keyed to that key block's position at frame ``frame_start + k``, with linear
interpolation, so every integer frame shows exactly one iteration and the last frame holds the
result. Chosen over relative keys each driven 0/1 by a constant curve by measurement
(``bench/bench_frames.py`` writes and plays back both): either write is negligible next to the
simulation, and absolute keys play back several times faster, because Blender blends the two key
blocks around ``eval_time`` instead of evaluating a curve per iteration and walking every key
block.

Topology: the core also refines during the contraction (contact refinement splits edges, and
appends each new vertex at its edge's midpoint). Every frame is keyed on the final topology:
in the iterations before a vertex existed, it sits at the midpoint of its parent edge as that
edge was then (recursively, parents first), so the earlier surfaces are unchanged as sets and
a vertex is exactly where it was born at its birth frame. The core reports each new vertex's
parent edge (``stats['split_parents']`` of the iteration that split it). When a step adds
vertices to a stored foil, ``rebuild`` re-meshes it and re-keys the earlier frames the same way.

The per-iteration history is keyed on the object's custom properties (one key per
iteration) so the Graph Editor plots it.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..ffmg_addon.geometry import crossing_face_pairs, enclosed
from . import compat

EVAL_TIME = "eval_time"
# history name → custom property keyed on the foil
CURVE_PROPERTIES = {
    "volume": "ffmg_volume",
    "area": "ffmg_area",
    "min_angle": "ffmg_min_angle",
    "max_point_distance": "ffmg_max_point_distance",
    "mean_nn_distance": "ffmg_mean_nn_distance",
    "max_displacement": "ffmg_max_displacement",
    "n_fixed": "ffmg_fixed_vertices",
}


def expand(positions, parents, born, n_final: int) -> np.ndarray:
    """An iteration's positions (n×3) on the final topology: vertices born later sit at their parent
    edge's midpoint. parents (B×2) and born (B) describe vertices n_final − B .. n_final − 1."""
    positions = np.asarray(positions, dtype=np.float32)
    n = len(positions)
    if n == n_final:
        return positions
    out = np.empty((n_final, 3), dtype=np.float32)
    out[:n] = positions
    first = n_final - len(parents)
    idx = np.arange(n, n_final)
    rounds = born[idx - first]
    cuts = np.flatnonzero(np.diff(rounds)) + 1
    for group in np.split(idx, cuts):  # a round's parents are all older than the round
        p = parents[group - first]
        out[group] = 0.5 * (out[p[:, 0]] + out[p[:, 1]])
    return out


def rebuild(obj, faces, positions, frame_start: int) -> None:
    """Replace the foil's mesh by one on ``faces`` keyed with ``positions`` (all iterations, final topology)."""
    from ..blender_io import mesh_from_arrays

    old = obj.data
    keys = old.shape_keys
    old_action = keys.animation_data.action if keys is not None and keys.animation_data else None
    mesh = mesh_from_arrays(old.name, positions[0], faces)
    for mat in old.materials:
        mesh.materials.append(mat)
    for user in [o for o in bpy.data.objects if o.data == old]:  # the foil and its wireframe
        user.data = mesh
    name = old.name
    bpy.data.meshes.remove(old)
    mesh.name = name
    if old_action is not None and old_action.users == 0:
        bpy.data.actions.remove(old_action)
    append_frames(obj, positions[1:], frame_start)


def key_name(k: int) -> str:
    return f"Iteration {k}"


def frame_count(obj) -> int:
    """Number of keyed iterations on the foil (key blocks; a tension foil's iteration meshes)."""
    from . import iterations

    if iterations.is_remeshed(obj):
        return iterations.count(obj)
    keys = obj.data.shape_keys
    return len(keys.key_blocks) if keys is not None else 0


def append_frames(obj, positions, frame_start: int) -> None:
    """Add one absolute shape key per array in ``positions`` (each V×3, object space) after the
    existing ones, and key ``eval_time`` so key k shows at ``frame_start + k``."""
    mesh = obj.data
    nv = len(mesh.vertices)
    if mesh.shape_keys is None:
        basis = obj.shape_key_add(name=key_name(0), from_mix=False)
        mesh.shape_keys.use_relative = False
        basis.interpolation = "KEY_LINEAR"
    blocks = mesh.shape_keys.key_blocks
    for x in positions:
        x = np.asarray(x)
        if x.shape != (nv, 3):
            raise ValueError(
                f"An iteration has {x.shape[0]} vertices but the foil has {nv}: the core changed the topology"
            )
        block = obj.shape_key_add(name=key_name(len(blocks)), from_mix=False)
        block.interpolation = "KEY_LINEAR"
        compat.set_shape_key_positions(block, x)
    key_eval_time(obj, frame_start)


def key_eval_time(obj, frame_start: int) -> None:
    keys = obj.data.shape_keys
    positions = np.array([b.frame for b in keys.key_blocks], dtype=np.float64)
    frames = frame_start + np.arange(len(positions))
    keys.eval_time = float(positions[-1])
    curve = compat.ensure_fcurve(keys, EVAL_TIME, action_name=f"{obj.name} Frames")
    compat.set_keys(curve, frames, positions, "LINEAR")


def key_history(obj, history: dict, frame_start: int) -> None:
    """One key per iteration on each custom property of CURVE_PROPERTIES (values of iterations 0..K)."""
    for name, prop in CURVE_PROPERTIES.items():
        values = np.asarray(history.get(name, ()), dtype=np.float64)
        if values.size == 0:
            continue
        obj[prop] = int(values[-1]) if name == "n_fixed" else float(values[-1])
        curve = compat.ensure_fcurve(obj, f'["{prop}"]', action_name=f"{obj.name} History")
        compat.set_keys(curve, frame_start + np.arange(len(values)), values, "LINEAR")


def mark_result(context, obj, vertices, faces, points, state, frame_start: int) -> None:
    """The run's checks on the foil as custom properties (every point enclosed, by winding number;
    the pairs of faces that cross), and the timeline ended on, and showing, its last iteration."""
    obj["ffmg_iterations"] = int(state.iteration)
    obj["ffmg_enclosed_fraction"] = float(enclosed(vertices, faces, points).mean())
    obj["ffmg_self_intersections"] = int(len(crossing_face_pairs(vertices, faces)))
    obj["ffmg_converged"] = bool(state.converged)
    context.scene.frame_end = frame_start + state.iteration
    context.scene.frame_set(context.scene.frame_end)


def result_level(obj) -> set:
    """INFO when the foil keeps its guarantees (encloses every point, no self-intersection), else WARNING."""
    ok = obj["ffmg_enclosed_fraction"] == 1.0 and obj["ffmg_self_intersections"] == 0
    return {"INFO"} if ok else {"WARNING"}


def result_summary(run, foil_obj, stopped: bool, what: str) -> str:
    """The report of a finished run (``run``: its state, first iteration, edit, frame_start and
    the warnings already reported); ``what`` names the foil and its size, e.g. "Foil"."""
    state = run.state
    k = state.iteration
    how = "stopped" if stopped else "converged" if state.converged else "reached the iteration limit"
    edited = f"Went on from the edited foil at iteration {run.first}. " if run.edit is not None else ""
    return (
        f"{edited}{what} {how} at iteration {k} (frames {run.frame_start}–{run.frame_start + k}{run.size_note()}); "
        f"enclosed {100 * foil_obj['ffmg_enclosed_fraction']:.2f}% of the points, "
        f"{foil_obj['ffmg_self_intersections']} self-intersections"
        + "".join(f". {w}" for w in state.warnings if w not in run.warned)
    )


def iteration_positions(obj, k: int) -> np.ndarray:
    """The stored positions of iteration k (object space, float32); a tension foil's are its
    iteration k's mesh's vertices (its own topology)."""
    from . import iterations

    if iterations.is_remeshed(obj):
        return iterations.iteration_mesh(obj, k)[0].astype(np.float32)
    return compat.shape_key_positions(obj.data.shape_keys.key_blocks[k])
