"""The paper foil's run: ``step`` (Steps 3 and 4, guarded) on a state from ``initial.start``,
and ``wrap`` (both, with the history).

Each iteration runs under one guard: the star guard (``star_guard``), which keeps the foil
star-shaped from the cloud's centre of mass and needs it so at the start, or else the general
guard (``general_guard``). The guard's work (trees, incidence, the guard itself and
what its moves remember) is derived from the state and the cloud; ``work_for`` keeps it beside
the state between calls, so a caller who steps one iteration at a time (Blender's modal timer)
does not rebuild it every call, and the state stays plain data.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from . import mesh
from .general_guard import GeneralWork
from .initial import check_cloud, check_params, normalised_cloud, start
from .iteration import Work, keep_motion, stats_of
from .params import FoilParams
from .star_guard import StarWork, make_guard
from .state import FoilState

# state -> its work; an entry goes with its state
_WORK: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass
class FoilResult:
    vertices: np.ndarray  # V×3 in the cloud's coordinates
    faces: np.ndarray
    iterations: int
    history: dict  # name -> array over iterations 0..iterations
    warnings: list
    state: FoilState
    converged: bool
    stopped: bool  # the callback asked to stop


def work_for(state: FoilState, points, params: FoilParams) -> Work:
    """The work for running ``state`` on ``points`` with ``params``: the one kept from the last
    call if it fits (same cloud object, same topology, same guard asked for), else new work,
    which takes up the state's motion (``state.motion``). With ``params.guard == 'STAR'`` the
    star guard runs if the foil is star-shaped from the cloud's centre of mass, else the general
    guard (and the state says so in its warnings)."""
    star_asked = params.guard == "STAR"
    work = _WORK.get(state)
    if work is not None and isinstance(work, StarWork) == star_asked and work.fits(state, points):
        work.renew(params)
        return work
    p, q, _, _ = normalised_cloud(points, state)
    check_cloud(state, p)
    guard = None
    if star_asked:
        _, face_edge = mesh.edge_topology(state.faces, len(state.vertices))
        claimed = np.zeros(len(q), dtype=bool)
        claimed[state.point_id[state.point_id >= 0]] = True
        guard = make_guard(state, q, face_edge, q.mean(axis=0), claimed)
        if guard is None:
            state.warn("The foil is not star-shaped from the cloud's centre of mass: the general (slower) guard runs")
    work = StarWork(state, q, points, guard) if guard is not None else GeneralWork(state, q, points, params)
    work.resume_motion(state.motion)
    _WORK[state] = work
    return work


def work_of(state: FoilState) -> Work | None:
    """The work kept for ``state`` by the last call that ran it, if any."""
    return _WORK.get(state)


def initial_stats(state: FoilState, points, params: FoilParams | None = None) -> dict:
    """The history entry of the state as it is (iteration 0's, before any move)."""
    params = FoilParams() if params is None else params
    work = work_for(state, points, params)
    nt = len(state.test_vertices)
    z = np.zeros((nt, 3))
    return stats_of(
        state,
        work,
        state.to_cloud(),
        0.0,
        {"test_pressure": z, "test_elastic": z, "test_total": z, "test_displacement": z, "dt": 0.0, "omega_max": 0.0},
    )


def step(
    state: FoilState,
    points,
    params: FoilParams | None = None,
    n: int | None = None,
    on_iteration: Callable | None = None,
    history: list | None = None,
) -> FoilState:
    """Steps 3 and 4 for up to n iterations (default: until convergence or the iteration limit).

    on_iteration(k, vertices_in_cloud_coords, stats) is called after each iteration; returning
    False stops the run cleanly. Each iteration's stats dict is appended to history if given.
    An iteration that refined the foil (split edges) reports the new vertices' parents in
    ``stats['split_parents']``: K×2 old vertex ids, the edge whose midpoint each of the last K
    vertices is. The state is updated in place and returned; ``state.converged`` tells whether
    it converged.
    """
    params = FoilParams() if params is None else params
    check_params(params)
    _advance(state, work_for(state, points, params), params, n, on_iteration, history)
    return state


def _advance(state: FoilState, work: Work, params: FoilParams, n, on_iteration, history) -> bool:
    """``step``'s iterations; True if on_iteration stopped them."""
    limit = params.deformation_max_iterations
    todo = limit - state.iteration if n is None else min(n, limit - state.iteration)
    for _ in range(max(todo, 0)):
        if state.converged:
            break
        stats = work.iterate(state, params)
        keep_motion(state, work)
        if history is not None:
            history.append(stats)
        if on_iteration is not None and on_iteration(state.iteration, state.to_cloud(), stats) is False:
            return True
    return False


def wrap(
    points,
    params: FoilParams | None = None,
    on_iteration: Callable | None = None,
    test_vertices=None,
) -> FoilResult:
    """Wrap a point cloud with the flexible foil (Steps 1–4; Step 5 is ``geometry.validate_surface``).

    on_iteration(k, vertices, stats) is called for k = 0 (the refined hull) and after every
    iteration, vertices in the cloud's coordinates; returning False stops the run cleanly.
    """
    params = FoilParams() if params is None else params
    state = start(points, params, test_vertices=test_vertices)
    hist = [initial_stats(state, points, params)]
    stopped = on_iteration is not None and on_iteration(0, state.to_cloud(), hist[0]) is False
    if not stopped:
        check_params(params)
        stopped = _advance(state, work_for(state, points, params), params, None, on_iteration, hist)
    return FoilResult(
        vertices=state.to_cloud(),
        faces=state.faces.copy(),
        iterations=state.iteration,
        history=_stack_history(hist),
        warnings=list(state.warnings),
        state=state,
        converged=state.converged,
        stopped=stopped,
    )


def _stack_history(hist: list) -> dict:
    """The iterations' entries as arrays over iterations (the keys of the first entry)."""
    if not hist:
        return {}
    out = {}
    for key in hist[0]:
        vals = [h[key] for h in hist]
        out[key] = np.stack(vals) if isinstance(vals[0], np.ndarray) else np.asarray(vals)
    return out


__all__ = ["FoilResult", "initial_stats", "step", "work_for", "work_of", "wrap"]
