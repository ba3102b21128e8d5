"""The geometry invariants checked against truths computed independently of the code under test:
analytic shapes (sphere, cube), Qhull's volumes and areas, linear-programming feasibility for
triangle pairs, dense sampling for distances, and brute force for every broad phase."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from ffmg_addon.geometry import (
    FaceTree,
    WindingTree,
    adjacent_face_pairs,
    adjacent_intersections,
    angle_defects,
    area,
    brute_force_intersections,
    closest_points_on_mesh,
    edge_face_counts,
    edges_of,
    enclosed,
    face_areas,
    face_normals,
    intersecting_pairs_between,
    is_closed_manifold,
    is_consistently_oriented,
    manifold_report,
    mean_gaussian_curvature,
    mixed_voronoi_areas,
    point_triangle_distance,
    points_near_surface,
    segments_triangles_intersect,
    self_intersections,
    surface_to_cloud_distance,
    triangle_pairs_intersect,
    validate_surface,
    vertex_normals,
    volume,
    winding_number,
    winding_number_brute,
)

# ---------------------------------------------------------------------------------------
# Test shapes, built here without the package
# ---------------------------------------------------------------------------------------


def icosphere(n: int = 2, r: float = 1.0, centre=(0.0, 0.0, 0.0)):
    """Icosahedron subdivided n times, vertices projected onto the sphere, faces outward."""
    t = (1 + 5**0.5) / 2
    v = np.array(
        [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
         [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float,
    )  # fmt: skip
    f = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]],
    )  # fmt: skip
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(n):
        F = len(f)
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        u, inv = np.unique(e, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        m = v[u].mean(axis=1)
        m /= np.linalg.norm(m, axis=1, keepdims=True)
        i = len(v) + inv
        a, b, c = i[:F], i[F : 2 * F], i[2 * F :]
        v = np.concatenate([v, m])
        f = np.concatenate(
            [np.stack([f[:, 0], a, c], 1), np.stack([f[:, 1], b, a], 1), np.stack([f[:, 2], c, b], 1),
             np.stack([a, b, c], 1)]
        )  # fmt: skip
    return v * r + np.asarray(centre), f


def orient_outward(v, f):
    """Wind each face of a convex mesh away from the centre (independent of the package)."""
    c = v.mean(axis=0)
    a, b, cc = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    n = np.cross(b - a, cc - a)
    flip = np.einsum("ij,ij->i", n, (a + b + cc) / 3 - c) < 0
    f = f.copy()
    f[flip] = f[flip][:, ::-1]
    return f


def cube(size=1.0, origin=(0.0, 0.0, 0.0)):
    """Axis-aligned cube, two triangles per side, faces outward."""
    v = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], float) * size + np.asarray(origin)
    quads = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4], [1, 3, 7, 5]]
    f = np.array([t for q in quads for t in ([q[0], q[1], q[2]], [q[0], q[2], q[3]])])
    return v, orient_outward(v, f)


def tetrahedron(offset=(0.0, 0.0, 0.0)):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) + np.asarray(offset)
    return v, orient_outward(v, np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]]))


def random_rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


# ---------------------------------------------------------------------------------------
# Topology
# ---------------------------------------------------------------------------------------


def test_edges_of_cube_and_sphere():
    v, f = cube()
    e = edges_of(f)
    assert e.shape == (18, 2) and np.all(e[:, 0] < e[:, 1])
    _, counts = edge_face_counts(f)
    assert np.all(counts == 2)
    v, f = icosphere(2)
    # Euler: V − E + F = 2 for a sphere.
    assert len(np.unique(f)) - len(edges_of(f)) + len(f) == 2


@pytest.mark.parametrize("shape", ["cube", "sphere", "tetra"])
def test_closed_meshes_are_closed_and_oriented(shape):
    v, f = {"cube": cube, "sphere": lambda: icosphere(2), "tetra": tetrahedron}[shape]()
    assert is_closed_manifold(f)
    assert is_consistently_oriented(f)
    assert is_consistently_oriented(f[:, ::-1])  # inverted is still coherent


def test_mesh_with_a_hole():
    v, f = icosphere(1)
    g = f[1:]
    assert not is_closed_manifold(g)
    assert not is_consistently_oriented(g)
    assert manifold_report(g)["boundary_edges"] == 3


def test_non_manifold_edge():
    v, f = cube()
    a, b = f[0, 0], f[0, 1]
    fin = np.array([[a, b, len(v)]])  # a third face on edge (a, b)
    g = np.concatenate([f, fin])
    rep = manifold_report(g)
    assert rep["nonmanifold_edges"] == 1 and not rep["closed_manifold"]
    assert not is_closed_manifold(g)


def test_bow_tie_vertex():
    # Two tetrahedra sharing one vertex: every edge is in two faces, but the vertex has two fans.
    v1, f1 = tetrahedron()
    v2, f2 = tetrahedron(offset=(0.0, 0.0, -1.0))  # its apex (0, 0, 1) lands on the first's origin
    v = np.concatenate([v1, v2])
    f2 = f2 + 4
    f2[f2 == 4 + 3] = 0  # identify second tetra's vertex 3 with the first's vertex 0
    f = np.concatenate([f1, f2])
    _, counts = edge_face_counts(f)
    assert np.all(counts == 2)
    rep = manifold_report(f)
    assert rep["nonmanifold_vertices"] == 1
    assert not is_closed_manifold(f)
    assert is_closed_manifold(f1)
    assert volume(v, f) == pytest.approx(2 / 6)
    assert len(self_intersections(v, f)) == 0  # they touch only at the shared vertex


def test_one_flipped_face_breaks_orientation_not_closure():
    v, f = icosphere(1)
    g = f.copy()
    g[5] = g[5][::-1]
    assert is_closed_manifold(g)
    assert not is_consistently_oriented(g)


def test_degenerate_face_and_empty_mesh():
    assert not is_closed_manifold(np.array([[0, 0, 1]]))
    assert not is_closed_manifold(np.zeros((0, 3), int))


# ---------------------------------------------------------------------------------------
# Measures
# ---------------------------------------------------------------------------------------


def test_cube_volume_area_normals():
    v, f = cube(2.0, origin=(10.0, -5.0, 3.0))
    assert volume(v, f) == pytest.approx(8.0, rel=1e-12)
    assert volume(v, f[:, ::-1]) == pytest.approx(-8.0, rel=1e-12)
    assert area(v, f) == pytest.approx(24.0, rel=1e-12)
    np.testing.assert_allclose(face_areas(v, f), 2.0)
    n = face_normals(v, f)
    centre = v.mean(axis=0)
    c = v[f].mean(axis=1)
    # Every normal is an axis direction pointing away from the centre.
    assert np.all(np.einsum("ij,ij->i", n, c - centre) > 0)
    np.testing.assert_allclose(np.abs(n).max(axis=1), 1.0)
    vn = vertex_normals(v, f)
    np.testing.assert_allclose(np.linalg.norm(vn, axis=1), 1.0)
    assert np.all(np.einsum("ij,ij->i", vn, v - centre) > 0)


def test_sphere_volume_matches_qhull_and_converges():
    r = 1.7
    errs = []
    for n in range(1, 5):
        v, f = icosphere(n, r, centre=(3.0, 1.0, -2.0))
        hull = ConvexHull(v)
        assert volume(v, f) == pytest.approx(hull.volume, rel=1e-10)
        assert area(v, f) == pytest.approx(hull.area, rel=1e-10)
        errs.append(4 / 3 * np.pi * r**3 - volume(v, f))
    errs = np.array(errs)
    assert np.all(errs > 0)  # inscribed polyhedra
    assert np.all(errs[1:] < errs[:-1] / 3.5)  # O(h²): about 4× per subdivision
    assert errs[-1] / (4 / 3 * np.pi * r**3) < 3e-3


def test_vertex_normals_of_sphere_are_radial():
    v, f = icosphere(3)
    vn = vertex_normals(v, f)
    np.testing.assert_allclose(np.einsum("ij,ij->i", vn, v), 1.0, atol=2e-3)


# ---------------------------------------------------------------------------------------
# Winding numbers and enclosure
# ---------------------------------------------------------------------------------------


def _radial_points(rng, n, rmin, rmax):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * rng.uniform(rmin, rmax, (n, 1))


def test_winding_number_sphere_inside_outside_surface():
    rng = np.random.default_rng(0)
    v, f = icosphere(3)
    inner_radius = np.abs(np.einsum("ij,ij->i", face_normals(v, f), v[f[:, 0]])).min()
    inside = _radial_points(rng, 300, 0.0, 0.98 * inner_radius)
    outside = _radial_points(rng, 300, 1.02, 3.0)
    for method in ("brute", "fast"):
        np.testing.assert_allclose(winding_number(v, f, inside, method=method), 1.0, atol=1e-2)
        np.testing.assert_allclose(winding_number(v, f, outside, method=method), 0.0, atol=1e-2)
    np.testing.assert_allclose(winding_number_brute(v, f, inside), 1.0, atol=1e-10)
    np.testing.assert_allclose(winding_number_brute(v, f, outside), 0.0, atol=1e-10)
    centroids = v[f].mean(axis=1)
    np.testing.assert_allclose(winding_number_brute(v, f, centroids), 0.5, atol=1e-9)
    np.testing.assert_allclose(winding_number_brute(v, f[:, ::-1], inside), -1.0, atol=1e-10)
    np.testing.assert_allclose(winding_number(v, f[:, ::-1], inside, method="fast"), -1.0, atol=1e-2)


def test_winding_number_cube():
    v, f = cube(2.0, origin=(-1.0, -1.0, -1.0))
    rng = np.random.default_rng(1)
    p = rng.uniform(-2, 2, (2000, 3))
    truth = np.all(np.abs(p) < 1, axis=1).astype(float)
    away = np.abs(np.abs(p).max(axis=1) - 1) > 1e-6
    np.testing.assert_allclose(winding_number_brute(v, f, p)[away], truth[away], atol=1e-10)
    # On a side: ½ (the principal value); on an edge: the interior dihedral angle over 2π, ¼.
    on_sides = np.array([np.roll([s, 0.3, -0.2], k) for k in range(3) for s in (1.0, -1.0)])
    np.testing.assert_allclose(winding_number_brute(v, f, on_sides), 0.5, atol=1e-12)
    np.testing.assert_allclose(winding_number_brute(v, f, [[1, 1, 0.3], [-1, 0.2, -1]]), 0.25, atol=1e-12)
    np.testing.assert_allclose(winding_number_brute(v, f[:, ::-1], [[0.1, 0.2, 0.3]]), -1.0, atol=1e-12)


def test_winding_number_nested_and_disjoint_shells():
    a_v, a_f = icosphere(2, 1.0)
    b_v, b_f = icosphere(2, 0.5)
    c_v, c_f = icosphere(2, 0.5, centre=(3.0, 0, 0))
    v = np.concatenate([a_v, b_v, c_v])
    f = np.concatenate([a_f, b_f + len(a_v), c_f + len(a_v) + len(b_v)])
    p = np.array([[0, 0, 0], [0.7, 0, 0], [3, 0, 0], [2, 0, 0], [0, 0, 5]], float)
    for method in ("brute", "fast"):
        np.testing.assert_allclose(winding_number(v, f, p, method=method), [2, 1, 1, 0, 0], atol=5e-3)


def test_fast_winding_number_matches_brute_force():
    rng = np.random.default_rng(2)
    # A non-convex closed surface: a sphere with a bumpy radius.
    v, f = icosphere(4)
    v = v * (1 + 0.3 * np.sin(3 * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    p = np.concatenate([rng.uniform(-1.6, 1.6, (1500, 3)), v[rng.choice(len(v), 500)] * 1.01])
    exact = winding_number_brute(v, f, p)
    tree = WindingTree.build(v, f)
    errors = {beta: np.abs(tree.query(p, beta=beta) - exact).max() for beta in (1.5, 2.0, 3.0)}
    assert errors[2.0] < 1e-2  # the default (β = 2, third order)
    assert errors[3.0] < 2e-3
    assert errors[3.0] < errors[2.0] < errors[1.5]
    assert np.abs(tree.query(p, order=1) - exact).max() < 0.1
    assert np.array_equal(winding_number(v, f, p, method="fast") > 0.5, exact > 0.5)


def test_enclosed_counts_surface_points():
    v, f = icosphere(3)
    rng = np.random.default_rng(3)
    inside = _radial_points(rng, 100, 0, 0.9)
    outside = _radial_points(rng, 100, 1.05, 2.0)
    p = np.concatenate([v, inside, outside])  # the mesh's own vertices lie on it
    e = enclosed(v, f, p, on_surface_tol=1e-9)
    assert e[: len(v) + 100].all() and not e[len(v) + 100 :].any()
    # Just outside a vertex, beyond the tolerance: not enclosed; within it: enclosed.
    assert not enclosed(v, f, v[:10] * (1 + 1e-6), on_surface_tol=1e-9).any()
    assert enclosed(v, f, v[:10] * (1 + 1e-6), on_surface_tol=1e-5).all()


# ---------------------------------------------------------------------------------------
# Triangle–triangle intersection
# ---------------------------------------------------------------------------------------

T0 = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
PAIR_CASES = {
    # name: (triangle B against T0, intersects?)
    "piercing": ([[0.2, 0.2, -1], [0.2, 0.2, 1], [1, 1, 1]], True),
    "crossing_through_edge": ([[0.5, -0.5, -1], [0.5, 0.5, 0], [0.5, -0.5, 1]], True),
    "parallel_above": ([[0, 0, 1e-6], [1, 0, 1e-6], [0, 1, 1e-6]], False),
    "vertex_just_above": ([[0.2, 0.2, 1e-7], [0.3, 0.2, 1], [0.2, 0.3, 1]], False),
    "vertex_touching": ([[0.2, 0.2, 0], [0.3, 0.2, 1], [0.2, 0.3, 1]], True),
    "edge_touching": ([[0, 0, 0], [1, 0, 0], [0, -1, 1]], True),
    "edge_on_face": ([[0.2, 0.1, 0], [0.1, 0.2, 0], [0.2, 0.2, 1]], True),
    "beside_in_z": ([[1.1, 0, -1], [1.1, 0, 1], [2, 0, 0]], False),
    "line_crosses_plane_outside": ([[2, 2, -1], [2, 2, 1], [3, 3, 0]], False),
    "coplanar_overlap": ([[0.1, 0.1, 0], [2, 0.1, 0], [0.1, 2, 0]], True),
    "coplanar_contained": ([[0.1, 0.1, 0], [0.3, 0.1, 0], [0.1, 0.3, 0]], True),
    "coplanar_containing": ([[-1, -1, 0], [3, -1, 0], [-1, 3, 0]], True),
    "coplanar_separate": ([[1, 1, 0], [2, 1, 0], [1, 2, 0]], False),
    "coplanar_shared_edge": ([[0, 0, 0], [1, 0, 0], [0, -1, 0]], True),
    "coplanar_vertex_touch": ([[1, 0, 0], [2, 0, 0], [2, 1, 0]], True),
    "coplanar_epsilon_gap": ([[0.5 + 1e-7, 0.5 + 1e-7, 0], [2, 1, 0], [1, 2, 0]], False),
    "coplanar_edges_cross": ([[0.4, -0.2, 0], [0.6, -0.2, 0], [0.5, 0.3, 0]], True),
}


@pytest.mark.parametrize("name", list(PAIR_CASES))
def test_triangle_pairs_hand_made(name):
    B, expected = PAIR_CASES[name]
    B = np.array(B, float)
    A = T0
    assert triangle_pairs_intersect(A[None], B[None])[0] == expected
    assert triangle_pairs_intersect(B[None], A[None])[0] == expected  # symmetric
    assert triangle_pairs_intersect(A[None], B[None, [1, 2, 0]])[0] == expected  # vertex order
    # The same configuration rotated and moved away from the axes and the origin.
    rng = np.random.default_rng(abs(hash(name)) % 2**32)
    R = random_rotation(rng)
    t = rng.normal(size=3) * 5
    assert triangle_pairs_intersect((A @ R.T + t)[None], (B @ R.T + t)[None])[0] == expected


def _lp_intersect(A, B):
    """Independent truth: is there λ, μ ≥ 0, Σλ = Σμ = 1 with λ·A = μ·B? (linear feasibility)"""
    Aeq = np.zeros((5, 6))
    Aeq[:3, :3] = A.T
    Aeq[:3, 3:] = -B.T
    Aeq[3, :3] = 1
    Aeq[4, 3:] = 1
    beq = np.array([0, 0, 0, 1, 1.0])
    res = linprog(np.zeros(6), A_eq=Aeq, b_eq=beq, bounds=[(0, None)] * 6, method="highs")
    return res.status == 0


def test_triangle_pairs_random_vs_linear_programming():
    rng = np.random.default_rng(4)
    n = 300
    A = rng.normal(size=(n, 3, 3))
    B = rng.normal(size=(n, 3, 3)) + rng.normal(size=(n, 1, 3)) * 0.3
    got = triangle_pairs_intersect(A, B)
    truth = np.array([_lp_intersect(a, b) for a, b in zip(A, B)])
    assert 0.2 < truth.mean() < 0.8  # both outcomes well represented
    np.testing.assert_array_equal(got, truth)


def test_triangle_pairs_random_coplanar_vs_linear_programming():
    rng = np.random.default_rng(5)
    n = 200
    A = np.concatenate([rng.normal(size=(n, 3, 2)), np.zeros((n, 3, 1))], axis=2)
    B = np.concatenate([rng.normal(size=(n, 3, 2)) * 0.7 + rng.normal(size=(n, 1, 2)), np.zeros((n, 3, 1))], axis=2)
    R = random_rotation(rng)
    got = triangle_pairs_intersect(A @ R.T, B @ R.T)
    truth = np.array([_lp_intersect(a, b) for a, b in zip(A, B)])
    assert 0.2 < truth.mean() < 0.95
    np.testing.assert_array_equal(got, truth)


# ---------------------------------------------------------------------------------------
# Self-intersections
# ---------------------------------------------------------------------------------------


def test_clean_sphere_has_no_self_intersections():
    v, f = icosphere(4)
    assert len(self_intersections(v, f)) == 0
    v, f = cube()
    assert len(self_intersections(v, f)) == 0


def test_vertex_pushed_through_sphere_intersects():
    v, f = icosphere(3)
    top = np.argmax(v[:, 2])
    v2 = v.copy()
    v2[top] = [0.0, 0.0, -1.3]  # through the far side
    pairs = self_intersections(v2, f)
    assert len(pairs) > 0
    # Every reported pair involves a face around the moved vertex.
    around = np.flatnonzero(np.any(f == top, axis=1))
    assert np.all(np.isin(pairs, around).any(axis=1))
    np.testing.assert_array_equal(pairs, brute_force_intersections(v2, f))
    # Re-checking only the moved faces finds the same pairs.
    np.testing.assert_array_equal(intersecting_pairs_between(v2, f, around), pairs)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_broad_phase_matches_brute_force_on_triangle_soups(seed):
    rng = np.random.default_rng(seed)
    n = 400
    # Triangles of very different sizes (several broad-phase groups), some sharing vertices.
    c = rng.uniform(0, 1, (n, 1, 3))
    size = np.exp(rng.uniform(np.log(0.01), np.log(0.3), (n, 1, 1)))
    v = (c + rng.normal(size=(n, 3, 3)) * size).reshape(-1, 3)
    f = np.arange(3 * n).reshape(-1, 3)
    share = np.arange(7, n, 7)
    f[share, 0] = f[share - 1, 1]  # these pairs share a vertex and are never reported
    got = self_intersections(v, f)
    truth = brute_force_intersections(v, f)
    assert len(truth) > 10
    np.testing.assert_array_equal(got, truth)
    sub = rng.choice(n, 60, replace=False)
    expected = truth[np.isin(truth, sub).any(axis=1)]
    np.testing.assert_array_equal(intersecting_pairs_between(v, f, sub), expected)
    mask = np.zeros(n, bool)
    mask[sub] = True
    np.testing.assert_array_equal(intersecting_pairs_between(v, f, mask), expected)


# Hard cases for the broad phase (issue #6): long thin faces fanning toward a centre (a
# star-shaped foil's), faces piled on each other, coplanar overlaps, duplicate vertices.
# Touching counts: faces are closed sets, so two faces sharing no vertex index that touch at
# a point or along an edge intersect; faces sharing a vertex index are never reported.


def _sliver_fan(n, seed=0, r_in=0.02, width=1e-2, zjit=3e-3):
    """n separate slivers from near the centre out to radius 1, jittered in z so that
    neighbours cross (each its own three vertices)."""
    rng = np.random.default_rng(seed)
    th = rng.uniform(0, 2 * np.pi, n)
    d = np.stack([np.cos(th), np.sin(th), 0 * th], 1)
    p = np.stack([-np.sin(th), np.cos(th), 0 * th], 1)
    z = (rng.normal(size=n) * zjit)[:, None] * [0, 0, 1]
    a = d * r_in + z + (rng.normal(size=n) * zjit)[:, None] * [0, 0, 1]
    v = np.stack([a, d + p * width + z, d - p * width + z], 1).reshape(-1, 3)
    return v, np.arange(3 * n).reshape(-1, 3)


def _fan_mesh(n, rings=3, lift=0.3):
    """A cone of rings × n faces around one vertex of valence n (slivers sharing it)."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    r = np.linspace(0, 1, rings + 1)[1:]
    ring = np.stack([np.outer(r, np.cos(th)), np.outer(r, np.sin(th)), np.outer(r, 0 * th + lift)], 2)
    v = np.concatenate([[[0.0, 0.0, 0.0]], ring.reshape(-1, 3)])
    idx = 1 + np.arange(rings * n).reshape(rings, n)
    nxt = np.roll(idx, -1, axis=1)
    f = [np.stack([np.zeros(n, int), idx[0], nxt[0]], 1)]
    for k in range(rings - 1):
        f += [np.stack([idx[k], idx[k + 1], nxt[k + 1]], 1), np.stack([idx[k], nxt[k + 1], nxt[k]], 1)]
    return v, np.concatenate(f)


def _grid(n, shift=(0.0, 0.0, 0.0)):
    """A triangulated n × n unit square in z = 0, moved by ``shift``."""
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    v = np.stack([x.ravel(), y.ravel(), 0 * x.ravel()], 1) / n + np.asarray(shift)
    i = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = i[:-1, :-1].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel(), i[:-1, 1:].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def _two_grids(n, shift):
    v1, f1 = _grid(n)
    v2, f2 = _grid(n, shift)
    return np.concatenate([v1, v2]), np.concatenate([f1, f2 + len(v1)])


def _independent_pairs(v, f):
    """Truth written here: every pair of faces sharing no vertex index, intersecting by linear
    programming (a common point as convex combinations of both)."""
    out = []
    for i in range(len(f)):
        for j in range(i + 1, len(f)):
            if not set(f[i]) & set(f[j]) and _lp_intersect(v[f[i]], v[f[j]]):
                out.append((i, j))
    return np.array(out, np.int64).reshape(-1, 2)


def test_self_intersections_vs_linear_programming_on_a_small_soup():
    rng = np.random.default_rng(11)
    n = 45
    c = rng.uniform(0, 1, (n, 1, 3))
    v = (c + rng.normal(size=(n, 3, 3)) * np.exp(rng.uniform(np.log(0.03), np.log(0.5), (n, 1, 1)))).reshape(-1, 3)
    v[::7] = v[1::7]  # some corners at the same place under other indices: they touch
    f = np.arange(3 * n).reshape(-1, 3)
    f[5::9, 0] = f[4::9, 2]  # some shared vertex indices: never reported
    truth = _independent_pairs(v, f)
    assert len(truth) > 20
    np.testing.assert_array_equal(self_intersections(v, f), truth)
    np.testing.assert_array_equal(brute_force_intersections(v, f), truth)


@pytest.mark.parametrize("seed", [0, 1])
def test_self_intersections_sliver_fan(seed):
    v, f = _sliver_fan(700, seed)
    R = random_rotation(np.random.default_rng(seed))
    v = v @ R.T + 3.0  # off the axes and the origin
    truth = brute_force_intersections(v, f)
    assert len(truth) > 100
    np.testing.assert_array_equal(self_intersections(v, f), truth)
    np.testing.assert_array_equal(self_intersections(v, f, eps=0.0), brute_force_intersections(v, f, eps=0.0))


def test_self_intersections_high_valence_fan_mesh():
    v, f = _fan_mesh(400)
    assert len(self_intersections(v, f)) == 0  # slivers meeting only at their shared vertex
    v2 = v.copy()
    v2[401:801:50] = -v2[401:801:50] * [1, 1, 0] + [0, 0, 0.25]  # a few middle-ring vertices across the axis
    truth = brute_force_intersections(v2, f)
    assert len(truth) > 0
    np.testing.assert_array_equal(self_intersections(v2, f), truth)


def test_self_intersections_piled_faces():
    # 300 copies of one triangle (separate vertices): every pair touches everywhere
    t = np.array([[0, 0, 0], [1, 0, 0], [0.3, 1e-3, 0.0]])
    v = np.tile(t, (300, 1))
    f = np.arange(900).reshape(-1, 3)
    i, j = np.triu_indices(300, 1)
    np.testing.assert_array_equal(self_intersections(v, f), np.stack([i, j], 1))
    # the same copies sharing one vertex index: never reported, yet they also share an edge position
    g = f.copy()
    g[:, 0] = 0
    np.testing.assert_array_equal(self_intersections(v, g), brute_force_intersections(v, g))


@pytest.mark.parametrize(
    "shift, expect_hits",
    [
        ((0.5 / 12, 0.3 / 12, 0.0), True),  # coplanar, overlapping: every face meets several
        ((0.0, 0.0, 0.0), True),  # coincident vertices under other indices: touching counts
        ((0.5 / 12, 0.3 / 12, 1e-9), False),  # a 1e-9 gap (above the 1e-12 tolerance): apart
        ((0.5 / 12, 0.3 / 12, -1e-14), True),  # below the tolerance: touching
    ],
)
def test_self_intersections_coplanar_grids(shift, expect_hits):
    v, f = _two_grids(12, shift)
    truth = brute_force_intersections(v, f)
    assert (len(truth) > 0) == expect_hits
    np.testing.assert_array_equal(self_intersections(v, f), truth)
    if shift[2] == 0:
        # every reported pair is one face of each grid (within a grid, touching faces share vertices)
        assert np.all((truth[:, 0] < len(f) // 2) & (truth[:, 1] >= len(f) // 2))


def test_self_intersections_duplicate_vertices_touch():
    # A sphere whose faces each have their own vertices: neighbours now touch without sharing
    # an index, so every pair of faces around a vertex or along an edge is reported.
    v, f = icosphere(2)
    w = v[f].reshape(-1, 3)
    g = np.arange(len(w)).reshape(-1, 3)
    got = self_intersections(w, g)
    np.testing.assert_array_equal(got, brute_force_intersections(w, g))
    np.testing.assert_array_equal(got, adjacent_face_pairs(f))  # exactly the faces that touched
    assert len(self_intersections(v, f)) == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_self_intersections_crumpled_sphere(seed):
    # a sphere with noisy vertices (local crossings), far from the origin
    v, f = icosphere(3, r=2.0, centre=(10.0, -3.0, 5.0))
    rng = np.random.default_rng(seed)
    v = v + rng.normal(size=v.shape) * 0.1 * (seed + 1.5)
    truth = brute_force_intersections(v, f)
    assert len(truth) > 10
    np.testing.assert_array_equal(self_intersections(v, f), truth)


def test_self_intersections_memory_budgets(monkeypatch):
    # tiny pair and entry budgets: the same pairs, in many chunks and subtrees
    import ffmg_addon.geometry.broad as broad
    import ffmg_addon.geometry.intersect as intersect

    v, f = _sliver_fan(400, seed=3)
    truth = brute_force_intersections(v, f)
    monkeypatch.setattr(intersect, "PAIR_BUDGET", 500)
    leaves = broad.octree_leaves

    def small(corners, **kw):
        return leaves(corners, entry_budget=64, **kw)

    monkeypatch.setattr(intersect, "octree_leaves", small)
    np.testing.assert_array_equal(self_intersections(v, f), truth)


def test_octree_leaves_cover_every_intersecting_pair():
    # the broad phase's promise: faces that meet share a leaf
    from ffmg_addon.geometry.broad import leaf_pairs, octree_leaves

    v, f = _sliver_fan(500, seed=5)
    v = np.concatenate([v, _two_grids(6, (0.03, 0.02, 0.0))[0] * 0.1])
    f = np.concatenate([f, _two_grids(6, (0.03, 0.02, 0.0))[1] + 1500])
    truth = brute_force_intersections(v, f)
    keys = []
    for faces, starts in octree_leaves(v[f], leaf_size=8):
        assert np.all(np.diff(starts) > 0) and starts[0] == 0
        for i, j in leaf_pairs(faces, starts, pair_budget=1000):
            keys.append(np.minimum(i, j) * len(f) + np.maximum(i, j))
    have = np.unique(np.concatenate(keys))
    assert np.isin(truth[:, 0] * len(f) + truth[:, 1], have).all()


# ---------------------------------------------------------------------------------------
# Distances
# ---------------------------------------------------------------------------------------


def _dense_samples(a, b, c, n=300):
    i, j = np.meshgrid(np.arange(n + 1), np.arange(n + 1), indexing="ij")
    m = i + j <= n
    u, w = i[m] / n, j[m] / n
    return a + u[:, None] * (b - a) + w[:, None] * (c - a)


@pytest.mark.parametrize("seed", range(4))
def test_point_triangle_distance_vs_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    a, b, c = rng.normal(size=(3, 3))
    if seed == 3:
        c = a + 2.0 * (b - a)  # degenerate: collinear corners
    pts = rng.normal(size=(200, 3)) * 1.5
    d, q = point_triangle_distance(pts, a, b, c)
    s = _dense_samples(a, b, c)
    ds = np.linalg.norm(pts[:, None, :] - s[None], axis=2).min(axis=1)
    spacing = max(np.linalg.norm(b - a), np.linalg.norm(c - a), np.linalg.norm(c - b)) / 300
    assert np.all(d <= ds + 1e-12)  # never farther than some point of the triangle
    assert np.all(ds - d <= spacing)  # and the sampling gets within its resolution
    np.testing.assert_allclose(np.linalg.norm(pts - q, axis=1), d, atol=1e-12)
    # The closest point lies on the triangle (within the plane and inside it).
    if seed != 3:
        n = np.cross(b - a, c - a)
        np.testing.assert_allclose((q - a) @ n, 0, atol=1e-10)
        T = np.stack([b - a, c - a], axis=1)
        uv = np.linalg.lstsq(T, (q - a).T, rcond=None)[0]
        assert np.all(uv >= -1e-9) and np.all(uv.sum(axis=0) <= 1 + 1e-9)


def test_point_triangle_distance_regions():
    a, b, c = T0
    p = np.array([[0.2, 0.2, 1.0], [-1, -1, 0], [0.5, -1, 0], [1, 1, 0], [2, 0, 0], [0, 2, 0], [-1, 0.5, 0]])
    d, q = point_triangle_distance(p, a, b, c)
    np.testing.assert_allclose(d, [1.0, 2**0.5, 1.0, 0.5**0.5, 1.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(q, [[0.2, 0.2, 0], [0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0], [1, 0, 0], [0, 1, 0],
                                   [0, 0.5, 0]], atol=1e-12)  # fmt: skip


def test_closest_points_on_mesh_vs_brute_force():
    rng = np.random.default_rng(6)
    v, f = icosphere(3)
    v = v * (1 + 0.4 * (v[:, [2]] > 0.5))  # a mesh with faces of different sizes
    pts = rng.uniform(-2, 2, (400, 3))
    d, fi, q = closest_points_on_mesh(v, f, pts)
    db, _ = point_triangle_distance(pts[:, None, :], v[f[:, 0]][None], v[f[:, 1]][None], v[f[:, 2]][None])
    np.testing.assert_allclose(d, db.min(axis=1), atol=1e-12)
    np.testing.assert_allclose(db[np.arange(len(pts)), fi], d, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pts - q, axis=1), d, atol=1e-12)
    # Reusing a prebuilt index gives the same answer.
    d2, _, _ = closest_points_on_mesh(v, f, pts, tree=FaceTree.build(v, f))
    np.testing.assert_array_equal(d, d2)
    # A distance bound: nearer points unchanged, farther ones reported as missing.
    d3, f3, q3 = closest_points_on_mesh(v, f, pts, max_distance=0.3)
    near = d <= 0.3
    np.testing.assert_array_equal(d3[near], d[near])
    assert np.all(np.isinf(d3[~near])) and np.all(f3[~near] == -1) and np.isnan(q3[~near]).all()
    assert 0 < near.sum() < len(pts)


def test_surface_to_cloud_distance():
    v, f = icosphere(3)
    on = surface_to_cloud_distance(v, f, v)
    assert on["max"] < 0.1 and on["mean"] < on["max"]
    # A cloud of just the centre: every sample is about one radius away.
    far = surface_to_cloud_distance(v, f, np.zeros((1, 3)))
    assert far["mean"] == pytest.approx(1.0, abs=0.01) and far["max"] == pytest.approx(1.0, abs=1e-9)
    assert far["area_mean"] == pytest.approx(1.0, abs=0.01)
    # Area weighting: a cloud covering the cube's bottom side only. The top is 1 away, each
    # side on average ½, the bottom 0: the area-weighted mean is (0 + 4·½ + 1)/6 = ½.
    cv, cf = cube()
    bottom = np.stack(np.meshgrid(np.linspace(0, 1, 41), np.linspace(0, 1, 41), [0.0]), -1).reshape(-1, 3)
    d = surface_to_cloud_distance(cv, cf, bottom)
    assert d["max"] == pytest.approx(1.0, abs=1e-3)
    assert d["area_mean"] == pytest.approx(0.5, abs=0.05)


# ---------------------------------------------------------------------------------------
# Curvature
# ---------------------------------------------------------------------------------------


def test_sphere_curvature():
    r = 2.0
    v, f = icosphere(3, r, centre=(1.0, 2.0, 3.0))
    H, K = mean_gaussian_curvature(v, f)
    np.testing.assert_allclose(H, 1 / r, rtol=1e-3)
    np.testing.assert_allclose(K, 1 / r**2, rtol=2e-2)
    A = mixed_voronoi_areas(v, f)
    assert A.sum() == pytest.approx(area(v, f), rel=1e-12)
    assert (K * A).sum() == pytest.approx(4 * np.pi, rel=1e-10)  # Gauss–Bonnet
    assert angle_defects(v, f).sum() == pytest.approx(4 * np.pi, rel=1e-12)
    # Seen from inside the sphere is concave.
    H2, _ = mean_gaussian_curvature(v, f[:, ::-1])
    np.testing.assert_allclose(H2, -1 / r, rtol=1e-3)


def test_gauss_bonnet_cube_and_dent():
    v, f = cube()
    assert angle_defects(v, f).sum() == pytest.approx(4 * np.pi, rel=1e-12)
    # A dent: pushing one sphere vertex inward makes its mean curvature negative.
    v, f = icosphere(3)
    top = np.argmax(v[:, 2])
    v = v.copy()
    v[top] *= 0.9
    H, K = mean_gaussian_curvature(v, f)
    assert H[top] < 0
    assert angle_defects(v, f).sum() == pytest.approx(4 * np.pi, rel=1e-12)


def test_flat_grid_has_zero_curvature_inside():
    n = 6
    x, y = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    v = np.stack([x.ravel(), y.ravel(), np.zeros(n * n)], axis=1).astype(float)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    H, K = mean_gaussian_curvature(v, f)
    inner = idx[1:-1, 1:-1].ravel()
    np.testing.assert_allclose(H[inner], 0, atol=1e-12)
    np.testing.assert_allclose(K[inner], 0, atol=1e-12)


# ---------------------------------------------------------------------------------------
# Step 5 in one call
# ---------------------------------------------------------------------------------------


def test_validate_surface():
    rng = np.random.default_rng(7)
    v, f = icosphere(3)
    cloud = np.concatenate([v, _radial_points(rng, 200, 0, 0.9)])
    rep = validate_surface(v, f, cloud, on_surface_tol=1e-9, distances=True)
    assert rep["enclosed_fraction"] == 1.0 and rep["n_outside"] == 0
    assert rep["closed_manifold"] and rep["oriented"] and rep["self_intersections"] == 0
    assert rep["volume"] == pytest.approx(ConvexHull(v).volume, rel=1e-10)
    assert rep["area"] == pytest.approx(ConvexHull(v).area, rel=1e-10)
    assert rep["surface_to_cloud_max"] < 0.1
    # A broken foil: one vertex pushed through, a face removed, and points left outside.
    v2 = v.copy()
    v2[np.argmax(v[:, 2])] = [0, 0, -1.3]
    bad = validate_surface(v2, f[1:], np.concatenate([cloud, [[0, 0, 2.0]]]), on_surface_tol=1e-9)
    assert not bad["closed_manifold"] and not bad["oriented"]
    assert bad["self_intersections"] > 0
    assert bad["n_outside"] >= 1 and len(cloud) in bad["outside"]


def test_small_and_empty_inputs():
    v, f = tetrahedron()
    p = np.array([[0.1, 0.1, 0.1], [2.0, 2.0, 2.0]])
    none = np.zeros((0, 3), int)
    # A tree smaller than one leaf is exact.
    np.testing.assert_allclose(winding_number(v, f, p, method="fast"), [1, 0], atol=1e-12)
    np.testing.assert_array_equal(winding_number(v, none, p, method="fast"), 0)
    assert enclosed(v, f, p).tolist() == [True, False]
    assert not enclosed(v, none, p).any()
    assert enclosed(v, f, np.zeros((0, 3))).shape == (0,)
    d, fi, q = closest_points_on_mesh(v, none, p)
    assert np.isinf(d).all() and (fi == -1).all()
    d, fi, q = closest_points_on_mesh(v, f[:1], p)
    np.testing.assert_allclose(d[0], 0.1)
    assert self_intersections(v, f[:1]).shape == (0, 2)
    assert intersecting_pairs_between(v, f, []).shape == (0, 2)
    rep = validate_surface(v, none, p)
    assert rep["n_outside"] == 2 and not rep["closed_manifold"]


def test_enclosed_default_tolerance_counts_vertices():
    v, f = icosphere(2, 3.0, centre=(5.0, 5.0, 5.0))
    assert enclosed(v, f, v).all()  # the default tolerance is 1e-9 of the size
    assert validate_surface(v, f, v)["enclosed_fraction"] == 1.0


def _lp_segment_triangle(p, q, A):
    """Independent truth: t ∈ [0, 1], λ ≥ 0, Σλ = 1 with p + t (q − p) = λ·A."""
    Aeq = np.zeros((4, 4))
    Aeq[:3, 0] = q - p
    Aeq[:3, 1:] = -A.T
    Aeq[3, 1:] = 1
    res = linprog(np.zeros(4), A_eq=Aeq, b_eq=np.r_[-p, 1.0], bounds=[(0, 1)] + [(0, None)] * 3, method="highs")
    return res.status == 0


def test_segments_triangles_vs_linear_programming():
    rng = np.random.default_rng(8)
    n = 200
    A = rng.normal(size=(n, 3, 3))
    P, Q = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    got = segments_triangles_intersect(P, Q, A)
    truth = np.array([_lp_segment_triangle(p, q, a) for p, q, a in zip(P, Q, A)])
    assert 0.1 < truth.mean() < 0.9
    np.testing.assert_array_equal(got, truth)
    # Hand-made: through the face, ending on it, in its plane crossing an edge, in-plane outside, above.
    T = np.repeat(T0[None], 5, axis=0)
    P = np.array([[0.2, 0.2, -1], [0.2, 0.2, 1], [-1, 0.3, 0], [2, 2, 0], [0.2, 0.2, 1e-7]])
    Q = np.array([[0.2, 0.2, 1], [0.2, 0.2, 0], [0.3, 0.3, 0], [3, 2, 0], [0.2, 0.2, 1]])
    assert segments_triangles_intersect(P, Q, T).tolist() == [True, True, True, False, False]


def test_fast_winding_number_on_an_open_mesh():
    # A hemisphere (open): the generalized winding number is smooth and not 0/1; the tree must
    # still match the exact sum.
    v, f = icosphere(4)
    keep = v[f].mean(axis=1)[:, 2] > 0
    f = f[keep]
    rng = np.random.default_rng(9)
    p = rng.uniform(-1.5, 1.5, (1500, 3))
    exact = winding_number_brute(v, f, p)
    assert 0.05 < np.abs(exact - np.round(exact)).mean()  # genuinely fractional values
    np.testing.assert_allclose(WindingTree.build(v, f).query(p), exact, atol=1e-2)


ADJACENT_CASES = {
    # B against T0 = (s=(0,0,0), (1,0,0), (0,1,0)): B's first corner is the shared vertex s.
    "vertex_crossing": ([[0, 0, 0], [0.5, 0.2, -0.5], [0.2, 0.5, 0.5]], True),
    "vertex_apart": ([[0, 0, 0], [-1, 0, 1], [0, -1, 1]], False),
    "vertex_coplanar_overlap": ([[0, 0, 0], [1, 1, 0], [-1, 1, 0]], True),
    "vertex_coplanar_apart": ([[0, 0, 0], [-1, 0, 0], [0, -1, 0]], False),
    "edge_folded_flat": ([[0, 0, 0], [1, 0, 0], [0.5, 0.5, 0]], True),
    "edge_flat_unfolded": ([[0, 0, 0], [1, 0, 0], [0.5, -0.5, 0]], False),
    "edge_bent": ([[0, 0, 0], [1, 0, 0], [0.5, 0.5, 0.3]], False),
    "duplicate": ([[0, 0, 0], [1, 0, 0], [0, 1, 0]], True),
}


@pytest.mark.parametrize("name", list(ADJACENT_CASES))
def test_adjacent_intersections_hand_made(name):
    B, expected = ADJACENT_CASES[name]
    B = np.array(B, float)
    v = np.concatenate([T0, B])
    # Merge B's corners with T0's where they coincide, so the faces share those vertices.
    same = np.all(np.abs(B[:, None, :] - T0[None]) < 1e-15, axis=2)
    fb = np.where(same.any(axis=1), np.argmax(same, axis=1), 3 + np.arange(3))
    f = np.array([[0, 1, 2], fb])
    assert (len(adjacent_intersections(v, f)) == 1) == expected
    assert len(self_intersections(v, f)) == 0  # they share a vertex: never a self-intersection


def test_folds_on_a_sphere():
    v, f = icosphere(3)
    assert len(adjacent_intersections(v, f)) == 0
    top = np.argmax(v[:, 2])
    ring = np.unique(f[np.any(f == top, axis=1)])
    ring = ring[ring != top]
    v2 = v.copy()
    v2[top] = v[ring[0]] + 1.5 * (v[ring[0]] - v[top])  # dragged sideways past its ring
    assert len(adjacent_intersections(v2, f)) > 0
    assert validate_surface(v2, f, v)["folds"] > 0
    assert validate_surface(v, f, v)["folds"] == 0


def test_points_near_surface_matches_closest_distance():
    rng = np.random.default_rng(10)
    v, f = icosphere(3)
    v = v * (1 + 0.4 * (v[:, [2]] > 0.5))  # faces of different sizes
    p = _radial_points(rng, 2000, 0.9, 1.5)
    d, _, _ = closest_points_on_mesh(v, f, p)
    for tol in (1e-3, 0.02, 0.1):
        np.testing.assert_array_equal(points_near_surface(v, f, p, tol), d <= tol)


# Slivers beside near-coplanar neighbours: a sliver's normal is tiny, so a tolerance on signed
# volumes (rather than on distances) used to call its neighbours "coplanar" and report overlaps
# in projection that are not there (issue #4: the float32 focal body).


def _sliver_pairs(gap, h=1e-7, tilt=1e-6, size=0.03, offset=(0.0, 0.0, 0.97), seed=0):
    """A cap sliver (height h·size) and a triangle in nearly its plane, ``gap``·size beside it,
    rotated and moved far from the origin relative to their size, as in a float32 focal body."""
    A = np.array([[0, 0, 0], [1, 0, 0], [0.5, h, 0]])
    B = np.array([[0.2, -gap, 0], [0.8, -gap, tilt], [0.5, -1, -tilt]])
    R = random_rotation(np.random.default_rng(seed))
    return (A @ R.T) * size + offset, (B @ R.T) * size + offset


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("gap", [1e-8, 1e-7, 1e-5])
def test_sliver_beside_neighbour_is_not_an_intersection(gap, seed):
    A, B = _sliver_pairs(gap, seed=seed)
    assert not triangle_pairs_intersect(A[None], B[None])[0]
    assert not triangle_pairs_intersect(B[None], A[None])[0]
    assert not triangle_pairs_intersect(A[None], B[None], eps=0.0)[0]
    # the sliver's long edge as a segment, and the neighbour's edge facing it: apart
    assert not segments_triangles_intersect(A[:1], A[1:2], B[None])[0]
    assert not segments_triangles_intersect(B[:1], B[1:2], A[None])[0]


@pytest.mark.parametrize("seed", range(5))
def test_sliver_touching_or_crossing_is_an_intersection(seed):
    # the neighbour reaches across the sliver's long edge: they meet (in its plane)
    A, B = _sliver_pairs(-1e-3, seed=seed)
    assert triangle_pairs_intersect(A[None], B[None])[0]
    assert triangle_pairs_intersect(B[None], A[None])[0]
    # a triangle piercing the sliver
    R = random_rotation(np.random.default_rng(seed))
    C = (np.array([[0.5, 0.5e-7, -1], [0.5, 0.5e-7, 1], [0.6, 1, 0]]) @ R.T) * 0.03 + (0.0, 0.0, 0.97)
    assert triangle_pairs_intersect(A[None], C[None])[0]


def test_sliver_mesh_counts_agree_with_exact_signs():
    # slivers beside near-coplanar neighbours, each pair in its own spot far from the origin:
    # no pair is reported, as with plain floating-point signs; touching pairs still are
    rng = np.random.default_rng(7)
    vs, expect = [], 0
    for i in range(40):
        gap = -1e-3 if i % 8 == 0 else 10 ** rng.uniform(-7.5, -5)
        a, b = _sliver_pairs(gap, seed=int(rng.integers(0, 99)), offset=(0.1 * (i % 7), 0.1 * (i // 7), 0.97))
        vs.append(np.concatenate([a, b]))
        expect += gap < 0
    v = np.concatenate(vs)
    f = np.arange(len(v)).reshape(-1, 3)
    got = brute_force_intersections(v, f)
    assert len(got) == expect
    np.testing.assert_array_equal(got, brute_force_intersections(v, f, eps=0.0))
    np.testing.assert_array_equal(self_intersections(v, f), got)


def test_faces_sharing_a_vertex_that_cross_beyond_it_are_a_self_intersection():
    # A = (s, a1, a2) = (0,0,0), (1,0,0), (0.5,1,0) in the plane z = 0; B = (s, b1, b2) with
    # b1 = (0.4, 0.25, -1), b2 = (0.6, 0.25, 1): the edge b1–b2 crosses z = 0 at (0.5, 0.25),
    # inside A (y > 0, y < 2x, y < 2(1 - x)), so the two faces cross far from s.
    s = [0.0, 0.0, 0.0]
    v = np.array([s, [1.0, 0.0, 0.0], [0.5, 1.0, 0.0], [0.4, 0.25, -1.0], [0.6, 0.25, 1.0]])
    f = np.array([[0, 1, 2], [0, 3, 4]])
    assert len(self_intersections(v, f)) == 0  # sharing a vertex, they are not "apart"
    rep = validate_surface(v, f, v[:1])
    assert rep["self_intersections"] == 1 and rep["folds"] == 1
    # B meets the plane z = 0 along s + u·(b1 + b2), u in [0, 1/2]; moved to x < 0 that segment
    # leaves s away from A (whose corner at s spans directions between (1, 0) and (0.5, 1)):
    # they meet only at s.
    v2 = v.copy()
    v2[3:, 0] -= 1.0
    rep2 = validate_surface(v2, f, v2[:1])
    assert rep2["self_intersections"] == 0 and rep2["folds"] == 0
