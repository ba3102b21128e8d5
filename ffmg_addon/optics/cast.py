"""One call from a mirror to its focal body: sources → trace → records → grid → focal body.

The Blender operator (and scripts) call ``cast_surface`` for an exact MirrorSurface or
``cast_mesh`` for any triangle mesh; both take the mirror's 4×4 object-to-world matrix
(the beam is built in the mirror's local frame, along local −Z) and return world-space
records plus the density grid and the focal body.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .errors import OpticsError
from .grid import DensityGrid, FocalBody, convergence_bounds, density_grid, focal_body, make_grid
from .mesh_trace import MeshTracer
from .params import RayParams
from .rebounce import MirrorBound
from .records import RayRecords
from .sources import aperture_for_points, aperture_for_surface, default_sources, make_rays
from .trace import (
    exact_similarity,
    result_to_world,
    trace,
    trace_surface,
    transform_directions,
    transform_points,
)
from .traversal import check_memory

BYTES_PER_RAY = 8 * 3 * 12  # origins, directions, hits, normals, path (4 bounces) and temporaries


@dataclass
class CastResult:
    records: RayRecords
    density: DensityGrid
    body: FocalBody
    stats: dict = field(default_factory=dict)


def check_params(params: RayParams, extra_sources=()) -> int:
    """Validate the settings; return the total ray count (refusing one too big for memory)."""
    from ..params import validate

    problems = validate(params)
    if problems:
        raise OpticsError("; ".join(problems))
    total = int(params.ray_count) + sum(int(s.ray_count) for s in extra_sources)
    check_memory(total * (BYTES_PER_RAY + 24.0 * params.max_bounces), f"Tracing {total:,} rays", params.max_memory_mb)
    return total


def _finish(records, params, box, stats, t0):
    t1 = time.perf_counter()
    if not records.valid.any():
        raise OpticsError("No ray hit the mirror: check that the light falls on its reflecting side")
    lo, hi = box if box is not None else convergence_bounds(records, params.grid_padding)
    grid = make_grid(lo, hi, params.grid_resolution, params.max_memory_mb)
    dg = density_grid(records, grid, params.count_incoming, params.max_memory_mb)
    fb = focal_body(dg.counts, grid, len(records), params.min_density, params.layer_count, params.layer_spacing)
    t2 = time.perf_counter()
    stats.update(
        rays=len(records),
        hits=int(records.valid.sum()),
        hit_fraction=records.hit_fraction,
        max_bounces_seen=int(records.bounces.max()) if records.bounces is not None else 1,
        grid_shape=list(grid.shape),
        cell_size=grid.cell,
        grid_lo=grid.lo.tolist(),
        cells_in_body=len(fb.density),
        density_floor=fb.floor,
        max_density=int(dg.counts.max()),
        trace_seconds=t1 - t0,
        grid_seconds=t2 - t1,
    )
    return CastResult(records, dg, fb, stats)


def cast_surface(surface, matrix=None, params: RayParams | None = None, extra_sources=(), box=None) -> CastResult:
    """Trace the exact surface (local frame) and map everything to world space with ``matrix``."""
    params = params or RayParams()
    t0 = time.perf_counter()
    rec = trace_surface_world(surface, matrix, params, extra_sources)
    return _finish(rec, params, box, {"path": "analytic"}, t0)


def trace_mesh_world(
    intersector, local_points, matrix=None, params: RayParams | None = None, extra_sources=(), bound=None
):
    """Trace a world-space mesh through ``intersector``; the beam runs along the mirror's local −Z.

    ``local_points`` are the mirror's vertices in its local frame (they define the beam's
    footprint); ``matrix`` maps local to world. ``bound`` (rebounce.MirrorBound of the
    world-space mesh, or None) spares re-tracing reflected rays that cannot come back.
    Returns world-space RayRecords.
    """
    params = params or RayParams()
    check_params(params, extra_sources)
    m = np.eye(4) if matrix is None else np.asarray(matrix, dtype=float)
    rays = make_rays(
        aperture_for_points(local_points),
        default_sources(params.ray_count, extra_sources),
        params.sampling,
        params.seed,
    )
    origins = transform_points(m, rays.origins)
    dirs = transform_directions(m, rays.directions)
    res = trace(intersector, origins, dirs, params.max_bounces, cannot_return=bound)
    return RayRecords.from_trace(origins, rays.source, res)


def trace_surface_world(surface, matrix=None, params: RayParams | None = None, extra_sources=()):
    """World-space RayRecords of the exact surface (traced in its local frame)."""
    params = params or RayParams()
    check_params(params, extra_sources)
    surface.validate()
    rays = make_rays(
        aperture_for_surface(surface), default_sources(params.ray_count, extra_sources), params.sampling, params.seed
    )
    res = trace_surface(surface, rays.origins, rays.directions, params.max_bounces)
    origins = rays.origins
    if matrix is not None and not np.array_equal(np.asarray(matrix, dtype=float), np.eye(4)):
        res = result_to_world(res, matrix)  # refuses uneven scale or shear
        origins = transform_points(exact_similarity(matrix), origins)
    return RayRecords.from_trace(origins, rays.source, res)


def local_frame(matrix):
    m = np.eye(4) if matrix is None else np.asarray(matrix, dtype=float)
    try:
        return np.linalg.inv(m)
    except np.linalg.LinAlgError as exc:
        raise OpticsError("The mirror's transform is singular (zero scale on some axis)") from exc


def cast_mesh(
    vertices,
    faces,
    vertex_normals=None,
    segment=None,
    matrix=None,
    params: RayParams | None = None,
    extra_sources=(),
    box=None,
    smooth=True,
) -> CastResult:
    """Trace a world-space triangle mesh with the numpy tracer and build its focal body."""
    params = params or RayParams()
    check_params(params, extra_sources)
    v = np.asarray(vertices, dtype=float)
    inv = local_frame(matrix)
    t0 = time.perf_counter()
    tracer = MeshTracer(v, faces, vertex_normals, segment, smooth, max_memory_mb=params.max_memory_mb)
    bound = MirrorBound.build(v, tracer.faces)
    rec = trace_mesh_world(tracer.intersector(), transform_points(inv, v), matrix, params, extra_sources, bound)
    return _finish(rec, params, box, {"path": "mesh"}, t0)


def cast_records(records, params: RayParams | None = None, box=None, path: str = "", t0=None) -> CastResult:
    """Grid and focal body of records traced elsewhere (e.g. with Blender's BVHTree)."""
    return _finish(records, params or RayParams(), box, {"path": path}, time.perf_counter() if t0 is None else t0)
