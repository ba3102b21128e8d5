"""A foil continued from an edited mesh, and a foil started from a closed mesh of the caller's.

The edits are made here with plain array operations (a vertex moved, faces split at their
centroids, a vertex's fan removed and its hole refilled from one corner); the foil is then checked
against truths computed here: a brute-force generalized winding number (van Oosterom–Strackee solid
angles), edge counting for closure and orientation, and the exact triangle-pair test over every
pair of faces. The meshes come "from Blender": float32-rounded, as a shape key holds them.
"""

import numpy as np
import pytest

from ffmg_addon.foil import FoilParams, FoilState, MeshRefused, check_mesh, continue_from, start, step
from ffmg_addon.foil.edited import differs
from ffmg_addon.geometry import adjacent_intersections, brute_force_intersections, crossing_face_pairs

PARAMS = FoilParams(subdivision_level=2, deformation_max_iterations=200)
# Blender's float32 coordinates: "on the surface" within this fraction of the largest coordinate
ON_SURFACE = 1e-6


def _winding(vertices, faces, points):
    a, b, c = (vertices[faces[:, i]][None] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
    den += np.einsum("pfi,pfi->pf", c, a) * lb
    return (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)


def _distance_to_vertices(vertices, points):
    return np.min(np.linalg.norm(points[:, None] - vertices[None], axis=2), axis=1)


def _outside(vertices, faces, points):
    """Points neither inside (winding > ½) nor on a vertex (float32 rounding of a snapped one)."""
    scale = np.abs(np.concatenate([vertices, points])).max()
    on = _distance_to_vertices(vertices, points) <= ON_SURFACE * scale
    return np.flatnonzero((_winding(vertices, faces, points) <= 0.5) & ~on)


def _closed_oriented(faces):
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    directed = np.unique(he, axis=0)
    undirected, counts = np.unique(np.sort(he, axis=1), axis=0, return_counts=True)
    return len(directed) == len(he) and (counts == 2).all() and len(undirected) * 2 == len(he)


def _assert_promises(vertices, faces, points):
    assert _closed_oriented(faces)
    assert len(_outside(vertices, faces, points)) == 0
    assert len(brute_force_intersections(vertices, faces)) == 0


def _blob(n=300, seed=1):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3)) * [1.0, 1.6, 0.6]
    p[: n // 4, 2] -= 1.2 * np.abs(p[: n // 4, 0])
    return p


@pytest.fixture(scope="module")
def stored():
    """A foil 20 iterations in, and its cloud (a state snapshot: each test takes a fresh copy)."""
    points = _blob()
    state = start(points, PARAMS)
    step(state, points, PARAMS, n=20)
    return points, state.to_dict()


def _fresh(stored):
    points, d = stored
    state = FoilState.from_dict(d)
    return points, state, state.to_cloud().astype(np.float32).astype(np.float64), state.faces.copy()


def _free_vertices_far_from_points(state, points, k):
    x = state.to_cloud()
    far = _distance_to_vertices(points, x)
    order = np.argsort(-far)
    return order[~state.fixed[order]][:k]


def _run_keeping_promises(state, points, n):
    seen = []

    def check(k, x, stats):
        _assert_promises(x, state.faces, points)
        seen.append(k)

    step(state, points, PARAMS, n=n, on_iteration=check)
    assert len(seen) == n


def _first_step_bound(state):
    """How far one iteration can take a vertex (cloud units): its capped move plus a snap."""
    return (PARAMS.m_tol + PARAMS.snapping_tolerance) * float(np.max(state.half)) * (1 + 1e-9)


def test_an_unedited_foil_read_back_is_the_stored_foil(stored):
    _, state, x, f = _fresh(stored)
    rolled = np.roll(f[::-1], 1, axis=1)  # other order, each triangle started at another corner
    assert not differs(state.to_cloud(), state.faces, x, rolled)
    y = x.copy()
    y[7, 1] += 1e-3
    assert differs(state.to_cloud(), state.faces, y, f)
    assert differs(state.to_cloud(), state.faces, x, f[:, ::-1])  # the winding is part of the mesh
    assert differs(state.to_cloud(), state.faces, x[:-1], f[f.max(axis=1) < len(x) - 1])


def test_vertices_moved_outward_start_the_next_frame_and_the_rest_is_carried(stored):
    points, state, x, f = _fresh(stored)
    before = state.to_dict()
    moved = _free_vertices_far_from_points(state, points, 12)
    c = points.mean(axis=0)
    y = x.copy()
    y[moved] += 0.8 * (y[moved] - c) / np.linalg.norm(y[moved] - c, axis=1, keepdims=True)
    new = continue_from(state, points, y, f)
    for k, v in before.items():  # the stored state is left as it was
        np.testing.assert_array_equal(np.asarray(state.to_dict()[k]), np.asarray(v), err_msg=k)
    assert new.iteration == state.iteration and new.ramp == state.ramp
    np.testing.assert_allclose(new.to_cloud(), y, atol=1e-6)
    kept = np.setdiff1d(np.arange(len(x)), moved)
    np.testing.assert_array_equal(new.vertices[kept], state.vertices[kept])  # exact, not the float32 copy
    np.testing.assert_array_equal(new.fixed, state.fixed)  # only free vertices moved
    np.testing.assert_array_equal(new.point_id, state.point_id)
    for name in ("last_move", "damping", "snap_wait"):
        np.testing.assert_array_equal(new.motion[name][kept], state.motion[name][kept], err_msg=name)
    assert (new.motion["last_move"][moved] == 0).all() and (new.motion["damping"][moved] == 1).all()
    guess = new.motion["solver_guess"]  # the implicit solve's first guess, held 3×V
    np.testing.assert_array_equal(guess[:, kept], state.motion["solver_guess"][:, kept])
    assert (guess[:, moved] == 0).all()
    # an edge keeps its rest length only where both its ends stayed
    e = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
    touched = np.isin(e, moved).any(axis=1)
    np.testing.assert_array_equal(new.rest[~touched], state.rest[~touched])
    np.testing.assert_allclose(
        new.rest[touched], np.linalg.norm(np.diff(new.vertices[e[touched]], axis=1)[:, 0], axis=1)
    )
    # the frame after the edit starts from the edited positions
    first = {}
    step(new, points, PARAMS, n=1, on_iteration=lambda k, xk, s: first.setdefault(k, np.array(xk)))
    assert np.linalg.norm(first[state.iteration + 1] - y, axis=1).max() <= _first_step_bound(new) + 1e-6
    assert np.linalg.norm(y[moved] - x[moved], axis=1).min() > 2 * _first_step_bound(new)
    _run_keeping_promises(new, points, 12)
    assert not new.warnings  # still star-shaped from the centre of mass: the fast guard runs on


def _split_at_centroids(x, f, which):
    """Faces ``which`` split 1→3 at their centroids (new vertices appended)."""
    centres = x[f[which]].mean(axis=1)
    m = len(x) + np.arange(len(which))
    a, b, c = f[which].T
    kids = np.concatenate([np.stack([a, b, m], 1), np.stack([b, c, m], 1), np.stack([c, a, m], 1)])
    keep = np.setdiff1d(np.arange(len(f)), which)
    return np.concatenate([x, centres]).astype(np.float32).astype(np.float64), np.concatenate([f[keep], kids])


def test_subdivided_faces_keep_the_foil_and_its_state_elsewhere(stored):
    points, state, x, f = _fresh(stored)
    which = np.arange(0, len(f), 7)
    y, g = _split_at_centroids(x, f, which)
    new = continue_from(state, points, y, g)
    assert len(new.vertices) == len(x) + len(which)
    np.testing.assert_array_equal(new.vertices[: len(x)], state.vertices)
    np.testing.assert_array_equal(new.fixed[: len(x)], state.fixed)
    assert not new.fixed[len(x) :].any() and (new.point_id[len(x) :] == -1).all()
    _run_keeping_promises(new, points, 10)
    assert not new.warnings


def test_a_dissolved_and_refilled_patch(stored):
    points, state, x, f = _fresh(stored)
    v = _free_vertices_far_from_points(state, points, 1)[0]
    fan = np.flatnonzero((f == v).any(axis=1))
    # the ring around v, in order: follow each fan face's edge opposite v
    nxt = {}
    for tri in f[fan]:
        k = int(np.flatnonzero(tri == v)[0])
        nxt[int(tri[(k + 1) % 3])] = int(tri[(k + 2) % 3])
    ring = [next(iter(nxt))]
    while len(ring) < len(nxt):
        ring.append(nxt[ring[-1]])
    fill = np.array([[ring[0], ring[i], ring[i + 1]] for i in range(1, len(ring) - 1)])
    g = np.concatenate([np.delete(f, fan, axis=0), fill])
    # drop v: the vertices after it shift down by one
    y = np.delete(x, v, axis=0)
    g = np.where(g > v, g - 1, g)
    new = continue_from(state, points, y, g)
    assert len(new.vertices) == len(x) - 1
    old = np.delete(np.arange(len(x)), v)
    np.testing.assert_array_equal(new.vertices, state.vertices[old])
    np.testing.assert_array_equal(new.point_id, state.point_id[old])
    _run_keeping_promises(new, points, 10)


def test_an_inward_push_past_the_points_is_refused_with_the_count(stored):
    points, state, x, f = _fresh(stored)
    before = state.to_dict()
    c = points.mean(axis=0)
    v = _free_vertices_far_from_points(state, points, 1)[0]
    ring = np.unique(f[(f == v).any(axis=1)])
    y = x.copy()
    y[ring] = c + 0.3 * (y[ring] - c)
    outside = _outside(y, f, points)
    assert len(outside) > 0
    with pytest.raises(
        MeshRefused, match=f"^{len(outside)} points? of the cloud (is|are) outside the edited foil"
    ) as err:
        continue_from(state, points, y, f)
    assert sorted(err.value.check.outside) == sorted(outside)
    for k, value in before.items():
        np.testing.assert_array_equal(np.asarray(state.to_dict()[k]), np.asarray(value), err_msg=k)


def test_a_hole_or_a_fold_is_refused_and_says_where(stored):
    points, state, x, f = _fresh(stored)
    with pytest.raises(MeshRefused, match="not closed: 3 edges border a hole") as err:
        continue_from(state, points, x, f[1:])
    a, b, c = f[0]
    where = [x[[a, b]].mean(axis=0), x[[b, c]].mean(axis=0), x[[c, a]].mean(axis=0)]
    said = err.value.check.problems[0][1]
    assert min(np.linalg.norm(said - w) for w in where) < 1e-6  # x is the float32 copy
    # a vertex pulled through the far side of the foil
    v = _free_vertices_far_from_points(state, points, 1)[0]
    y = x.copy()
    y[v] = points.mean(axis=0) - 2.5 * (y[v] - points.mean(axis=0))
    assert len(brute_force_intersections(y, f)) > 0
    with pytest.raises(MeshRefused, match="intersects itself"):
        continue_from(state, points, y, f)
    with pytest.raises(MeshRefused, match="no area"):
        z, exact = x.copy(), state.to_cloud()  # the corners that stay keep their exact positions
        z[f[0, 2]] = exact[f[0, 0]] + 0.5 * (exact[f[0, 1]] - exact[f[0, 0]])  # a corner onto its opposite edge
        continue_from(state, points, z, f)


def _uv_sphere(centre, radius, rings=16, segments=24):
    """A UV sphere as Blender makes it: quads between the rings, triangle fans at the poles,
    wound outward; the quads split along one diagonal."""
    theta = np.pi * np.arange(1, rings) / rings
    phi = 2 * np.pi * np.arange(segments) / segments
    t, p = np.meshgrid(theta, phi, indexing="ij")
    body = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    v = np.concatenate([[[0, 0, 1]], body, [[0, 0, -1]]]) * radius + centre
    idx = 1 + np.arange((rings - 1) * segments).reshape(rings - 1, segments)
    nxt = np.roll(idx, -1, axis=1)
    top = np.stack([np.zeros(segments, int), idx[0], nxt[0]], 1)
    bottom = np.stack([np.full(segments, len(v) - 1), nxt[-1], idx[-1]], 1)
    a, b, c, d = idx[:-1].ravel(), idx[1:].ravel(), nxt[1:].ravel(), nxt[:-1].ravel()
    quads = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return v.astype(np.float32).astype(np.float64), np.concatenate([top, quads, bottom])


def test_a_uv_sphere_around_the_cloud_starts_a_valid_foil():
    points = _blob(seed=4)
    c = points.mean(axis=0)
    radius = 1.05 * np.linalg.norm(points - c, axis=1).max()
    v, f = _uv_sphere(c, radius)
    assert len(_outside(v, f, points)) == 0 and _closed_oriented(f)
    for faces in (f, f[:, ::-1]):  # wound inward, it is turned outward
        state = start(points, PARAMS, initial=(v, faces))
        assert state.iteration == 0 and not state.fixed.any() and len(state.vertices) == len(v)
        np.testing.assert_allclose(state.to_cloud(), v, atol=1e-9 * radius)
        _assert_promises(state.to_cloud(), state.faces, points)
    volume0 = _volume(state.to_cloud(), state.faces)
    _run_keeping_promises(state, points, 25)
    assert _volume(state.to_cloud(), state.faces) < 0.8 * volume0  # it contracted
    assert state.fixed.any()  # and snapped onto points


def _volume(x, f):
    return float(np.einsum("ij,ij->", x[f[:, 0]], np.cross(x[f[:, 1]], x[f[:, 2]])) / 6.0)


def test_a_start_mesh_that_misses_points_or_is_open_is_refused():
    points = _blob(seed=4)
    c = points.mean(axis=0)
    small = 0.5 * np.linalg.norm(points - c, axis=1).max()
    v, f = _uv_sphere(c, small)
    outside = _outside(v, f, points)
    with pytest.raises(MeshRefused, match=f"^{len(outside)} points of the cloud are outside the start mesh"):
        start(points, PARAMS, initial=(v, f))
    big, f = _uv_sphere(c, 4 * small)
    with pytest.raises(MeshRefused, match="not closed"):
        start(points, PARAMS, initial=(big, f[:-5]))
    # a loose vertex is dropped, not refused
    state = start(points, PARAMS, initial=(np.concatenate([big, [[9.0, 9.0, 9.0]]]), f))
    assert len(state.vertices) == len(big)


def test_check_mesh_on_a_tetrahedron():
    """Hand-checked: a tetrahedron around the origin encloses the origin, not (5, 0, 0), which is
    4 from its nearest edge, (1, 1, 1)-(1, -1, -1)."""
    v = np.array([[1.0, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    f = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    assert _volume(v, f) > 0
    assert check_mesh(v, f, np.zeros((1, 3))).ok
    check = check_mesh(v, f, np.array([[0.0, 0, 0], [5, 0, 0], [0, 0.1, 0]]), "the tetrahedron")
    assert list(check.outside) == [1]
    assert check.message() == (
        "1 point of the cloud is outside the tetrahedron; the farthest out, 4 from it, is at (5, 0, 0)"
    )


def test_an_earlier_foil_as_the_start_is_put_back_on_its_points():
    """An earlier foil read back from Blender has its snapped vertices on their points only up to
    float32 rounding, which can leave a point a hair outside: they are snapped again, exactly, and
    the fast guard runs on."""
    points = _blob(seed=5) + [0.3, 0.1, -0.2]  # coordinates float32 does not hold exactly
    earlier = start(points, PARAMS)
    step(earlier, points, PARAMS, n=25)
    v = earlier.to_cloud().astype(np.float32).astype(np.float64)
    on = np.flatnonzero(earlier.fixed)
    assert (np.abs(v[on] - points[earlier.point_id[on]]) > 0).any()  # rounded off their points
    state = start(points, PARAMS, initial=(v, earlier.faces))
    np.testing.assert_array_equal(state.fixed, earlier.fixed)
    np.testing.assert_allclose(state.to_cloud()[on], points[state.point_id[on]], rtol=0, atol=1e-13)  # a round trip
    _run_keeping_promises(state, points, 5)
    assert not state.warnings


def test_a_vertex_moved_onto_a_cloud_point_is_snapped_there(stored):
    points, state, x, f = _fresh(stored)
    taken = set(state.point_id[state.point_id >= 0])
    d = np.linalg.norm(x[:, None] - points[None], axis=2)
    d[state.fixed] = np.inf
    d[:, sorted(taken)] = np.inf
    v, pt = np.unravel_index(np.argmin(d), d.shape)  # the closest free vertex and free point
    y = x.copy()
    y[v] = points[pt].astype(np.float32)  # as Blender's snapping to the cloud puts it
    new = continue_from(state, points, y, f)
    assert new.fixed[v] and not state.fixed[v]
    np.testing.assert_allclose(new.to_cloud()[v], points[pt], rtol=0, atol=1e-13)
    _run_keeping_promises(new, points, 5)


def _polycube(occupied, size):
    """The boundary of a union of cubes (``occupied``: bool grid, cells of ``size``), as outward
    triangles: each face between a full and an empty cell, two triangles, wound counter-clockwise
    seen from the empty side."""
    occ = np.pad(np.asarray(occupied, dtype=np.int8), 1)
    n = np.array(occ.shape) + 1  # grid points per axis
    quads = []
    for a in range(3):
        b, c = (a + 1) % 3, (a + 2) % 3
        diff = np.diff(occ, axis=a)  # -1: full below, empty above (normal +a); +1: the other way
        for sign in (-1, 1):
            cells = np.argwhere(diff == sign)
            base = cells.copy()
            base[:, a] += 1  # the plane between the two cells
            corners = []
            for db, dc in ((0, 0), (1, 0), (1, 1), (0, 1)):
                p = base.copy()
                p[:, b] += db
                p[:, c] += dc
                corners.append(np.ravel_multi_index(p.T, n))
            q = np.stack(corners, axis=1)
            quads.append(q if sign == -1 else q[:, ::-1])
    q = np.concatenate(quads)
    used, inverse = np.unique(q, return_inverse=True)
    q = inverse.reshape(-1, 4)
    vertices = (np.stack(np.unravel_index(used, n), axis=1) - 1) * size
    faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    return vertices.astype(np.float64), faces


def test_a_start_mesh_not_star_shaped_runs_under_the_general_guard():
    """A U-shaped box around a U-shaped cloud: the inner walls of its arms face away from the
    cloud's centre of mass, so the star guard cannot take it; the general guard keeps the promises."""
    shape = np.zeros((12, 8, 4), dtype=bool)  # a U of 3×2 cubes of 4 cells each, 1 cube deep
    shape[:, :4] = True
    shape[:4, 4:] = shape[8:, 4:] = True
    v, f = _polycube(shape, 0.25)
    assert _closed_oriented(f) and _volume(v, f) == pytest.approx(5.0)
    rng = np.random.default_rng(7)
    cubes = np.array([[0, 0], [1, 0], [2, 0], [0, 1], [2, 1]])
    points = np.concatenate([np.c_[rng.uniform(0.1, 0.9, (60, 2)) + k, rng.uniform(0.1, 0.9, 60)] for k in cubes])
    c = points.mean(axis=0)
    assert c[0] > 1 and c[1] < 1  # in the bottom's middle cube: the arms' inner walls face away from it
    state = start(points, PARAMS, initial=(v, f))
    _assert_promises(state.to_cloud(), state.faces, points)
    _run_keeping_promises(state, points, 6)
    assert any("general" in w for w in state.warnings)
    assert _volume(state.to_cloud(), state.faces) < 5.0


def test_a_fold_onto_a_neighbour_is_refused_as_the_whole_mesh_check_counts_it(stored):
    """A vertex moved into the plane of the face across one of its edges folds its face flat onto
    that one (they share the edge and overlap beyond it). The edit's check looks only around the
    changed faces; it counts what the check of the whole mesh counts."""
    points, state, x, f = _fresh(stored)
    exact = state.to_cloud()  # the vertices the edit leaves keep these positions
    d = _free_vertices_far_from_points(state, points, 1)[0]
    tri = f[np.flatnonzero((f == d).any(axis=1))[0]]
    k = int(np.flatnonzero(tri == d)[0])
    a, b = tri[(k + 1) % 3], tri[(k + 2) % 3]
    across = f[(f == a).any(axis=1) & (f == b).any(axis=1) & ~(f == d).any(axis=1)][0]
    c = across[(across != a) & (across != b)][0]
    y = x.copy()
    y[d] = exact[a] + 0.5 * (exact[b] - exact[a]) + 0.3 * (exact[c] - 0.5 * (exact[a] + exact[b]))
    z = exact.copy()
    z[d] = y[d]
    assert len(adjacent_intersections(z, f)) > 0  # a fold, which self_intersections leaves out
    whole = check_mesh(z, f, points, "the edited foil")
    n = len(crossing_face_pairs(z, f))
    assert f"intersects itself: {n} pairs of faces cross" in whole.message()
    with pytest.raises(MeshRefused, match=f"intersects itself: {n} pairs of faces cross"):
        continue_from(state, points, y, f)
