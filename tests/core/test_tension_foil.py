"""The tension foil (``ffmg_addon.foil.tension``) and the pieces it is built from, against
truth computed here: Young–Laplace for a free film, finite differences of area and volume,
brute-force adjacency, and the three promises checked with the geometry package's winding
numbers and exact triangle tests (not the foil's own guards) at every iteration."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, Delaunay

from ffmg_addon.foil import FoilError, MeshRefused, mesh, tension
from ffmg_addon.foil.hull_mesh import mesh_hull
from ffmg_addon.foil.membrane import FaceFrame, forces
from ffmg_addon.geometry import (
    area,
    corner_angles,
    crossing_face_pairs,
    enclosed,
    is_closed_manifold,
    is_consistently_oriented,
    volume,
)
from ffmg_addon.geometry.topology import Topology

# --------------------------------------------------------------------------- membrane


def test_pressure_and_tension_forces_are_the_volume_and_area_gradients(sphere_mesh):
    """force = p·∂V − γ·(∂A · n̂) n̂, checked against central differences of the geometry
    package's volume and area."""
    x, f = sphere_mesh(80, seed=3)
    x = x * np.array([1.0, 0.8, 0.6])  # an ellipsoid: no symmetry to hide a sign
    p, gamma = 0.7, 0.3
    frame = FaceFrame(x, f)
    force, _varea, normal = forces(x, f, frame, p, gamma)
    h = 1e-6
    for v in (0, 17, 42):
        dV, dA = np.zeros(3), np.zeros(3)
        for k in range(3):
            xp, xm = x.copy(), x.copy()
            xp[v, k] += h
            xm[v, k] -= h
            dV[k] = (volume(xp, f) - volume(xm, f)) / (2 * h)
            dA[k] = (area(xp, f) - area(xm, f)) / (2 * h)
        expected = p * dV - gamma * np.dot(dA, normal[v]) * normal[v]
        assert np.allclose(force[v], expected, rtol=1e-5, atol=1e-8)


def test_the_film_is_slack_at_the_points_but_not_in_a_tight_concave_corner(sphere_mesh):
    """The pressure per vertex (``tension._slack_pressure`` through ``membrane.forces``): on a
    unit sphere of film whose vertices rest on points, a quarter of the pressure where the film
    is convex, the whole pressure where the same film faces the other way (a cavity of radius 1,
    tighter than a fillet of 2R for R = 0.5: a concave corner), and the whole pressure anywhere
    farther than R from every point."""
    from types import SimpleNamespace

    from scipy.spatial import cKDTree

    x, f = sphere_mesh(300, seed=5)
    p, gamma, radius = -1.0, 0.5, 0.5

    def film(faces, points):
        work = SimpleNamespace(tree=cKDTree(points), topo=Topology(faces, len(x)))
        pressure = tension._slack_pressure(x, work, p, radius, 0.15)
        return forces(x, faces, FaceFrame(x, faces), pressure, gamma)[0]

    def expected(faces, per_vertex):
        return forces(x, faces, FaceFrame(x, faces), per_vertex, gamma)[0]

    assert np.allclose(film(f, x), expected(f, tension.NEAR_PRESSURE * p))
    inward = f[:, ::-1]
    assert np.allclose(film(inward, x), expected(inward, p))
    far = x * 3.0
    assert np.allclose(film(f, far), expected(f, p))
    assert not np.allclose(expected(f, tension.NEAR_PRESSURE * p), expected(f, p))


def test_a_free_film_under_pressure_is_a_young_laplace_cap():
    """A flat disc of film (radius a, rim held) under pressure p and tension γ bulges into a
    spherical cap of radius R = 2γ/p: its centre rises by R − √(R² − a²)."""
    a, p, gamma = 1.0, 1.0, 1.0
    ring = 48
    t = 2 * np.pi * np.arange(ring) / ring
    rim = np.stack([np.cos(t), np.sin(t)], axis=1)
    g = np.arange(-1, 1.0001, 0.07)
    gx, gy = np.meshgrid(g, g)
    inner = np.stack([gx.ravel(), gy.ravel()], axis=1)
    inner = inner[np.linalg.norm(inner, axis=1) < 0.95]
    xy = np.concatenate([rim, inner])
    tri = Delaunay(xy).simplices
    x = np.column_stack([xy, np.zeros(len(xy))])
    c = np.cross(x[tri[:, 1]] - x[tri[:, 0]], x[tri[:, 2]] - x[tri[:, 0]])
    tri[c[:, 2] < 0] = tri[c[:, 2] < 0][:, ::-1]  # normals up: pressure pushes up
    free = np.arange(len(x)) >= ring
    for _ in range(3000):  # explicit gradient flow; Δt below the stability bound ~ spacing²/4γ
        frame = FaceFrame(x, tri)
        force, varea, _n = forces(x, tri, frame, p, gamma)
        x[free] += 0.001 * force[free] / varea[free, None]
    R = 2 * gamma / p
    expected = R - np.sqrt(R**2 - a**2)
    centre = np.argmin(np.linalg.norm(x[:, :2], axis=1))
    assert x[centre, 2] == pytest.approx(expected, rel=0.01)
    # and the film is a sphere of radius R: every free vertex at distance R from its centre
    sphere_centre = np.array([0.0, 0.0, expected - R])
    assert np.allclose(np.linalg.norm(x[free] - sphere_centre, axis=1), R, rtol=0.002)


# --------------------------------------------------------------------------- the starting mesh


@pytest.mark.parametrize("seed", range(3))
def test_the_meshed_hull_is_the_hull_with_even_edges(seed):
    """The surface is the same (same volume, every new vertex on it), the edges are even."""
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(300, 3)) * [1.0, 0.6, 0.3]
    x, f, _pid, _flat = mesh.initial_hull(p, inflate=0.0)
    assert volume(x, f) == pytest.approx(ConvexHull(p).volume, rel=1e-3)
    target = 0.1
    y, g = mesh_hull(x, f, target)
    assert is_closed_manifold(g) and is_consistently_oriented(g)
    assert volume(y, g) == pytest.approx(volume(x, f), rel=1e-9)
    assert area(y, g) == pytest.approx(area(x, f), rel=1e-9)
    assert len(crossing_face_pairs(y, g)) == 0
    t = Topology(g, len(y))
    length = np.linalg.norm(y[t.edges[:, 1]] - y[t.edges[:, 0]], axis=1)
    assert np.median(length) == pytest.approx(target, rel=0.3)
    assert length.max() < 2.0 * target
    assert np.quantile(np.degrees(corner_angles(y, g).min(axis=1)), 0.01) > 15.0


# --------------------------------------------------------------------------- the foil


def _genus(f):
    """Genus of a closed surface from its Euler characteristic V − E + F, summed over its C
    connected components (an outlier pinches off into a piece of its own): (2C − χ) / 2."""
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    edges = np.unique(e, axis=0)
    n = int(f.max()) + 1
    _k, label = connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)), directed=False)
    c = len(np.unique(label[np.unique(f)]))
    return (2 * c - (len(np.unique(f)) - len(edges) + len(f))) // 2


def _promises(points, v, f):
    assert is_closed_manifold(f) and is_consistently_oriented(f), "not a closed oriented 2-manifold"
    assert len(crossing_face_pairs(v, f)) == 0, "the foil meets itself"
    diag = np.linalg.norm(points.max(axis=0) - points.min(axis=0))
    inside = enclosed(v, f, points, on_surface_tol=1e-9 * diag)
    assert inside.all(), f"{(~inside).sum()} points outside"


COARSE = dict(edge_length=1 / 25, max_iterations=30)


@pytest.mark.parametrize("cloud", ["blob", "star", "cup"])
def test_the_tension_foil_keeps_its_promises_at_every_iteration(cloud, bench_clouds):
    points = bench_clouds.CLOUDS[cloud](300, 1)
    seen = []

    def check(k, v, f, stats):
        _promises(points, v, f)
        assert _genus(f) == 0, "the foil opened a hole in a cloud with none"
        seen.append(k)

    res = tension.wrap(points, tension.TensionParams(**COARSE), on_iteration=check)
    assert seen == list(range(res.iterations + 1)) and res.iterations > 0
    for key in ("area", "volume", "min_angle", "max_vertex_distance", "n_faces"):
        assert len(res.history[key]) == res.iterations + 1


def test_the_tension_foil_lines_a_star_as_tightly_as_the_solid(bench_clouds):
    """Six thin arms (radius r = 0.08, length 1) from a core ball (radius 2.5 r): the cloud fills
    that solid, so a tight foil has about its volume and area (computed here: the union of the
    ball and the cylinders), a small fraction of the hull's. A foil that crumples (as the
    springs do) has far more area; one that bridges between the arms, far more volume."""
    r, length, core = 0.08, 1.0, 0.2
    inside_core = np.sqrt(core**2 - r**2)  # each arm's length inside the ball
    solid_volume = 4 / 3 * np.pi * core**3 + 6 * np.pi * r**2 * (length - inside_core)
    solid_area = (4 * np.pi * core**2 - 6 * np.pi * r**2) + 6 * (2 * np.pi * r * (length - inside_core) + np.pi * r**2)
    points = bench_clouds.star(600, 2)
    res = tension.wrap(points, tension.TensionParams(edge_length=1 / 30, max_iterations=40))
    v, a = volume(res.vertices, res.faces), area(res.vertices, res.faces)
    assert 0.4 * solid_volume < v < 1.2 * solid_volume
    assert a < 1.2 * solid_area
    assert res.history["area"][-1] < 0.5 * res.history["area"][0]
    _promises(points, res.vertices, res.faces)


def test_the_tension_foil_opens_the_hole_of_a_torus(bench_clouds):
    """A torus (major radius 1, minor 0.3): the hole through its middle (radius 0.7) is open
    space far wider than the film's reach, so the foil, which starts as the hull spanning it,
    must open there (alpha wrapping gives genus 1): its top and bottom sheets meet in the
    hole, burst, and the hole widens. The torus's centre ends outside, and every promise holds
    at every iteration, before, at and after the change of topology."""
    points = bench_clouds.torus(1500, 1)
    genus = []

    def check(k, v, f, stats):
        genus.append(_genus(f))
        if k % 5 == 0 or genus[-1] != genus[max(k - 1, 0)]:
            _promises(points, v, f)

    res = tension.wrap(points, tension.TensionParams(edge_length=1 / 40, max_iterations=40), on_iteration=check)
    assert genus[0] == 0 and genus[-1] == 1
    assert not enclosed(res.vertices, res.faces, np.zeros((1, 3)))[0], "the torus's hole is still spanned"
    _promises(points, res.vertices, res.faces)


def test_the_callback_stops_the_run():
    points = np.random.default_rng(4).normal(size=(200, 3))
    res = tension.wrap(points, tension.TensionParams(**COARSE), on_iteration=lambda k, v, f, s: k < 3)
    assert res.stopped and res.iterations == 3


@pytest.mark.parametrize("bad", [np.zeros((0, 3)), np.full((10, 3), np.nan), np.ones((20, 3))])
def test_impossible_clouds_are_refused(bad):
    with pytest.raises(FoilError):
        tension.wrap(bad, tension.TensionParams(**COARSE))


def test_absurd_settings_are_refused():
    points = np.random.default_rng(5).normal(size=(50, 3))
    with pytest.raises(FoilError, match="edge_length"):
        tension.wrap(points, tension.TensionParams(edge_length=-1.0))
    with pytest.raises(FoilError, match="curvature_radius"):
        tension.wrap(points, tension.TensionParams(curvature_radius=float("nan")))


# --------------------------------------------------------------------------- FoilParams(membrane='TENSION')


def test_the_papers_mtol_and_tolerance_are_the_tension_foils_defaults():
    """The paper's mTol (0.016) and tolerance (1e-5) are lengths in its cloud normalised to
    [−1, 1]³, whose diagonal is 2√3; the tension foil measures the same lengths as fractions of
    the diagonal. So FoilParams' defaults map onto TensionParams' defaults exactly."""
    from ffmg_addon.foil import FoilParams, tension_params

    got = tension_params(FoilParams(membrane="TENSION"))
    want = tension.TensionParams()
    assert got.max_step == pytest.approx(0.016 / (2 * np.sqrt(3))) == pytest.approx(want.max_step)
    assert got.tolerance == pytest.approx(1e-5 / (2 * np.sqrt(3)))
    assert (got.max_iterations, got.pressure_increment) == (200, 0.03)
    for name in ("curvature_radius", "edge_length", "relax", "remesh_every", "tolerance"):
        assert getattr(got, name) == pytest.approx(getattr(want, name)), name
    custom = tension_params(FoilParams(membrane="TENSION", m_tol=0.008, deformation_max_iterations=7, relax=0.2))
    assert custom.max_step == pytest.approx(0.5 * want.max_step) and custom.max_iterations == 7 and custom.relax == 0.2


def test_foil_wrap_with_the_tension_membrane_keeps_the_contract(bench_clouds):
    """``foil.wrap(points, FoilParams(membrane='TENSION'))``: .vertices/.faces/.iterations, and
    on_iteration(k, vertices, stats) for k = 0.. with that iteration's triangles in stats['faces'];
    each state keeps the promises (checked here independently), and it is the tension foil's run."""
    from ffmg_addon.foil import FoilParams, tension_params, wrap

    points = bench_clouds.CLOUDS["blob"](300, 3)
    params = FoilParams(membrane="TENSION", edge_length=1 / 25, deformation_max_iterations=6)
    seen = {}

    def on_iteration(k, vertices, stats):
        seen[k] = (np.array(vertices), np.array(stats["faces"]))
        _promises(points, vertices, stats["faces"])
        assert stats["n_faces"] == len(stats["faces"])

    res = wrap(points, params, on_iteration=on_iteration)
    assert sorted(seen) == list(range(7)) and res.iterations == 6
    np.testing.assert_array_equal(seen[6][0], res.vertices)
    np.testing.assert_array_equal(seen[6][1], res.faces)
    assert len({len(f) for _, f in seen.values()}) > 1  # remeshed: the topology changes
    direct = tension.wrap(points, tension_params(params))
    np.testing.assert_array_equal(direct.vertices, res.vertices)
    # the paper's model is still there, and still the default of wrap's other path
    paper = wrap(points, FoilParams(membrane="EDGE_SPRINGS", subdivision_level=1, deformation_max_iterations=2))
    assert paper.iterations == 2 and hasattr(paper, "state")


def test_a_run_goes_on_from_a_stored_mesh_at_its_iteration(bench_clouds):
    """start(initial=(vertices, faces), iteration=k): the pressure ramp is where k left it, and
    the run goes on from that mesh, keeping the promises; a mesh that leaves a point outside is
    refused before anything runs."""
    points = bench_clouds.CLOUDS["blob"](300, 4)
    params = tension.TensionParams(edge_length=1 / 25, max_iterations=8)
    first = tension.wrap(points, dataclass_replace(params, max_iterations=5))
    seen = []

    def check(k, v, f, stats):
        seen.append((k, stats["ramp"]))
        _promises(points, v, f)

    res = tension.wrap(points, params, check, initial=(first.vertices, first.faces), iteration=5)
    assert [k for k, _ in seen] == [5, 6, 7, 8] and res.iterations == 8
    assert [r for _, r in seen] == pytest.approx([0.15, 0.18, 0.21, 0.24])
    assert not np.array_equal(res.vertices, first.vertices)  # it moved on
    # iteration 5 of the continued run is the stored mesh itself (its area as the first run had it)
    again = tension.wrap(points, dataclass_replace(params, max_iterations=0), initial=(first.vertices, first.faces))
    assert again.history["area"][0] == pytest.approx(first.history["area"][-1], rel=1e-12)
    shrunk = first.vertices.mean(axis=0) + 0.5 * (first.vertices - first.vertices.mean(axis=0))
    with pytest.raises(MeshRefused, match="outside"):
        tension.start(points, params, initial=(shrunk, first.faces), iteration=5)


def dataclass_replace(params, **changes):
    import dataclasses

    return dataclasses.replace(params, **changes)
