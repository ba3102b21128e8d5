"""Exact mirror surfaces and their meshes.

Conventions (DESIGN.md): the vertex is at the local origin, the optical axis is +Z and
the concave side faces +Z. A sphere's centre of curvature is (0, 0, R); a paraboloid is
z = r²/(2R); a conic with constant k is z = c r² / (1 + sqrt(1 − (1 + k) c² r²)), c = 1/R
(k = 0 sphere, k = −1 paraboloid, k < −1 hyperboloid, −1 < k < 0 prolate, k > 0 oblate
ellipsoid); a cylindrical trough is the circular arc z = R − sqrt(R² − x²) extruded
along Y. The rim is at radius D/2 (half-width D/2 for the trough).

Surface normals point to the concave (+Z) side, which is also the outward side of a
thick mirror's front face.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

SHAPES = (
    ("SPHERICAL", "Spherical", "Sphere of radius R; centre of curvature at (0, 0, R)"),
    ("PARABOLIC", "Parabolic", "Paraboloid z = r²/(2R): perfect on-axis focus at R/2"),
    ("CONIC", "Conic", "Conic of revolution with conic constant k (k = 0 sphere, −1 paraboloid)"),
    ("CYLINDRICAL", "Cylindrical", "Trough: a circular arc of radius R in XZ, extruded along Y"),
)
SHAPE_IDS = tuple(s[0] for s in SHAPES)


class MirrorError(ValueError):
    """A mirror definition that cannot exist (the message says why)."""


@dataclass(frozen=True)
class MirrorSurface:
    shape: str = "SPHERICAL"
    radius_of_curvature: float = 2.0
    aperture: float = 1.0
    conic_constant: float = 0.0
    length: float = 0.0  # trough length along Y; 0 means "equal to the aperture"

    # -- definition -----------------------------------------------------------------
    @property
    def k(self) -> float:
        """Effective conic constant (sphere 0, paraboloid −1)."""
        return {"SPHERICAL": 0.0, "PARABOLIC": -1.0, "CYLINDRICAL": 0.0}.get(self.shape, self.conic_constant)

    @property
    def trough_length(self) -> float:
        return self.length if self.length > 0 else self.aperture

    def validate(self) -> None:
        """Raise MirrorError if this surface cannot be built."""
        R, D = self.radius_of_curvature, self.aperture
        if self.shape not in SHAPE_IDS:
            raise MirrorError(f"Unknown mirror shape {self.shape!r}; expected one of {', '.join(SHAPE_IDS)}")
        for name, v in (
            ("radius of curvature", R),
            ("aperture", D),
            ("conic constant", self.conic_constant),
            ("length", self.length),
        ):
            if not np.isfinite(v):
                raise MirrorError(f"The {name} must be a finite number, got {v}")
        if R <= 0:
            raise MirrorError(f"The radius of curvature must be positive, got {R:g}")
        if D <= 0:
            raise MirrorError(f"The aperture must be positive, got {D:g}")
        if self.length < 0:
            raise MirrorError(f"The trough length must not be negative, got {self.length:g}")
        half = D / 2
        if self.shape in ("SPHERICAL", "CYLINDRICAL") and half >= R:
            raise MirrorError(
                f"An aperture of {D:g} is wider than the sphere's diameter allows: it must be "
                f"smaller than 2R = {2 * R:g}"
            )
        if self.shape == "CONIC" and (1 + self.k) > 0 and (1 + self.k) * half**2 >= R**2:
            limit = 2 * R / np.sqrt(1 + self.k)
            raise MirrorError(
                f"A conic with k = {self.k:g} and R = {R:g} closes at an aperture of {limit:g}; "
                f"the aperture {D:g} must be smaller"
            )

    # -- geometry -------------------------------------------------------------------
    def sag(self, x, y):
        """Surface height z at (x, y) (arrays broadcast)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        R = self.radius_of_curvature
        if self.shape == "CYLINDRICAL":
            return x**2 / (R + np.sqrt(R**2 - x**2)) + 0.0 * y
        r2 = x**2 + y**2
        # The stable form c r² / (1 + sqrt(1 − (1+k) c² r²)) covers every conic.
        return r2 / (R * (1.0 + np.sqrt(1.0 - (1.0 + self.k) * r2 / R**2)))

    def gradient(self, x, y):
        """(∂z/∂x, ∂z/∂y) of the sag."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        R = self.radius_of_curvature
        if self.shape == "CYLINDRICAL":
            return x / np.sqrt(R**2 - x**2), 0.0 * y
        # For the conic, dz/dr = r / sqrt(R² − (1+k) r²).
        denom = np.sqrt(R**2 - (1.0 + self.k) * (x**2 + y**2))
        return x / denom, y / denom

    def normal(self, x, y):
        """Unit surface normal at (x, y), pointing to the concave (+Z) side; shape (..., 3)."""
        gx, gy = self.gradient(x, y)
        n = np.stack(np.broadcast_arrays(-gx, -gy, np.ones_like(gx)), axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def inside_aperture(self, x, y):
        """True where (x, y) lies within the mirror's outline."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        half = self.aperture / 2
        if self.shape == "CYLINDRICAL":
            return (np.abs(x) <= half) & (np.abs(y) <= self.trough_length / 2)
        return x**2 + y**2 <= half**2

    @property
    def paraxial_focus(self) -> float:
        """Distance of the paraxial focus from the vertex along +Z: R/2 for every shape here."""
        return self.radius_of_curvature / 2

    # -- persistence ----------------------------------------------------------------
    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d) -> MirrorSurface:
        keys = cls.__dataclass_fields__.keys()
        return cls(**{k: (str(d[k]) if k == "shape" else float(d[k])) for k in keys if k in d})


# ---------------------------------------------------------------------------------------
# Meshes
# ---------------------------------------------------------------------------------------


def _disc_topology(rings: int):
    """A hexagonal polar grid of the unit disc: (u, v) in the disc and triangles.

    Ring i (1..rings) has 6·i vertices at radius i/rings, so every triangle is close to
    equilateral (no slivers at the centre, unlike a UV polar grid).
    """
    counts = 6 * np.arange(1, rings + 1)
    starts = 1 + np.concatenate(([0], np.cumsum(counts)[:-1]))
    ring_of = np.repeat(np.arange(1, rings + 1), counts)
    index_in_ring = np.arange(counts.sum()) - np.repeat(starts - 1, counts)
    angle = 2 * np.pi * index_in_ring / np.repeat(counts, counts)
    radius = ring_of / rings
    u = np.concatenate(([0.0], radius * np.cos(angle)))
    v = np.concatenate(([0.0], radius * np.sin(angle)))

    tris = []
    # Centre fan.
    first = np.arange(6)
    tris.append(np.stack([np.zeros(6, int), 1 + first, 1 + (first + 1) % 6], axis=1))
    # Between ring i-1 (6(i-1) vertices) and ring i (6i vertices): walk both by angle.
    for i in range(2, rings + 1):
        n_in, n_out = 6 * (i - 1), 6 * i
        s_in, s_out = starts[i - 2], starts[i - 1]
        a_in = np.arange(n_in) / n_in
        a_out = np.arange(n_out) / n_out
        # Merge the two angle sequences; each step advances one ring and makes a triangle.
        keys = np.concatenate([a_in + 0.5 / n_in, a_out + 0.5 / n_out])
        is_out = np.concatenate([np.zeros(n_in, bool), np.ones(n_out, bool)])
        order = np.argsort(keys, kind="stable")
        step_out = is_out[order]
        # Current indices before each step.
        ci = np.concatenate(([0], np.cumsum(~step_out)[:-1]))
        co = np.concatenate(([0], np.cumsum(step_out)[:-1]))
        inner = s_in + ci % n_in
        outer = s_out + co % n_out
        inner_next = s_in + (ci + 1) % n_in
        outer_next = s_out + (co + 1) % n_out
        third = np.where(step_out, outer_next, inner_next)
        # Counter-clockwise seen from +Z: inner, outer, next.
        t = np.where(step_out[:, None], np.stack([inner, outer, third], 1), np.stack([inner, outer, third], 1))
        # When advancing the inner ring the triangle is (inner, outer, inner_next), which is
        # clockwise; flip those so every triangle faces +Z.
        t[~step_out] = t[~step_out][:, [0, 2, 1]]
        tris.append(t)
    faces = np.concatenate(tris).astype(np.int64)
    boundary = np.arange(starts[-1], starts[-1] + counts[-1])
    return u, v, faces, boundary


def _arc_length_positions(surface: MirrorSurface, half: float, n: int) -> np.ndarray:
    """n + 1 positions in [0, half] equally spaced in arc length along the meridian.

    Rings equally spaced in r would stretch triangles on a steep (deep) mirror; equal arc
    length keeps them near-equilateral up to the rim.
    """
    r = np.linspace(0.0, half, 4097)
    slope = surface.gradient(r, np.zeros_like(r))[0]
    ds = np.sqrt(1.0 + slope**2)
    s = np.concatenate(([0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(r))))
    out = np.interp(np.linspace(0.0, s[-1], n + 1), s, r)
    out[-1] = half  # the rim exactly at D/2
    return out


def _fix_orientation(verts, faces, up=(0.0, 0.0, 1.0)):
    """Flip any triangle whose normal points away from ``up`` (front surfaces only)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    n = np.cross(b - a, c - a)
    flip = n @ np.asarray(up) < 0
    faces = faces.copy()
    faces[flip] = faces[flip][:, [0, 2, 1]]
    return faces


def mirror_mesh(surface: MirrorSurface, resolution: int = 32, thickness: float = 0.0):
    """Vertices (V×3), triangles (F×3) and vertex normals (V×3) of a mirror.

    ``resolution`` is the number of rings from the centre to the rim (the trough uses a
    grid of 2·resolution cells across). Front vertices lie exactly on the surface; with
    ``thickness`` > 0 the mirror is a closed solid whose back is the front moved by
    −thickness along Z, joined at the rim.
    """
    surface.validate()
    resolution = int(resolution)
    if resolution < 1:
        raise MirrorError(f"The resolution must be at least 1, got {resolution}")
    if not np.isfinite(thickness) or thickness < 0:
        raise MirrorError(f"The thickness must be zero or positive, got {thickness}")
    half = surface.aperture / 2

    if surface.shape == "CYLINDRICAL":
        nx = 2 * resolution
        ny = max(1, int(round(nx * surface.trough_length / surface.aperture)))
        pos = _arc_length_positions(surface, half, resolution)
        xs = np.concatenate([-pos[:0:-1], pos])
        ys = np.linspace(-surface.trough_length / 2, surface.trough_length / 2, ny + 1)
        X, Y = np.meshgrid(xs, ys, indexing="ij")
        x, y = X.ravel(), Y.ravel()
        idx = np.arange(x.size).reshape(nx + 1, ny + 1)
        a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
        c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
        edge = np.concatenate([idx[:, 0], idx[-1, 1:], idx[-2::-1, -1], idx[0, -2:0:-1]])
    else:
        u, v, faces, edge = _disc_topology(resolution)
        # Map the disc's uniform ring radii to radii equally spaced in arc length.
        rho = np.hypot(u, v)
        radius = np.interp(rho, np.linspace(0.0, 1.0, resolution + 1), _arc_length_positions(surface, half, resolution))
        scale = np.divide(radius, rho, out=np.zeros_like(rho), where=rho > 0)
        x, y = u * scale, v * scale

    z = surface.sag(x, y)
    verts = np.stack([x, y, z], axis=1)
    faces = _fix_orientation(verts, faces)
    normals = surface.normal(x, y)

    if thickness > 0:
        n_front = len(verts)
        back = verts - np.array([0.0, 0.0, thickness])
        back_faces = faces[:, [0, 2, 1]] + n_front
        # Rim wall: quads between consecutive boundary vertices, split in two triangles,
        # oriented outward (away from the axis).
        e0, e1 = edge, np.roll(edge, -1)
        wall = np.concatenate([np.stack([e0, e0 + n_front, e1 + n_front], 1), np.stack([e0, e1 + n_front, e1], 1)])
        mid = verts[e0] * 0.5 + verts[e1] * 0.5
        a, b, c = (
            np.concatenate([verts, back])[wall[:, 0]],
            np.concatenate([verts, back])[wall[:, 1]],
            np.concatenate([verts, back])[wall[:, 2]],
        )
        outward = np.concatenate([mid, mid])[:, :2]
        nrm = np.cross(b - a, c - a)[:, :2]
        flip = np.einsum("ij,ij->i", nrm, outward) < 0
        wall[flip] = wall[flip][:, [0, 2, 1]]
        verts = np.concatenate([verts, back])
        faces = np.concatenate([faces, back_faces, wall])
        normals = np.concatenate([normals, -normals])
    return verts, faces.astype(np.int64), normals
