"""The wave focal body: the intensity of the light on the ray density's own grid.

``wave_cast(mirror, params, wave, …)`` traces the mirror as ``cast`` does (the same grid, the same
ray counts), then computes the diffraction intensity (``wave``) at every cell centre:

* a mirror traced on its exact surface, lit only by the on-axis beam: ``wave.intensity`` on the
  surface itself (the radial integral, or the pupil lattice for the trough), in the mirror's frame;
* anything else (a mesh, off-axis sources, a Sun lamp in place of the on-axis beam):
  ``wave.ray_intensity``, the traced rays summed with their path lengths. A source of angular size
  (a lamp's Angle) is refused: it is incoherent across its disc. The sum costs points × rays;
  past ``MAX_RAY_WORK`` a random beam is thinned to an even subset (still a random sample: its
  noise floor, about 1 / rays of the peak, is reported), and a lattice beam, which thinning would
  turn into a coarser lattice with ghost orders, is refused.

The wave focal body is the cells at or above ``intensity_floor`` × the grid's brightest cell, with
each cell's intensity and its ray count side by side. Cells sample the intensity at their centres:
a pattern finer than the cells (a perfect focus seen on a coarse grid) falls between them, so
``cell_over_airy`` is reported, and the FOCUS box is sized to the pattern. ``axis_slices`` gives
the intensity on the two planes through the mirror's axis (its local XZ and YZ), at the grid's cell
size, to look at as images.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..mirrors import MirrorSurface
from .cast import CastResult, cast
from .errors import OpticsError
from .params import RayParams, WaveParams
from .trace import exact_similarity, similarity_scale, transform_points
from .wave import airy_radius, diffraction_box, intensity, radial_error, ray_intensity, ray_phase_step

# Point × sample evaluations allowed, each about 1 µs for the ring integral (three Bessel functions
# and a complex exponential) and 70 ns for a ray's wavelet, measured on this project's 2-core machine:
# a minute or two of work either way.
MAX_WORK = 1.0e8
MAX_RAY_WORK = 5.0e8
MIN_RAYS = 1000  # fewer rays than this would leave a noise floor above 0.1% of the peak
MAX_SLICE_SIDE = 1024  # pixels of an axis slice along each side


@dataclass
class WaveCast:
    cast: CastResult
    intensity: np.ndarray  # grid.shape, normalised (a perfect mirror's peak is 1)
    centers: np.ndarray  # (N, 3) world cell centres of the wave focal body
    body_intensity: np.ndarray  # (N,)
    body_density: np.ndarray  # (N,) rays through each of those cells
    stats: dict = field(default_factory=dict)
    evaluate: object = None  # world points → intensity, as the grid was computed (for slices)


def _local_frame(matrix):
    m = np.eye(4) if matrix is None else exact_similarity(matrix)
    scale = similarity_scale(m)
    if scale is None:
        raise OpticsError("The mirror's transform scales unevenly or shears: apply its scale first")
    return m, scale


def _corners(lo, hi):
    """The 8 corners of the box [lo, hi]."""
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def focus_box(surface: MirrorSurface, matrix, wavelength: float, resolution: int):
    """The world-space box (lo, hi) around the diffraction box of the mirror's focus, padded so
    that make_grid gives an odd number of cells across every side but the longest: the axis then
    runs through cell centres, not along cell walls (where a perfect focus would fall between
    four cells)."""
    m, scale = _local_frame(matrix)
    lo, hi = diffraction_box(surface, wavelength / scale)
    world = transform_points(m, _corners(lo, hi))
    lo, hi = world.min(axis=0), world.max(axis=0)
    ext, centre = hi - lo, (lo + hi) / 2
    longest = int(np.argmax(ext))
    cell = ext[longest] / max(1, int(resolution))
    for i in range(3):
        if i != longest:
            n = max(1, int(np.ceil(ext[i] / cell - 1e-9)))
            n += 1 - n % 2
            ext[i] = (n - 0.5) * cell  # make_grid rounds this up to n cells
    return centre - ext / 2, centre + ext / 2


def _thinned(records, keep: int):
    """An even subset of ``keep`` of the valid rays of each source (in proportion), as RayRecords."""
    from .records import RayRecords

    valid = np.flatnonzero(records.valid)
    step = len(valid) / keep
    pick = valid[np.floor(np.arange(keep) * step).astype(np.int64)]
    return RayRecords(
        *(getattr(records, k)[pick] for k in ("origin", "hit", "direction", "valid", "source", "segment")),
        bounces=None if records.bounces is None else records.bounces[pick],
        path=None if records.path is None else records.path[pick],
    )


def _evaluator(mirror, matrix, wavelength, params: RayParams, records, n_points: int, stats: dict, on_axis=True):
    """A function world points → intensity, the method chosen as the module notes say (``on_axis``:
    the default beam alone lights the mirror, no other source and no lamp in its place)."""
    m, scale = _local_frame(matrix)
    inv = np.linalg.inv(m)
    exact = isinstance(mirror, MirrorSurface)
    if exact and on_axis:
        lam_local = wavelength / scale
        stats["wave_method"] = "surface (radial integral)" if mirror.shape != "CYLINDRICAL" else "surface (pupil)"

        def surface_intensity(points):
            local = transform_points(inv, points)
            if mirror.shape != "CYLINDRICAL":
                err = float(radial_error(mirror, local).max(initial=0.0))
                stats["radial_error"] = max(stats.get("radial_error", 0.0), err)
            return intensity(mirror, lam_local, local, max_work=MAX_WORK)

        return surface_intensity
    # The rays' own sum, about the mirror's axis (its local +Z through its vertex).
    if exact:
        f = mirror.paraxial_focus * scale
    else:
        f = _mesh_focal_length(mirror, m)
    axis = m[:3, 2] / np.linalg.norm(m[:3, 2])
    rays = int(np.count_nonzero(records.valid))
    budget = int(MAX_RAY_WORK // max(n_points, 1))
    if rays > budget:
        if params.sampling != "RANDOM":
            raise OpticsError(
                f"Summing {rays:,} rays at {n_points:,} points is too much work, and a {params.sampling.lower()} "
                "beam cannot be thinned (a coarser lattice shows ghost images): lower the ray count or the grid "
                "resolution, or sample the beam at random"
            )
        if budget < MIN_RAYS:
            raise OpticsError(
                f"{n_points:,} points leave room for only {budget:,} rays in the sum: lower the grid resolution"
            )
        records = _thinned(records, budget)
        rays = budget
    stats["wave_method"] = "rays (summed with their path lengths)"
    stats["rays_summed"] = rays
    if params.sampling == "RANDOM":
        stats["noise_floor"] = 1.0 / max(1, rays // max(1, len(np.unique(records.source))))
    else:
        stats["lattice_resolved"] = None  # filled in by wave_cast from the grid's points

    def summed(points):
        return ray_intensity(records, wavelength, points, f, m[:3, 3], axis)

    return summed


def _mesh_focal_length(mesh, matrix) -> float:
    """A mesh's focal length: where its on-axis rays nearest the axis cross it (their paraxial
    focus, from the inner tenth of the pupil), measured from the mirror's vertex (its origin)."""
    from .detector import paraxial_focus

    origin = matrix[:3, 3]
    focus, _, _ = paraxial_focus(mesh, matrix)
    f = float(np.linalg.norm(np.asarray(focus) - origin))
    if not np.isfinite(f) or f <= 0:
        raise OpticsError("Could not find the mesh's focus: its rays do not converge along its local +Z")
    return f


def wave_cast(
    mirror,
    params: RayParams,
    wave: WaveParams,
    extra_sources=(),
    intersector=None,
    matrix=None,
    metres_per_unit: float = 1.0,
) -> WaveCast:
    """Rays, their density grid and the diffraction intensity on it (see the module notes); the
    wavelength is ``wave.wavelength_nm`` in a scene of ``metres_per_unit`` metres per unit."""
    from ..params import validate

    sources = list(extra_sources)
    problems = validate(wave)
    if any(getattr(s, "angular_diameter", 0.0) > 0 for s in sources):
        problems.append(
            "A source with an angular size (a Sun lamp's Angle) is incoherent across its disc, and the wave "
            "optics sums each beam as one wave: set the lamp's Angle to 0"
        )
    if not np.isfinite(metres_per_unit) or metres_per_unit <= 0:
        problems.append(f"The scene's unit scale must be positive, got {metres_per_unit}")
    if problems:
        raise OpticsError("; ".join(problems))
    lam = wave.wavelength(metres_per_unit)
    box, where = None, "rays"
    if wave.wave_grid == "FOCUS":
        if isinstance(mirror, MirrorSurface):
            box, where = focus_box(mirror, matrix, lam, params.grid_resolution), "focus"
        else:
            where = "rays (a mesh has no exact focus)"
    result = cast(mirror, params, sources, box, intersector, matrix)
    grid = result.density.grid
    stats = {
        "wavelength": float(lam),
        "wavelength_nm": float(wave.wavelength_nm),
        "intensity_floor": float(wave.intensity_floor),
        "wave_grid": where,
    }
    t0 = time.perf_counter()
    evaluate = _evaluator(mirror, matrix, lam, params, result.records, grid.size, stats, on_axis=not sources)
    centres = grid.centers(np.arange(grid.size))
    if "lattice_resolved" in stats:
        # A lattice beam is sound only where it resolves the phase (else it shows ghost images).
        step = ray_phase_step(result.records, lam, centres)
        stats["phase_step"] = step
        stats["lattice_resolved"] = bool(step <= np.pi / 2)
    values = evaluate(centres).reshape(grid.shape)
    stats["wave_seconds"] = time.perf_counter() - t0
    peak = float(values.max(initial=0.0))
    if not np.isfinite(peak) or peak <= 0:
        raise OpticsError("No light reaches the grid's cell centres: try the Focus box or a finer grid")
    idx = np.flatnonzero(values.ravel() >= wave.intensity_floor * peak)
    stats.update(
        peak_intensity=peak,
        wave_cells=len(idx),
        cell_over_airy=_cell_over_airy(mirror, matrix, lam, grid.cell),
    )
    return WaveCast(
        result,
        values,
        grid.centers(idx),
        values.ravel()[idx],
        result.density.counts.ravel()[idx].astype(np.int64),
        stats,
        evaluate,
    )


def _cell_over_airy(mirror, matrix, wavelength, cell):
    if not isinstance(mirror, MirrorSurface):
        return None
    _, scale = _local_frame(matrix)
    return float(cell / (airy_radius(mirror, wavelength / scale) * scale))


def axis_slices(wave_cast_result: WaveCast, matrix=None, max_side: int = MAX_SLICE_SIDE):
    """The intensity on the planes through the mirror's axis: {'XZ': …, 'YZ': …}, each a dict with
    ``pixels`` (rows along the axis, bottom row nearest the mirror; columns across it), ``lo``
    (local (across, along) of the first pixel's centre), ``pixel`` (local size) and ``plane``.
    A surface of revolution lit on axis has one slice: its YZ is its XZ."""
    grid = wave_cast_result.cast.density.grid
    m, scale = _local_frame(matrix)
    inv = np.linalg.inv(m)
    local = transform_points(inv, _corners(grid.lo, grid.hi))
    lo, hi = local.min(axis=0), local.max(axis=0)
    pixel = grid.cell / scale
    pixel = max(pixel, float(np.max(hi - lo)) / max_side)
    out = {}
    symmetric = wave_cast_result.stats.get("wave_method", "").startswith("surface (radial")
    for name, across in (("XZ", 0), ("YZ", 1)):
        if symmetric and name == "YZ":
            out[name] = dict(out["XZ"], plane="YZ")
            continue
        n_across = max(1, int(np.ceil((hi[across] - lo[across]) / pixel)))
        n_along = max(1, int(np.ceil((hi[2] - lo[2]) / pixel)))
        a = lo[across] + (np.arange(n_across) + 0.5) * pixel
        z = lo[2] + (np.arange(n_along) + 0.5) * pixel
        A, Z = np.meshgrid(a, z, indexing="xy")  # rows: along the axis
        pts = np.zeros((A.size, 3))
        pts[:, across] = A.ravel()
        pts[:, 2] = Z.ravel()
        values = wave_cast_result.evaluate(transform_points(m, pts)).reshape(A.shape)
        out[name] = {"pixels": values, "lo": (float(a[0]), float(z[0])), "pixel": float(pixel), "plane": name}
    return out
