"""One call from a mirror to its focal body: sources → trace → records → grid → focal body.

``cast(mirror, params, extra_sources, box, intersector)`` is that call: ``mirror`` is an exact
``MirrorSurface`` (with its 4×4 object-to-world ``matrix``) or a world-space ``MeshMirror``;
``intersector`` traces a mesh (the core's numpy tracer when None; Blender passes its BVHTree).
The settings are checked once and the surface validated once. ``trace_mirror`` stops at the
world-space records (what the detector needs). ``cast_surface`` and ``cast_mesh`` are the two
cases spelled out. The beam is built in the mirror's local frame, along local −Z.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import partial

import numpy as np

from .errors import OpticsError
from .grid import DensityGrid, FocalBody, convergence_bounds, density_floor, fitted_density, focal_body
from .mesh_trace import MeshTracer
from .params import RayParams
from .rebounce import MirrorBound
from .records import RayRecords
from .sources import aperture_for_points, aperture_for_surface, default_sources, make_rays
from .threads import on_threads, two_cores
from .trace import (
    TRACE_BLOCK,
    JoinedTrace,
    exact_similarity,
    result_to_world,
    similarity_scale,
    trace,
    trace_surface,
    trace_surface_into,
    transform_directions,
    transform_points,
)
from .traversal import check_memory

# Rays are traced, and binned, CHUNK_RAYS at a time, so what stays per ray is its record:
# origin, hit, direction (3 × 24 B), valid, source, segment, bounces (1 + 4 + 4 + 8 B), its
# hit points (24 B each; one per bounce seen, widened only when a ray bounces again, after
# a fresh check) and 8 B for the grid's bounds; generating the beam briefly needs ~160 B.
# Each chunk's working arrays (tracing, binning) take WORK_BYTES_PER_RAY per chunk ray.
BYTES_PER_RAY = 160
RECORD_BYTES_PER_RAY = 24 * 3 + 1 + 4 + 4 + 8 + 8
PATH_BYTES_PER_HIT = 24
CHUNK_RAYS = 1 << 18
WORK_BYTES_PER_RAY = 1536


def tracing_bytes(total: int, path_width: int = 1) -> float:
    """Memory to trace and bin ``total`` rays whose records hold ``path_width`` hits each."""
    per_ray = max(BYTES_PER_RAY, RECORD_BYTES_PER_RAY + PATH_BYTES_PER_HIT * path_width)
    return float(total) * per_ray + min(total, CHUNK_RAYS) * float(WORK_BYTES_PER_RAY)


@dataclass
class CastResult:
    records: RayRecords
    density: DensityGrid
    body: FocalBody
    stats: dict = field(default_factory=dict)

    @property
    def path(self) -> str:
        """How the mirror was traced: 'analytic', or the intersector's name."""
        return self.stats.get("path", "")


@dataclass
class MeshMirror:
    """A mirror given as world-space triangles.

    ``vertices`` (V×3) and ``faces`` (F×3) in world space, ``normals`` per vertex (V×3, world;
    None: flat faces), ``segment`` per face (None: all 0), ``local_vertices`` (the mirror's
    vertices in its own frame, which set the beam's footprint) and ``matrix`` (local to world)."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray | None = None
    segment: np.ndarray | None = None
    local_vertices: np.ndarray | None = None
    matrix: np.ndarray | None = None
    name: str = "The mirror"
    faceted: float = 0.0  # fraction of triangles shaded flat on a curved surface (mesh_trace.faceted_fraction)

    def check(self) -> None:
        if len(self.faces) == 0:
            raise OpticsError(f"{self.name} has no faces: there is nothing for the light to hit")
        local_frame(self.matrix)  # refuses a singular transform

    def local(self) -> np.ndarray:
        if self.local_vertices is not None:
            return np.asarray(self.local_vertices, dtype=float)
        return transform_points(local_frame(self.matrix), np.asarray(self.vertices, dtype=float))


def trace_mirror(mirror, params: RayParams | None = None, extra_sources=(), intersector=None, matrix=None):
    """(world-space RayRecords, path) of a MirrorSurface (local frame; ``matrix`` to world) or a
    MeshMirror (traced by ``intersector``, a trace.trace() intersector named by its ``name``
    attribute, or by the core's numpy tracer when None)."""
    params = params or RayParams()
    if isinstance(mirror, MeshMirror):
        mirror.check()
        if intersector is None:
            tracer = MeshTracer(
                mirror.vertices,
                mirror.faces,
                mirror.normals,
                mirror.segment,
                max_memory_mb=params.max_memory_mb,
            )
            intersector, path = tracer.intersector(), "mesh (numpy)"
        else:
            path = getattr(intersector, "name", "mesh")
        # Reflected rays that provably cannot meet the mirror again are not traced again.
        bound = MirrorBound.build(np.asarray(mirror.vertices, dtype=float), np.asarray(mirror.faces))
        records = trace_mesh_world(intersector, mirror.local(), mirror.matrix, params, extra_sources, bound)
        return records, path
    return trace_surface_world(mirror, matrix, params, extra_sources), "analytic"


def cast(mirror, params: RayParams | None = None, extra_sources=(), box=None, intersector=None, matrix=None):
    """The focal body of a mirror (see ``trace_mirror``): CastResult with the world-space records,
    the density grid, the focal body and the stats (``path`` says how it was traced)."""
    params = params or RayParams()
    t0 = time.perf_counter()
    records, path = trace_mirror(mirror, params, extra_sources, intersector, matrix)
    stats = {"path": path}
    if isinstance(mirror, MeshMirror):
        stats["faceted_fraction"] = float(mirror.faceted)
    return _finish(records, params, box, stats, t0)


def check_params(params: RayParams, extra_sources=()) -> int:
    """Validate the settings; return the total ray count (refusing one too big for memory)."""
    from ..params import validate

    problems = validate(params)
    if problems:
        raise OpticsError("; ".join(problems))
    extra_sources = list(extra_sources)
    axis = 0 if extra_sources and extra_sources[0].replaces_axis else int(params.ray_count)  # a lamp replaces it
    total = axis + sum(int(s.ray_count) for s in extra_sources)
    check_memory(tracing_bytes(total), f"Tracing {total:,} rays", params.max_memory_mb)
    return total


def trace_in_chunks(origins, directions, source, trace_chunk, max_memory_mb: float, chunk: int = CHUNK_RAYS):
    """RayRecords of all rays, traced ``chunk`` at a time by ``trace_chunk(o, d) → (TraceResult, o)``.

    ``trace_chunk`` may map to world space and returns the origins to record. The records
    reuse ``origins`` and ``directions`` (overwritten in place). Their ``path`` is as wide
    as the most bounces seen; widening it is checked against ``max_memory_mb`` first.
    """
    n = len(origins)
    if 0 < n <= chunk:  # one piece: the trace's own arrays become the records
        res, o_rec = trace_chunk(origins, directions)
        width = res.path.shape[1]
        seen = int(res.bounces.max()) if len(res.bounces) else 0
        w = max(1, min(width, seen))
        if w > 1:
            check_memory(tracing_bytes(n, w), f"Recording {w} bounces of {n:,} rays", max_memory_mb)
        records = RayRecords.from_trace(o_rec, source, res)
        if w < width:  # keep only the bounces seen
            records.path = res.path[:, :w].copy()
        return records
    hit = np.full((n, 3), np.nan)
    valid = np.zeros(n, dtype=bool)
    segment = np.full(n, -1, dtype=np.int32)
    bounces = np.zeros(n, dtype=np.int64)
    path = np.full((n, 1, 3), np.nan)
    for start in range(0, n, chunk):
        sl = slice(start, min(start + chunk, n))
        res, o_rec = trace_chunk(origins[sl], directions[sl])
        width = res.path.shape[1]
        seen = int(res.bounces.max()) if len(res.bounces) else 0
        if seen > path.shape[1]:
            grown = min(width, seen)
            check_memory(
                tracing_bytes(n, grown),
                f"Recording {grown} bounces of {n:,} rays",
                max_memory_mb,
            )
            wider = np.full((n, grown, 3), np.nan)
            wider[:, : path.shape[1]] = path
            path = wider
        w = min(width, path.shape[1])
        path[sl, :w] = res.path[:, :w]
        hit[sl], valid[sl], segment[sl], bounces[sl] = res.hit, res.valid, res.segment, res.bounces
        origins[sl] = o_rec
        directions[sl] = res.direction
    return RayRecords(
        origin=origins,
        hit=hit,
        direction=directions,
        valid=valid,
        source=np.asarray(source, dtype=np.int32),
        segment=segment,
        bounces=bounces,
        path=path,
    )


def _finish(records, params, box, stats, t0):
    t1 = time.perf_counter()
    if not records.valid.any():
        raise OpticsError("No ray hit the mirror: check that the light falls on its reflecting side")
    lo, hi = box if box is not None else convergence_bounds(records, params.grid_padding)
    floor = density_floor(len(records), params.min_density)
    # A given box is the user's; the automatic one grows until it holds every cell at the floor.
    dg, grown, clipped = fitted_density(records, lo, hi, params, floor, grow=box is None)
    grid = dg.grid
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
        grid_grown=grown,
        grid_clipped=clipped,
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
        default_sources(params.ray_count, extra_sources, m),
        params.sampling,
        params.seed,
    )

    def chunk(o, d):
        o, d = transform_points(m, o), transform_directions(m, d)
        return trace(intersector, o, d, params.max_bounces, cannot_return=bound), o

    return trace_in_chunks(rays.origins, rays.directions, rays.source, chunk, params.max_memory_mb)


# The exact surface is traced on two threads (numpy releases the GIL in its loops) for at least
# this many rays: each half is traced alone, the results joined (the one-thread trace to rounding).
THREAD_MIN_RAYS = 100_000


def _trace_surface_parallel(surface, o, d, max_bounces):
    n = len(o)
    if n < THREAD_MIN_RAYS or not two_cores():
        return trace_surface(surface, o, d, max_bounces)
    # Each thread traces its half block by block, writing into the joined arrays itself.
    surface.validate()
    o, d = np.asarray(o, dtype=float), np.asarray(d, dtype=float)
    joined = JoinedTrace(n)
    half = -(-n // 2 // TRACE_BLOCK) * TRACE_BLOCK  # the halves meet at a block boundary
    halves = [range(0, half, TRACE_BLOCK), range(half, n, TRACE_BLOCK)]
    on_threads([partial(trace_surface_into, joined, surface, o, d, max_bounces, r) for r in halves], name="ffmg-trace")
    return joined.result()


def trace_surface_world(surface, matrix=None, params: RayParams | None = None, extra_sources=()):
    """World-space RayRecords of the exact surface (traced in its local frame)."""
    params = params or RayParams()
    check_params(params, extra_sources)
    surface.validate()
    rays = make_rays(
        aperture_for_surface(surface),
        default_sources(params.ray_count, extra_sources, matrix),
        params.sampling,
        params.seed,
    )
    world = matrix is not None and not np.array_equal(np.asarray(matrix, dtype=float), np.eye(4))
    if world and similarity_scale(matrix) is None:
        raise OpticsError("The mirror's transform scales unevenly or shears: apply its scale first")

    def chunk(o, d):
        res = _trace_surface_parallel(surface, o, d, params.max_bounces)
        if world:
            return result_to_world(res, matrix), transform_points(exact_similarity(matrix), o)
        return res, o

    return trace_in_chunks(rays.origins, rays.directions, rays.source, chunk, params.max_memory_mb)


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
