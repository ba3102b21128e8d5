"""Where a paper-foil run starts: the refined convex hull (Steps 1 and 2), a closed mesh of the
caller's, or an edited foil that a stored run goes on from (``edited`` holds the checks and
what the edit carries over).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..params import validate
from . import edited, mesh
from .mesh import FoilError
from .params import FoilParams
from .state import FoilState


def check_params(params: FoilParams) -> None:
    problems = validate(params)
    if problems:
        raise FoilError("Invalid foil settings: " + "; ".join(problems))


def normalised_cloud(points, state: FoilState | None = None):
    """(points checked, the normalised cloud with duplicates merged, centre, half): normalised
    as ``state`` was, or afresh (the cloud's box to [−1, 1]³)."""
    p = mesh.check_points(points)
    if state is None:
        centre, half = mesh.normalisation(p)
    else:
        centre, half = state.centre, state.half
    q = mesh.unique_points((p - centre) / half)
    return p, q, centre, half


def check_cloud(state: FoilState, p: np.ndarray) -> None:
    if len(p) != state.n_points:
        raise FoilError(f"This foil was started on a cloud of {state.n_points} points, but {len(p)} points were given")


def start(points, params: FoilParams | None = None, test_vertices=None, initial=None) -> FoilState:
    """Steps 1 and 2: normalise, take the convex hull (outward, hull vertices fixed on their
    cloud points), refine it. Raises FoilError for clouds that cannot be wrapped.

    ``initial``: (vertices V×3, triangles F×3) in the cloud's coordinates, a closed mesh around
    the cloud to start from instead of the refined hull, used as it is (no subdivision; every
    vertex free; its vertices on no face dropped, its faces turned outward). It must keep the
    three promises: else ``edited.MeshRefused`` (a FoilError) says which and where."""
    params = FoilParams() if params is None else params
    check_params(params)
    p, q, centre, half = normalised_cloud(points)
    if initial is not None:
        return _start_on(p, q, centre, half, initial, params, test_vertices)
    x, faces, pid, flat = mesh.initial_hull(q, inflate=2.0 * params.snapping_tolerance)
    is_hull = pid >= 0
    nh = len(x)
    x, faces = mesh.refine_hull(
        x, faces, params.subdivision_level, params.target_edge_length, params.refinement_factor, is_hull
    )
    pid = np.concatenate([pid, np.full(len(x) - nh, -1, dtype=np.int64)])
    fixed = pid >= 0
    # Lift the free vertices off the hull by a hair, radially from the cloud's centre of mass:
    # the hull stays star-shaped from it (a radial scaling keeps every face's orientation seen
    # from there, which the star guard needs) and encloses more, and points lying on hull facets
    # (grids, coplanar clouds) get a positive clearance instead of blocking their faces forever.
    centre_in = q.mean(axis=0)
    r = x - centre_in
    rn = np.linalg.norm(r, axis=1)
    push = 0.25 * params.snapping_tolerance
    x = x + np.where(fixed, 0.0, push)[:, None] * r / np.maximum(rn, 1e-300)[:, None]
    edges, _ = mesh.edge_topology(faces, len(x))
    rest = np.linalg.norm(x[edges[:, 1]] - x[edges[:, 0]], axis=1)
    if test_vertices is None:
        test_vertices = _spread_test_vertices(fixed, params)
    state = FoilState(
        vertices=x,
        faces=faces.astype(np.int64),
        fixed=fixed,
        point_id=pid,
        rest=rest,
        iteration=0,
        ramp=0.0,
        centre=centre,
        half=half,
        n_points=len(p),
        flat=flat,
        initial_vertices=len(x),
        test_vertices=np.asarray(test_vertices, dtype=np.int64),
    )
    if flat:
        state.warnings.append("The cloud is flat, nearly flat or nearly a line: it is wrapped as a thin closed slab")
    return state


def _spread_test_vertices(fixed: np.ndarray, params: FoilParams) -> np.ndarray:
    """The settings' number of test vertices, spread evenly over the free vertices."""
    free = np.flatnonzero(~fixed)
    nt = min(params.test_vertex_count, len(free))
    return free[np.linspace(0, len(free) - 1, nt).round().astype(np.int64)] if nt else np.zeros(0, np.int64)


def _start_on(p, q, centre, half, initial, params: FoilParams, test_vertices) -> FoilState:
    """start() on a given closed mesh (cloud coordinates), checked against the cloud p."""
    v, f = edited.read_mesh(initial)
    x = (v - centre) / half
    point_id = _on_points(x, q, np.arange(len(x)), np.zeros(len(q), dtype=bool), p, half)
    x[point_id >= 0] = q[point_id[point_id >= 0]]
    edited.require(x * half + centre, f, p, "the start mesh")
    fixed = point_id >= 0
    edges, _ = mesh.edge_topology(f, len(x))
    return FoilState(
        vertices=x,
        faces=f,
        fixed=fixed,
        point_id=point_id,
        rest=np.linalg.norm(x[edges[:, 1]] - x[edges[:, 0]], axis=1),
        iteration=0,
        ramp=0.0,
        centre=centre,
        half=half,
        n_points=len(p),
        initial_vertices=len(x),
        test_vertices=np.asarray(
            _spread_test_vertices(fixed, params) if test_vertices is None else test_vertices, dtype=np.int64
        ),
    )


def _on_points(x, q, candidates, claimed, p, half) -> np.ndarray:
    """Per vertex, the cloud point (in q) it is on within float32 rounding, else -1 (see
    edited.snap_onto_points; the tolerance is the checks' "on the surface")."""
    out = np.full(len(x), -1, dtype=np.int64)
    if not np.isfinite(x).all():
        return out
    tol = edited.ON_SURFACE_REL * float(np.abs(p).max()) / float(np.min(half))
    v, pt = edited.snap_onto_points(x, q, candidates, claimed, tol)
    out[v] = pt
    return out


def continue_from(state: FoilState, points, vertices, faces) -> FoilState:
    """The run ``state`` continued on an edited foil: ``vertices`` (V×3, cloud coordinates, as
    Blender keeps them, float32) and ``triangles`` (F×3). A new state (``state`` is left as it
    was) on the edited mesh, its vertices in that order, its faces turned outward, at the same
    iteration and pressure; what the edit left in place keeps its state (see ``edited``). The
    mesh must keep the three promises around ``points`` (the run's cloud), else
    ``edited.MeshRefused`` says which and where."""
    p, q, _, _ = normalised_cloud(points, state)
    check_cloud(state, p)
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) and np.isfinite(v).all() and f.min() >= 0 and f.max() < len(v):
        f = edited.outward(v, f)
    same = edited.match_vertices(v, state.to_cloud()) if np.isfinite(v).all() else np.full(len(v), -1)
    kept = same >= 0
    x = (v - state.centre) / state.half
    x[kept] = state.vertices[same[kept]]  # where the edit left a vertex, its exact position
    new_index = np.full(len(state.vertices), -1, dtype=np.int64)
    new_index[same[kept]] = np.flatnonzero(kept)
    tests = new_index[state.test_vertices] if len(state.test_vertices) else np.zeros(0, np.int64)
    fixed = np.zeros(len(x), dtype=bool)
    fixed[kept] = state.fixed[same[kept]]
    point_id = np.full(len(x), -1, dtype=np.int64)
    point_id[kept] = state.point_id[same[kept]]
    claimed = np.zeros(len(q), dtype=bool)
    claimed[point_id[point_id >= 0]] = True
    landed = _on_points(x, q, np.flatnonzero(~kept), claimed, p, state.half)  # moved onto a point
    snapped = landed >= 0
    x[snapped], fixed[snapped], point_id[snapped] = q[landed[snapped]], True, landed[snapped]
    new = dataclasses.replace(
        state,
        vertices=x,
        faces=f,
        fixed=fixed,
        point_id=point_id,
        rest=np.zeros(0),
        converged=False,
        test_vertices=tests[tests >= 0],
        warnings=list(state.warnings),
        motion=edited.carried_motion(state.motion, same, len(state.vertices)),
    )
    changed, near = edited.changed_region(new.to_cloud(), f, same, state.to_cloud(), state.faces, p)
    edited.require(new.to_cloud(), f, p, "the edited foil", changed, near)
    new.rest = edited.carried_rest(f, len(x), x, same, state.faces, len(state.vertices), state.rest)
    return new


__all__ = ["continue_from", "start"]
