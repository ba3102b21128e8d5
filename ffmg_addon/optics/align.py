"""Mirror pose optimisation: tilt and move a mirror, or each segment of one, to put the light
on a detector.

Each part (a whole mirror, a segment, one mirror of an array) is a rigid body with its pose,
a 4×4 local-to-world matrix. The degrees of freedom are offsets from its starting pose M₀:

    M = M₀ · T(x, y, z) · Rz(roll) · Ry(azimuth) · Rx(pitch)

so pitch and azimuth tilt the part about its own local X and Y through its origin (a mirror's
vertex, a segment's centre), roll turns it about its local Z, and x, y, z move it along its
local axes. The light is fixed in the world (a Sun lamp's beam, or the beam along the part's
local −Z at its starting pose), and at every pose it fills the part's aperture as seen along
the beam, on the same pupil lattice: the spot is then a smooth function of the pose, and
``scipy.optimize.least_squares`` minimises the RMS radius of the spot about the target (the
detector's centre) or about its own centroid; the encircled-energy radius (80%) is minimised by
Powell's method. Parts are optimised one at a time: each sees only its own light (segments do
not shade one another here).

Segmentation losses: ``segmentation_losses`` traces all parts together with one beam filling the
whole mirror's footprint and counts the rays that fall through the gaps; the fill factor is the
parts' area seen along the beam over the area of the footprint's convex hull.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .detector import intersect_plane, plane_basis
from .errors import OpticsError
from .mesh_trace import MeshTracer
from .sources import Source, aperture_for_points, aperture_for_surface, default_sources, make_rays
from .trace import trace, trace_surface, transform_directions, transform_points

DOFS = ("PITCH", "AZIMUTH", "ROLL", "X", "Y", "Z")
DEFAULT_DOFS = ("PITCH", "AZIMUTH")
OBJECTIVES = (
    ("TARGET", "RMS about the target", "RMS radius of the spot about the detector's centre"),
    ("CENTROID", "RMS about the centroid", "RMS radius of the spot about its own centroid (sharpest, wherever)"),
    ("ENCIRCLED", "Encircled energy 80%", "Radius about the centroid that holds 80% of the rays"),
)
OBJECTIVE_IDS = tuple(o[0] for o in OBJECTIVES)
ANGLES = ("PITCH", "AZIMUTH", "ROLL")


@dataclass
class MirrorPart:
    """A rigid mirror part: an exact ``surface`` (MirrorSurface, local frame) or a mesh (``vertices``
    in its local frame, ``faces``, local vertex ``normals`` or None for flat faces), and its pose."""

    matrix: np.ndarray
    surface: object = None
    vertices: np.ndarray | None = None
    faces: np.ndarray | None = None
    normals: np.ndarray | None = None
    name: str = "mirror"

    def check(self) -> None:
        m = np.asarray(self.matrix, dtype=float)
        if m.shape != (4, 4) or not np.all(np.isfinite(m)) or abs(np.linalg.det(m[:3, :3])) < 1e-300:
            raise OpticsError(f"The pose of {self.name} is not a finite, invertible transform")
        if self.surface is None and (self.vertices is None or self.faces is None or len(self.faces) == 0):
            raise OpticsError(f"{self.name} has no surface and no faces: there is nothing to align")
        if self.surface is not None:
            self.surface.validate()

    @property
    def size(self) -> float:
        """The part's diameter (its scale for shifts and for rays that miss)."""
        if self.surface is not None:
            return float(self.surface.aperture)
        v = np.asarray(self.vertices, dtype=float)
        return float(np.linalg.norm(np.ptp(v, axis=0)))


def pose(start, dofs, values) -> np.ndarray:
    """M₀ · T(x, y, z) · Rz(roll) · Ry(azimuth) · Rx(pitch) for the offsets ``values`` (degrees, local units)."""
    v = dict(zip(dofs, np.asarray(values, dtype=float)))
    p, a, r = (np.radians(v.get(k, 0.0)) for k in ANGLES)
    cx, sx, cy, sy, cz, sz = np.cos(p), np.sin(p), np.cos(a), np.sin(a), np.cos(r), np.sin(r)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    local = np.eye(4)
    local[:3, :3] = rz @ ry @ rx
    local[:3, 3] = [v.get("X", 0.0), v.get("Y", 0.0), v.get("Z", 0.0)]
    return np.asarray(start, dtype=float) @ local


@dataclass
class SpotStats:
    """A spot on the detector, in the plane's coordinates about the target."""

    rms_target: float  # RMS distance from the target
    rms_centroid: float  # RMS distance from the centroid
    geometric_radius: float  # largest distance from the centroid
    ee50: float  # radius about the centroid holding 50% of the rays that arrive
    ee80: float
    centroid: np.ndarray  # (3,) world
    arrived: int  # rays that reach the plane
    rays: int  # rays sent

    def as_dict(self) -> dict:
        out = {k: float(getattr(self, k)) for k in ("rms_target", "rms_centroid", "geometric_radius", "ee50", "ee80")}
        out.update(centroid=[float(x) for x in self.centroid], arrived=int(self.arrived), rays=int(self.rays))
        return out


def spot_stats(q, arrived_mask, point, normal, target_q=(0.0, 0.0)) -> SpotStats:
    """Statistics of plane points q (N×2, about the plane's point); only ``arrived_mask`` rows count."""
    q = np.asarray(q, dtype=float)[np.asarray(arrived_mask, dtype=bool)]
    n_all = len(arrived_mask)
    if len(q) == 0:  # no light on the detector (yet): every radius infinite
        inf = float("inf")
        return SpotStats(inf, inf, inf, inf, inf, np.full(3, np.nan), 0, n_all)
    c = q.mean(axis=0)
    r = np.hypot(q[:, 0] - c[0], q[:, 1] - c[1])
    rt = np.hypot(q[:, 0] - target_q[0], q[:, 1] - target_q[1])
    u, w, _ = plane_basis(normal)
    return SpotStats(
        rms_target=float(np.sqrt(np.mean(rt**2))),
        rms_centroid=float(np.sqrt(np.mean(r**2))),
        geometric_radius=float(r.max()),
        ee50=float(np.quantile(r, 0.5)),
        ee80=float(np.quantile(r, 0.8)),
        centroid=np.asarray(point, dtype=float) + c[0] * u + c[1] * w,
        arrived=len(q),
        rays=n_all,
    )


class _PartModel:
    """The spot of one part as a function of its pose offsets."""

    def __init__(self, part, sources, point, normal, dofs, rays, sampling, seed, max_bounces):
        self.part, self.dofs = part, tuple(dofs)
        self.start = np.asarray(part.matrix, dtype=float)
        self.sources = sources
        self.point = np.asarray(point, dtype=float)
        n = np.asarray(normal, dtype=float)
        self.normal = n / np.linalg.norm(n)
        self.u, self.w, _ = plane_basis(self.normal)
        self.rays, self.sampling, self.seed, self.max_bounces = int(rays), sampling, int(seed), int(max_bounces)
        if part.surface is not None:
            self.aperture = aperture_for_surface(part.surface)
            self.tracer = None
        else:
            self.aperture = aperture_for_points(np.asarray(part.vertices, dtype=float))
            self.tracer = MeshTracer(part.vertices, part.faces, part.normals).intersector()
        # A ray that misses the part or never reaches the plane costs as much as landing this far off.
        self.penalty = float(np.linalg.norm(self.point - self.start[:3, 3])) + part.size

    def trace(self, values):
        """(plane coordinates N×2, arrived N) at the pose offsets ``values``."""
        m = pose(self.start, self.dofs, values)
        rays = make_rays(self.aperture, default_sources(self.rays, self.sources, m), self.sampling, self.seed)
        if self.tracer is None:
            res = trace_surface(self.part.surface, rays.origins, rays.directions, self.max_bounces)
        else:
            res = trace(self.tracer, rays.origins, rays.directions, self.max_bounces)
        hit = transform_points(m, res.hit)
        d = transform_directions(m, res.direction)
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        _, x, forward = intersect_plane(np.where(res.valid[:, None], hit, 0.0), d, self.point, self.normal)
        arrived = res.valid & forward
        rel = x - self.point
        q = np.stack([rel @ self.u, rel @ self.w], axis=1)
        self.away = None
        if not arrived.all():  # how far from the target the strays head: |d − unit(target − hit)|
            to = self.point - hit[~arrived]
            to /= np.maximum(np.linalg.norm(to, axis=1, keepdims=True), 1e-300)
            self.away = np.linalg.norm(d[~arrived] - to, axis=1)
        return q, arrived, res.valid

    def residuals(self, values, objective):
        """Per ray its spot's offset from the target (or centroid), scaled so ½‖r‖² = ½ RMS².

        A ray that hits the part but turns away from the plane costs ``penalty`` and more the
        farther from the target it heads (so a part that sends no light to the plane yet still
        has a way downhill); a ray that misses the part (at a mesh's ragged edge) carries no light
        and costs nothing, so the residuals do not jump as edge rays come and go."""
        q, arrived, hit = self.trace(values)
        if objective == "CENTROID" and arrived.any():
            q = q - q[arrived].mean(axis=0)
        q = np.where(arrived[:, None], q, 0.0)
        if self.away is not None:
            stray = hit[~arrived]
            q[np.flatnonzero(~arrived)[stray], 0] = self.penalty * (1 + self.away[stray])
        return q.ravel() / np.sqrt(max(1, int(hit.sum())))

    def ee80(self, values):
        q, arrived, hit = self.trace(values)
        if arrived.sum() < 2:
            return 10 * self.penalty
        c = q[arrived].mean(axis=0)
        r = np.where(arrived, np.hypot(q[:, 0] - c[0], q[:, 1] - c[1]), 10 * self.penalty)
        return float(np.quantile(r[hit], 0.8))

    def stats(self, values) -> SpotStats:
        q, arrived, _ = self.trace(values)
        return spot_stats(q, arrived, self.point, self.normal)


@dataclass
class PartResult:
    name: str
    start: np.ndarray  # the starting pose
    matrix: np.ndarray  # the optimised pose
    values: dict  # the offsets found, by degree of freedom (degrees, local units)
    steps: list  # poses from the start to the optimum, one per improving step
    before: SpotStats
    after: SpotStats
    evaluations: int
    message: str


@dataclass
class AlignResult:
    parts: list
    before: SpotStats  # every part's light together
    after: SpotStats
    losses: dict = field(default_factory=dict)


def _check(dofs, objective, rays, max_tilt, point, normal):
    dofs = tuple(dofs)
    unknown = [d for d in dofs if d not in DOFS]
    if not dofs or unknown or len(set(dofs)) != len(dofs):
        raise OpticsError(f"Choose one or more distinct degrees of freedom from {', '.join(DOFS)}, got {dofs}")
    if objective not in OBJECTIVE_IDS:
        raise OpticsError(f"Unknown objective {objective!r}; expected one of {', '.join(OBJECTIVE_IDS)}")
    if not 16 <= int(rays) <= 1_000_000:
        raise OpticsError(f"Optimising needs 16 to 1,000,000 rays per part, got {rays}")
    if not (np.isfinite(max_tilt) and 0 < max_tilt <= 90):
        raise OpticsError(f"The largest tilt must be above 0° and at most 90°, got {max_tilt}")
    p, n = np.asarray(point, dtype=float), np.asarray(normal, dtype=float)
    if p.shape != (3,) or n.shape != (3,) or not (np.all(np.isfinite(p)) and np.all(np.isfinite(n))):
        raise OpticsError("The detector's point and normal must be finite 3-vectors")
    if np.linalg.norm(n) == 0:
        raise OpticsError("The detector has no normal (a flat or zero-scaled plane)")
    return dofs


def world_beam(matrix, ray_count: int) -> Source:
    """The beam along a pose's local −Z, fixed in the world (the light when there is no lamp)."""
    d = -np.asarray(matrix, dtype=float)[:3, 2]
    n = float(np.linalg.norm(d))
    if not np.isfinite(n) or n == 0:
        raise OpticsError("The mirror's transform has no local Z axis (a zero scale)")
    return Source(int(ray_count), world_direction=tuple(d / n), replaces_axis=True)


def _combined(models, values):
    qs, arr, _ = zip(*(m.trace(v) for m, v in zip(models, values)))
    m0 = models[0]
    return spot_stats(np.concatenate(qs), np.concatenate(arr), m0.point, m0.normal)


def align(
    parts,
    point,
    normal,
    sources=None,
    dofs=DEFAULT_DOFS,
    objective: str = "TARGET",
    rays: int = 2000,
    max_tilt: float = 15.0,
    max_shift: float | None = None,
    sampling: str = "SQUARE",  # a lattice symmetric about the aperture's centre: no bias in the centroid
    seed: int = 0,
    max_bounces: int = 4,
    max_evaluations: int = 400,
) -> AlignResult:
    """Pose every part (MirrorPart) to bring its light onto the detector plane (``point``, ``normal``;
    the target is ``point``). ``sources``: world-fixed Sources (a Sun lamp first); None lights the
    parts along the first part's local −Z at its starting pose. Tilts are bounded to ±``max_tilt``
    degrees and shifts to ±``max_shift`` (default: each part's diameter) about the starting pose."""
    from scipy.optimize import least_squares, minimize

    parts = list(parts)
    if not parts:
        raise OpticsError("There is no mirror to align")
    dofs = _check(dofs, objective, rays, max_tilt, point, normal)
    for p in parts:
        p.check()
    if sources is None:
        sources = [world_beam(parts[0].matrix, rays)]
    sources = [s if s.world_direction is None else _with_count(s, rays) for s in sources]
    models = [_PartModel(p, sources, point, normal, dofs, rays, sampling, seed, max_bounces) for p in parts]
    zero = np.zeros(len(dofs))
    before = _combined(models, [zero] * len(models))
    results, found = [], []
    for part, model in zip(parts, models):
        shift = part.size if max_shift is None else float(max_shift)
        if not (np.isfinite(shift) and shift > 0):
            raise OpticsError(f"The largest shift must be a positive length, got {max_shift}")
        bound = np.array([max_tilt if d in ANGLES else shift for d in dofs])
        scale = np.array([1.0 if d in ANGLES else shift / 100 for d in dofs])
        history = []  # (cost, values) of every evaluation

        def cost_of(x, model=model, history=history):
            r = model.residuals(x, objective if objective != "ENCIRCLED" else "TARGET")
            history.append((float(r @ r), np.array(x, dtype=float)))
            return r

        if objective == "ENCIRCLED":

            def scalar(x, model=model, history=history):
                f = model.ee80(x)
                history.append((f, np.array(x, dtype=float)))
                return f

            # Powell needs no gradient of this piecewise quantity; start from the RMS optimum.
            first = least_squares(cost_of, zero, bounds=(-bound, bound), x_scale=scale, max_nfev=max_evaluations)
            out = minimize(
                scalar,
                first.x,
                method="Powell",
                bounds=list(zip(-bound, bound)),
                options={"maxfev": max_evaluations, "xtol": 1e-6, "ftol": 1e-9},
            )
            x, message = out.x, str(out.message)
        else:
            out = least_squares(
                cost_of,
                zero,
                bounds=(-bound, bound),
                x_scale=scale,
                method="trf",
                ftol=1e-12,
                xtol=1e-12,
                gtol=1e-12,
                max_nfev=max_evaluations,
            )
            x, message = out.x, str(out.message)
        if not np.all(np.isfinite(x)):
            raise OpticsError(f"The optimisation of {part.name} went astray (non-finite pose)")
        steps = _steps(history, model.start, dofs, x)
        found.append(x)
        results.append(
            PartResult(
                name=part.name,
                start=model.start,
                matrix=pose(model.start, dofs, x),
                values={d: float(v) for d, v in zip(dofs, x)},
                steps=steps,
                before=model.stats(zero),
                after=model.stats(x),
                evaluations=len(history),
                message=message,
            )
        )
    after = _combined(models, found)
    return AlignResult(results, before, after)


def _with_count(source: Source, rays: int) -> Source:
    return Source(
        int(rays),
        source.field_angle,
        source.azimuth,
        source.angular_diameter,
        source.world_direction,
        source.replaces_axis,
    )


def _steps(history, start, dofs, final, tol: float = 1e-7):
    """The poses of the evaluations that lowered the cost (each a step of the optimiser's path),
    ending at the optimum; near-repeats (finite-difference probes) are left out."""
    out, best, last = [np.asarray(start, dtype=float)], np.inf, np.zeros(len(dofs))
    for cost, x in history:
        if cost < best:
            best = cost
            if np.max(np.abs(x - last)) > tol * max(1.0, float(np.max(np.abs(x)))):
                out.append(pose(start, dofs, x))
                last = x
    final_pose = pose(start, dofs, final)
    if not np.allclose(out[-1], final_pose, rtol=0, atol=1e-12):
        out.append(final_pose)
    return out


def segmentation_losses(parts, sources=None, rays: int = 20000, seed: int = 0, frame=None) -> dict:
    """Rays lost in the gaps between mesh parts, and the fill factor.

    One beam fills the footprint of all the parts together, seen along the beam (the convex
    hull of their vertices projected across it, in ``frame``'s axes; default the first part's
    pose); ``gap_loss`` is the fraction of its rays that hit no part. ``fill_factor`` is the
    parts' summed area projected across the beam over the hull's area (overlaps count twice)."""
    from scipy.spatial import ConvexHull, QhullError

    parts = [p for p in parts if p.surface is None]
    if not parts:
        return {}
    frame = np.asarray(parts[0].matrix if frame is None else frame, dtype=float)
    if sources is None:
        sources = [world_beam(frame, rays)]
    inv = np.linalg.inv(frame)
    verts, faces, normals, base = [], [], [], 0
    for p in parts:
        to_frame = inv @ np.asarray(p.matrix, dtype=float)
        v = transform_points(to_frame, np.asarray(p.vertices, dtype=float))
        verts.append(v)
        faces.append(np.asarray(p.faces) + base)
        if p.normals is not None:
            n = transform_directions(to_frame, np.asarray(p.normals, dtype=float))
        else:
            n = np.zeros_like(v)
        normals.append(n)
        base += len(v)
    v, f, n = np.concatenate(verts), np.concatenate(faces), np.concatenate(normals)
    (src,) = default_sources(rays, [_with_count(sources[0], rays)], frame)[:1]
    d = src.direction
    # The footprint across the beam: coordinates on two axes perpendicular to it.
    u, w, _ = plane_basis(d)
    xy = np.stack([v @ u, v @ w], axis=1)
    try:
        hull_area = float(ConvexHull(xy).volume)
    except QhullError:
        return {}
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    projected = np.abs(np.cross(b - a, c - a) @ d) / 2
    fill = float(projected.sum() / hull_area)
    # Rays through the footprint along d: an aperture in a frame whose −Z is the beam.
    basis = np.stack([u, w, -d], axis=1)  # columns: beam frame axes in the mirror frame
    local = v @ basis
    ap = aperture_for_points(local)
    rs = make_rays(ap, [Source(int(rays))], "RANDOM", seed)
    o, dirs = rs.origins @ basis.T, rs.directions @ basis.T
    tracer = MeshTracer(v, f, n if np.any(n) else None).intersector()
    res = trace(tracer, o, dirs, 1)
    return {"fill_factor": fill, "gap_loss": float(1.0 - res.valid.mean()), "rays": int(len(o))}
