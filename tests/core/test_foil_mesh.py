"""Steps 1 and 2: normalisation, the oriented hull, conforming refinement."""

import numpy as np
import pytest

from ffmg_addon.foil import FoilParams, start
from ffmg_addon.foil import mesh as fm
from ffmg_addon.geometry import is_closed_manifold, is_consistently_oriented, volume


def _cloud(seed=0, n=300):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 3)) * [3.0, 1.0, 0.2] + [10.0, -5.0, 1.0]


def test_normalisation_maps_each_axis_to_unit_box():
    p = _cloud()
    c, h = fm.normalisation(p)
    q = (p - c) / h
    assert q.min(axis=0) == pytest.approx([-1, -1, -1])
    assert q.max(axis=0) == pytest.approx([1, 1, 1])


def test_hull_is_outward_and_on_cloud_points():
    q = fm.unique_points(np.random.default_rng(3).uniform(-1, 1, size=(200, 3)))
    x, faces, pid, flat = fm.initial_hull(q, 0.04)
    assert not flat
    assert is_closed_manifold(faces) and is_consistently_oriented(faces)
    assert volume(x, faces) > 0
    assert np.array_equal(x[pid >= 0], q[pid[pid >= 0]])


@pytest.mark.parametrize("levels", [0, 1, 2, 3])
def test_uniform_subdivision_counts(levels):
    q = fm.unique_points(np.random.default_rng(4).uniform(-1, 1, size=(100, 3)))
    x, faces, pid, _ = fm.initial_hull(q, 0.04)
    f0 = len(faces)
    x2, f2 = fm.refine_hull(x, faces, levels, 0.0, 2.0, pid >= 0)
    assert len(f2) == f0 * 4**levels
    assert len(x2) == len(f2) // 2 + 2  # Euler: closed genus-0 triangle mesh
    assert is_closed_manifold(f2) and is_consistently_oriented(f2)
    assert volume(x2, f2) == pytest.approx(volume(x, faces))  # midpoints lie on the hull
    # no duplicated vertices (edge midpoints shared by both faces)
    assert len(np.unique(np.round(x2, 12), axis=0)) == len(x2)


def test_adaptive_refinement_is_conforming_and_denser_near_hull_vertices():
    q = fm.unique_points(np.random.default_rng(5).uniform(-1, 1, size=(60, 3)))
    x, faces, pid, _ = fm.initial_hull(q, 0.04)
    x2, f2 = fm.refine_hull(x, faces, 3, 0.2, 3.0, pid >= 0)
    assert len(f2) < len(faces) * 64
    assert is_closed_manifold(f2) and is_consistently_oriented(f2)
    assert volume(x2, f2) == pytest.approx(volume(x, faces))


def test_split_marked_single_edge_green_split():
    x = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    e, fe = fm.edge_topology(faces, 4)
    marked = np.zeros(len(e), dtype=bool)
    marked[np.flatnonzero((e[:, 0] == 0) & (e[:, 1] == 1))] = True
    x2, f2, parent = fm.split_marked(x, faces, marked, e, fe)
    assert len(x2) == 5 and len(f2) == 6
    assert x2[4] == pytest.approx([0.5, 0, 0])
    assert is_closed_manifold(f2) and is_consistently_oriented(f2)
    assert volume(x2, f2) == pytest.approx(1 / 6)


def test_start_fixes_hull_vertices_and_lifts_the_rest():
    p = _cloud(6)
    st = start(p, FoilParams(subdivision_level=2))
    assert st.fixed.sum() == (st.point_id >= 0).sum() > 4
    c, h = fm.normalisation(p)
    q = (p - c) / h
    hull_pts = q[np.unique(st.point_id[st.fixed])]
    assert np.allclose(np.sort(st.vertices[st.fixed], axis=0), np.sort(hull_pts, axis=0))
    assert is_closed_manifold(st.faces) and is_consistently_oriented(st.faces)
    # fixed vertices map back exactly onto cloud points
    y = st.to_cloud(st.vertices[st.fixed])
    d = np.linalg.norm(y[:, None, :] - p[None, :, :], axis=2).min(axis=1)
    assert d.max() < 1e-9
    # free vertices were lifted off the hull a little: the refined hull encloses more
    from scipy.spatial import ConvexHull

    assert volume(st.to_cloud(), st.faces) > ConvexHull(p).volume


# --------------------------------------------------------------------------- slivers (issue #4)


def _corner_min_deg(x, f):
    from ffmg_addon.geometry import corner_angles

    return float(np.degrees(corner_angles(x, f)).min())


# A square pyramid, apex down, with a fifth point on the rim edge 0-1 of its top: a Qhull-style
# triangulation keeps the cap (0, 4, 1) along that edge.
PYRAMID_FACES = np.array([[0, 4, 1], [0, 1, 2], [0, 2, 3], [0, 5, 4], [4, 5, 1], [1, 5, 2], [2, 5, 3], [3, 5, 0]])


def _pyramid(rim):
    return np.array([[0, 0, 0], [2, 0, 0], [2, 2, 0], [0, 2, 0], rim, [1, 1, -1.0]])


def test_zero_area_cap_is_flipped_away():
    x, faces = _pyramid([1, 0, 0]), PYRAMID_FACES
    assert is_closed_manifold(faces) and is_consistently_oriented(faces) and volume(x, faces) > 0
    assert _corner_min_deg(x, faces) == 0.0
    f2, n = fm.improve_flat_triangulation(x, faces)
    assert n >= 1
    assert is_closed_manifold(f2) and is_consistently_oriented(f2)
    assert volume(x, f2) == pytest.approx(volume(x, faces))
    assert _corner_min_deg(x, f2) > 10


def test_nearly_collinear_cap_flip_keeps_points_inside_or_refuses():
    from ffmg_addon.geometry import enclosed

    # the rim point sits 1e-9 out of the front face and 1e-9 under the top: flipping the cap
    # away removes a tetrahedron 1e-9 thick under the top
    x, faces = _pyramid([1, -1e-9, -1e-9]), PYRAMID_FACES
    assert volume(x, faces) > 0
    free, n = fm.improve_flat_triangulation(x, faces, points=x)
    assert n >= 1 and _corner_min_deg(x, free) > 10
    assert enclosed(x, free, x, on_surface_tol=1e-12).all()
    # a cloud point inside that tetrahedron, ~1e-9 off the new faces: the flip is refused ...
    pt = 0.45 * x[0] + 0.45 * x[1] + 0.08 * x[4] + 0.02 * x[2]
    cloud = np.concatenate([x, pt[None]])
    assert enclosed(x, faces, pt[None], on_surface_tol=1e-12).all()
    assert not enclosed(x, free, pt[None], on_surface_tol=1e-12).any()  # what the flip would do
    kept, _ = fm.improve_flat_triangulation(x, faces, points=cloud)
    assert enclosed(x, kept, cloud, on_surface_tol=1e-12).all()
    assert _corner_min_deg(x, kept) < 1e-3  # the cap is still there
    # ... and the cap gets a tent instead: a vertex off its long edge, only adding volume
    x3, f3 = fm._tent_all(x, kept, x.mean(axis=0))
    assert len(x3) == len(x) + 1
    assert is_closed_manifold(f3) and is_consistently_oriented(f3)
    assert volume(x3, f3) >= volume(x, kept)
    assert enclosed(x3, f3, cloud, on_surface_tol=1e-12).all()
    assert _corner_min_deg(x3, f3) > 1.0


def test_refinement_flips_never_lower_the_smallest_angle():
    for seed in range(4):
        q = fm.unique_points(np.random.default_rng(seed).uniform(-1, 1, size=(60, 3)))
        x, faces, pid, _ = fm.initial_hull(q, 0.04)
        a0, f0 = fm.refine_hull(x, faces, 4, 0.1, 3.0, pid >= 0, flip=False)
        a1, f1 = fm.refine_hull(x, faces, 4, 0.1, 3.0, pid >= 0, flip=True)
        assert np.array_equal(a1[: len(x)], x)  # hull vertices stay; midpoints lie on the hull
        assert is_closed_manifold(f1) and is_consistently_oriented(f1)
        assert volume(a1, f1) == pytest.approx(volume(x, faces))
        assert _corner_min_deg(a1, f1) >= _corner_min_deg(a0, f0)


@pytest.mark.parametrize("chunk", [7, 1 << 20])
def test_points_unsafe_in_tetra_matches_brute_force(monkeypatch, chunk):
    """The flip check against the cloud (chunked pairs, slab prefilter) against barycentric
    coordinates solved per pair: a tetrahedron is unsafe iff some point is in it (all four
    coordinates ≥ 0) farther than on_tol from both new faces."""
    from scipy.spatial import cKDTree

    from ffmg_addon.geometry.closest import point_triangle_distance

    monkeypatch.setattr(fm, "PAIR_CHUNK", chunk)
    rng = np.random.default_rng(5)
    m = 40
    base = rng.uniform(-1, 1, (m, 3, 3))
    # flat tetrahedra (a flip's thin wedge) and fat ones
    lift = np.where(np.arange(m) % 2 == 0, 1e-3, 0.5)[:, None] * rng.normal(size=(m, 3))
    apex = base.mean(axis=1) + lift
    tets = np.concatenate([base, apex[:, None]], axis=1)
    new_faces = np.stack([tets[:, [0, 1, 3]], tets[:, [1, 2, 3]]], axis=1)
    # points: random, and some placed inside each tetrahedron, near and far from the new faces
    w = rng.dirichlet(np.ones(4), size=(m, 3))
    inner = np.einsum("tsk,tkj->tsj", w, tets).reshape(-1, 3)
    pts = np.concatenate([rng.uniform(-1, 1, (400, 3)), inner])
    on_tol = 1e-4
    got = fm._points_unsafe_in_tetra(cKDTree(pts), pts, tets, new_faces, on_tol)
    want = np.zeros(m, bool)
    for i in range(m):
        M = np.vstack([tets[i].T, np.ones(4)])
        bary = np.linalg.solve(M, np.vstack([pts.T, np.ones(len(pts))]))
        inside = np.flatnonzero((bary >= -1e-12).all(axis=0))
        if len(inside) == 0:
            continue
        p = pts[inside]
        f = new_faces[i]
        d1, _ = point_triangle_distance(p, *[np.broadcast_to(f[0, k], p.shape) for k in range(3)])
        d2, _ = point_triangle_distance(p, *[np.broadcast_to(f[1, k], p.shape) for k in range(3)])
        want[i] = (np.minimum(d1, d2) > on_tol).any()
    assert want.any() and not want.all()
    assert np.array_equal(got, want)
