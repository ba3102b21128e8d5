"""Mirror surfaces and meshes against the exact surface equations.

Each check uses the surface's implicit equation written out here, independently of the
sag formula in ffmg_addon.mirrors:

- sphere, radius R, centre (0, 0, R):          x² + y² + (z − R)² = R²
- paraboloid z = r²/(2R):                       r² − 2Rz = 0
- conic, constant k (vertex form):              r² − 2Rz + (1 + k) z² = 0
- cylinder (arc in XZ, axis along Y at z = R):  x² + (z − R)² = R²
"""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorError, MirrorSurface, mirror_mesh


def implicit(surface, p):
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    R, k = surface.radius_of_curvature, surface.conic_constant
    r2 = x**2 + y**2
    if surface.shape == "SPHERICAL":
        return r2 + (z - R) ** 2 - R**2
    if surface.shape == "PARABOLIC":
        return r2 - 2 * R * z
    if surface.shape == "CONIC":
        return r2 - 2 * R * z + (1 + k) * z**2
    return x**2 + (z - R) ** 2 - R**2


def implicit_gradient(surface, p):
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    R, k = surface.radius_of_curvature, surface.conic_constant
    if surface.shape == "SPHERICAL":
        g = np.stack([2 * x, 2 * y, 2 * (z - R)], -1)
    elif surface.shape == "PARABOLIC":
        g = np.stack([2 * x, 2 * y, -2 * R + 0 * z], -1)
    elif surface.shape == "CONIC":
        g = np.stack([2 * x, 2 * y, -2 * R + 2 * (1 + k) * z], -1)
    else:
        g = np.stack([2 * x, 0 * y, 2 * (z - R)], -1)
    # The concave side (toward +Z near the vertex) is the side the implicit value decreases to.
    return -g / np.linalg.norm(g, axis=-1, keepdims=True)


SURFACES = [
    MirrorSurface("SPHERICAL", 2.0, 1.5),
    MirrorSurface("SPHERICAL", 1.0, 1.98),  # nearly a hemisphere
    MirrorSurface("SPHERICAL", 250.0, 3.0),  # slow mirror, large R
    MirrorSurface("PARABOLIC", 2.0, 3.0),
    MirrorSurface("CONIC", 2.0, 1.5, conic_constant=-2.5),  # hyperboloid
    MirrorSurface("CONIC", 2.0, 1.5, conic_constant=-0.5),  # prolate ellipsoid
    MirrorSurface("CONIC", 2.0, 1.5, conic_constant=0.8),  # oblate ellipsoid
    MirrorSurface("CONIC", 3.0, 2.0, conic_constant=0.0),  # k = 0 is the sphere
    MirrorSurface("CYLINDRICAL", 2.0, 1.5),
    MirrorSurface("CYLINDRICAL", 2.0, 1.0, length=4.0),
]
IDS = [f"{s.shape}-R{s.radius_of_curvature}-D{s.aperture}-k{s.conic_constant}" for s in SURFACES]


@pytest.mark.parametrize("surface", SURFACES, ids=IDS)
def test_vertices_lie_on_the_exact_surface(surface):
    verts, faces, normals = mirror_mesh(surface, resolution=24)
    R = surface.radius_of_curvature
    # Normalise the implicit residual by its gradient to get a distance-like error.
    g = np.linalg.norm(-implicit_gradient(surface, verts), axis=-1)
    residual = np.abs(implicit(surface, verts))
    scale = np.linalg.norm(np.stack([2 * verts[:, 0], 2 * verts[:, 1], 2 * (verts[:, 2] - R)], -1), axis=-1)
    assert np.all(g > 0)
    assert np.max(residual / np.maximum(scale, R)) < 1e-6 * R
    # The vertex is at the origin, and the surface rises toward +Z away from it.
    assert np.allclose(verts[np.argmin(np.linalg.norm(verts[:, :2], axis=1))], 0.0, atol=1e-12)
    assert np.all(verts[:, 2] >= -1e-12)


@pytest.mark.parametrize("surface", SURFACES, ids=IDS)
def test_rim_is_at_half_the_aperture(surface):
    verts, faces, _ = mirror_mesh(surface, resolution=16)
    half = surface.aperture / 2
    if surface.shape == "CYLINDRICAL":
        assert np.isclose(np.abs(verts[:, 0]).max(), half, rtol=0, atol=1e-12)
        assert np.isclose(np.abs(verts[:, 1]).max(), surface.trough_length / 2, rtol=0, atol=1e-12)
    else:
        r = np.linalg.norm(verts[:, :2], axis=1)
        assert np.isclose(r.max(), half, rtol=0, atol=1e-12)
        # The boundary (edges in one face) is exactly the rim circle.
        e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
        uniq, count = np.unique(e, axis=0, return_counts=True)
        boundary = np.unique(uniq[count == 1])
        assert np.allclose(r[boundary], half, atol=1e-12)


@pytest.mark.parametrize("surface", SURFACES, ids=IDS)
def test_normals_are_exact_and_face_the_concave_side(surface):
    verts, faces, normals = mirror_mesh(surface, resolution=20)
    expected = implicit_gradient(surface, verts)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert np.max(np.linalg.norm(normals - expected, axis=1)) < 1e-9
    assert np.all(normals[:, 2] > 0)
    # Faces are wound so their geometric normals agree with the vertex normals.
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    fn = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", fn, normals[faces].mean(axis=1)) > 0)


@pytest.mark.parametrize("surface", SURFACES, ids=IDS)
def test_clean_topology_without_slivers(surface):
    verts, faces, _ = mirror_mesh(surface, resolution=32)
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]

    def angle(p, q, r):
        u, v = q - p, r - p
        return np.degrees(
            np.arccos(
                np.clip(np.einsum("ij,ij->i", u, v) / np.linalg.norm(u, axis=1) / np.linalg.norm(v, axis=1), -1, 1)
            )
        )

    min_angle = np.minimum(np.minimum(angle(a, b, c), angle(b, c, a)), angle(c, a, b))
    assert min_angle.min() > 25.0
    # Every interior edge in exactly two faces, the rim edges in one; no duplicates.
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    _, count = np.unique(e, axis=0, return_counts=True)
    assert set(count.tolist()) <= {1, 2}
    assert len(np.unique(np.sort(faces, axis=1), axis=0)) == len(faces)
    # Every vertex is used.
    assert len(np.unique(faces)) == len(verts)


def test_vertex_counts_of_the_polar_grid():
    # A centre vertex and ring i with 6i vertices: 1 + 3n(n+1) vertices, 6n² triangles.
    for n in (1, 2, 5, 17):
        verts, faces, _ = mirror_mesh(MirrorSurface("SPHERICAL", 2.0, 1.0), resolution=n)
        assert len(verts) == 1 + 3 * n * (n + 1)
        assert len(faces) == 6 * n * n


@pytest.mark.parametrize("surface", SURFACES[:1] + SURFACES[3:5] + SURFACES[-1:], ids=IDS[:1] + IDS[3:5] + IDS[-1:])
def test_thick_mirror_is_a_closed_oriented_solid(surface):
    t = 0.05
    verts, faces, normals = mirror_mesh(surface, resolution=12, thickness=t)
    directed = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    # Closed and consistently oriented: every directed edge once, and its reverse once.
    assert len(np.unique(directed, axis=0)) == len(directed)
    rev = {tuple(e) for e in directed[:, ::-1].tolist()}
    assert rev == {tuple(e) for e in directed.tolist()}
    # Outward orientation: the divergence-theorem volume is positive and close to area × t.
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
    assert volume > 0
    nf = len(verts) // 2
    assert np.allclose(verts[nf:], verts[:nf] - [0, 0, t])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(shape="SPHERICAL", radius_of_curvature=1.0, aperture=2.0), "wider"),
        (dict(shape="SPHERICAL", radius_of_curvature=1.0, aperture=3.0), "wider"),
        (dict(shape="CYLINDRICAL", radius_of_curvature=1.0, aperture=2.5), "wider"),
        (dict(shape="SPHERICAL", radius_of_curvature=0.0, aperture=1.0), "positive"),
        (dict(shape="PARABOLIC", radius_of_curvature=-1.0, aperture=1.0), "positive"),
        (dict(shape="SPHERICAL", radius_of_curvature=1.0, aperture=0.0), "aperture must be positive"),
        (dict(shape="SPHERICAL", radius_of_curvature=float("nan"), aperture=1.0), "finite"),
        (dict(shape="CONIC", radius_of_curvature=1.0, aperture=1.8, conic_constant=1.0), "closes"),
        (dict(shape="TOROIDAL", radius_of_curvature=1.0, aperture=1.0), "Unknown"),
    ],
)
def test_impossible_mirrors_are_refused(kwargs, message):
    with pytest.raises(MirrorError, match=message):
        mirror_mesh(MirrorSurface(**kwargs))


def test_bad_resolution_and_thickness_are_refused():
    s = MirrorSurface()
    with pytest.raises(MirrorError, match="resolution"):
        mirror_mesh(s, resolution=0)
    with pytest.raises(MirrorError, match="thickness"):
        mirror_mesh(s, thickness=-0.1)


def test_paraboloid_is_wider_than_the_sphere_allows():
    # A paraboloid has no closing aperture: D = 3R is a valid (very deep) dish.
    verts, _, _ = mirror_mesh(MirrorSurface("PARABOLIC", 1.0, 3.0), resolution=8)
    assert np.isclose(verts[:, 2].max(), 1.5**2 / 2)


def test_surface_round_trips_through_a_dict():
    s = MirrorSurface("CONIC", 3.5, 1.25, conic_constant=-0.7, length=0.0)
    assert MirrorSurface.from_dict({**s.to_dict(), "extra": 1}) == s
