"""The star guard (ffmg_addon/foil/star.py) against independent geometry.

Its argument: with every face positively oriented seen from the centre c, and the foil never
touching c, the radial projection is a bijection, so each ray from c meets the foil exactly once
and a point lies in the cone of exactly one face. These tests check the pieces against
brute-force ray casting and the geometry package, and that the guard really holds a foil back
when a move would break a promise.
"""

import functools

import numpy as np
import pytest

from ffmg_addon.foil import FoilParams, general_guard, run, star, star_guard, start, step, wrap
from ffmg_addon.geometry import enclosed, self_intersections, volume

# These are tests of the paper's foil (edge springs), whichever membrane is FoilParams' default.
PaperParams = functools.partial(FoilParams, membrane="EDGE_SPRINGS")


def icosphere(level=2):
    """A triangulated unit sphere (the hull of a Fibonacci point set), faces outward."""
    n = 10 * 4**level + 2
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    t = np.pi * (1 + 5**0.5) * k
    r = np.sqrt(1 - z**2)
    return _hull(np.stack([r * np.cos(t), r * np.sin(t), z], axis=1))


def _ray_hits(c, directions, tri):
    """Brute force: for each ray c + t·u (t > 0), the faces it crosses (Möller–Trumbore)."""
    a, b, e = tri[:, 0], tri[:, 1], tri[:, 2]
    e1, e2 = b - a, e - a
    hits = []
    for u in directions:  # small test meshes only
        p = np.cross(u, e2)
        det = np.einsum("ij,ij->i", e1, p)
        s = c - a
        with np.errstate(divide="ignore", invalid="ignore"):
            bu = np.einsum("ij,ij->i", s, p) / det
            q = np.cross(s, e1)
            bv = q @ u / det
            t = np.einsum("ij,ij->i", e2, q) / det
        ok = (np.abs(det) > 1e-14) & (bu >= 0) & (bv >= 0) & (bu + bv <= 1) & (t > 0)
        hits.append(np.flatnonzero(ok))
    return hits


def _lumpy_sphere(rng, level=2):
    v, f = icosphere(level)
    v = v * rng.uniform(0.6, 1.4, (len(v), 1))  # radial scaling keeps it star-shaped from 0
    return v, f


def test_face_neighbours_share_the_edge():
    v, f = icosphere(2)
    from ffmg_addon.foil.mesh import edge_topology

    _, fe = edge_topology(f, len(v))
    nbr = star.face_neighbours(fe)
    for k in range(3):
        a, b = f[:, k], f[:, (k + 1) % 3]
        g = f[nbr[:, k]]
        has_a = (g == a[:, None]).any(axis=1)
        has_b = (g == b[:, None]).any(axis=1)
        assert has_a.all() and has_b.all()
    assert (nbr != np.arange(len(f))[:, None]).all()


def test_frame_volume_area_and_orientation():
    rng = np.random.default_rng(3)
    v, f = _lumpy_sphere(rng)
    c = rng.normal(scale=0.05, size=3)
    fr = star.Frame(v, f, c)
    assert fr.volume == pytest.approx(volume(v, f), rel=1e-12)
    a, b, e = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, e - a), axis=1).sum()
    assert fr.area == pytest.approx(area, rel=1e-12)
    assert fr.oriented(1e-9).all()
    # plane distance: the distance from c to each face's plane, computed directly
    n = np.cross(b - a, e - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.allclose(fr.plane_distance, np.einsum("ij,ij->i", a - c, n), atol=1e-12)
    # flipping one face is seen
    f2 = f.copy()
    f2[0] = f2[0, [0, 2, 1]]
    assert not star.Frame(v, f2, c).oriented(1e-9)[0]


def test_points_are_located_in_the_face_the_ray_from_c_crosses():
    rng = np.random.default_rng(5)
    v, f = _lumpy_sphere(rng)
    c = np.zeros(3)
    from ffmg_addon.foil.mesh import edge_topology

    _, fe = edge_topology(f, len(v))
    pts = rng.normal(size=(300, 3)) * 0.3
    guard = star.StarGuard(v, f, fe, c, pts, np.zeros(len(pts), bool), 1e-12)
    hits = _ray_hits(c, pts / np.linalg.norm(pts, axis=1, keepdims=True), v[f])
    for k, h in enumerate(hits):
        assert len(h) >= 1 and guard.pf[k] in h  # several only on a shared edge
    # slack: positive exactly for the points the mesh encloses (winding number)
    inside = enclosed(v, f, pts, on_surface_tol=0.0)
    assert ((guard.slack > 0) == inside).all()


def _state_and_work(points, params):
    st = start(points, params)
    work = run.work_for(st, points, params)
    assert isinstance(work, star_guard.StarWork)
    return st, work


def test_a_move_through_a_point_is_held_back():
    rng = np.random.default_rng(11)
    pts = rng.normal(size=(400, 3))
    params = PaperParams(subdivision_level=2)
    st, work = _state_and_work(pts, params)
    x0 = st.vertices.copy()
    # every free vertex jumps halfway to the centre: points are left outside, faces fold
    d = np.where(st.fixed[:, None], 0.0, -0.5 * (x0 - work.com))
    made = star_guard.move(st, work, d.copy(), halve=True)
    assert np.abs(made).max() < np.abs(d).max()
    v = st.to_cloud()
    assert enclosed(v, st.faces, pts, on_surface_tol=1e-9).all()
    assert len(self_intersections(v, st.faces)) == 0
    fr = star.Frame(st.vertices, st.faces, work.com)
    assert (fr.det > 0).all()


def test_a_move_across_the_centre_is_refused():
    """A free vertex sent straight through the guard's centre to the far side: the guard cuts
    the move short of the centre, and every face still faces away from it (checked here with
    plain cross products, not the guard's own frame)."""
    rng = np.random.default_rng(12)
    pts = rng.normal(size=(200, 3))
    params = PaperParams(subdivision_level=1)
    st, work = _state_and_work(pts, params)
    free = np.flatnonzero(~st.fixed)
    v0 = free[0]
    x0 = st.vertices.copy()
    c = work.com
    d = np.zeros_like(x0)
    d[v0] = 2.0 * (c - x0[v0])  # to its mirror image through c
    made = star_guard.move(st, work, d.copy(), halve=True)
    # the vertex stays on its own side of c: its direction from c has not turned over
    assert np.dot(st.vertices[v0] - c, x0[v0] - c) > 0
    assert np.linalg.norm(made[v0]) < np.linalg.norm(c - x0[v0])
    assert np.array_equal(st.vertices[np.arange(len(x0)) != v0], x0[np.arange(len(x0)) != v0])
    y, f = st.vertices, st.faces
    det = np.einsum("ij,ij->i", y[f[:, 0]] - c, np.cross(y[f[:, 1]] - c, y[f[:, 2]] - c))
    assert (det > 0).all()
    v = st.to_cloud()
    assert enclosed(v, f, pts, on_surface_tol=1e-9).all()


@pytest.mark.parametrize("seed", range(4))
def test_wrapped_foil_is_star_shaped_from_the_centre_of_mass(seed):
    """The end result, checked independently: all faces face away from the cloud's centre of mass,
    each ray from it crosses the foil exactly once, every point is enclosed."""
    rng = np.random.default_rng(seed)
    arms = [rng.normal(size=3) for _ in range(5)]
    pts = np.concatenate([rng.uniform(0, 1, (150, 1)) * a + rng.normal(scale=0.05, size=(150, 3)) for a in arms])
    res = wrap(pts, PaperParams(subdivision_level=2, deformation_max_iterations=60))
    v, f = res.vertices, res.faces
    com = pts.mean(axis=0)  # the cloud has no duplicates: the guard's centre
    a, b, e = v[f[:, 0]] - com, v[f[:, 1]] - com, v[f[:, 2]] - com
    assert (np.einsum("ij,ij->i", a, np.cross(b, e)) > 0).all()
    u = rng.normal(size=(200, 3))
    hits = _ray_hits(com, u / np.linalg.norm(u, axis=1, keepdims=True), v[f])
    assert all(len(h) == 1 for h in hits)
    assert enclosed(v, f, pts, on_surface_tol=1e-9).all()
    assert len(self_intersections(v, f)) == 0
    assert volume(v, f) < 0.6 * volume(*_hull(pts))


def _hull(pts):
    from scipy.spatial import ConvexHull

    h = ConvexHull(pts)
    f = h.simplices.copy()
    a, b, e = pts[f[:, 0]], pts[f[:, 1]], pts[f[:, 2]]
    flip = np.einsum("ij,ij->i", np.cross(b - a, e - a), h.equations[:, :3]) < 0
    f[flip] = f[flip][:, [0, 2, 1]]
    return pts, f


def test_float32_rounded_result_keeps_the_promises_far_from_the_origin():
    rng = np.random.default_rng(2)
    # a small cloud far from the origin (the demo's focal body is 0.03 wide at z = 0.97)
    pts = (rng.normal(size=(600, 3)) * [0.01, 0.01, 0.005] + [0.5, -0.3, 0.97]).astype(np.float32).astype(float)
    res = wrap(pts, PaperParams(subdivision_level=2, deformation_max_iterations=50))
    assert not any("general" in w for w in res.warnings)
    v32 = res.vertices.astype(np.float32).astype(float)
    assert len(self_intersections(v32, res.faces, eps=0.0)) == 0
    assert enclosed(v32, res.faces, pts, on_surface_tol=1e-6).all()
    a, b, e = v32[res.faces[:, 0]], v32[res.faces[:, 1]], v32[res.faces[:, 2]]
    c = res.state.to_cloud(run.work_of(res.state).com[None])[0]
    assert (np.einsum("ij,ij->i", a - c, np.cross(b - c, e - c)) > 0).all()


def test_general_guard_is_still_available_and_keeps_the_promises():
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(150, 3))
    res = wrap(pts, PaperParams(subdivision_level=1, deformation_max_iterations=10, guard="GENERAL"))
    assert isinstance(run.work_of(res.state), general_guard.GeneralWork)
    assert enclosed(res.vertices, res.faces, pts, on_surface_tol=1e-9).all()
    assert len(self_intersections(res.vertices, res.faces)) == 0


# The sliver cloud: the bench's star cloud (bench/clouds.py: a core ball and six arms) at 300
# points. Its hull has long thin triangles, so a finely subdivided foil is full of strips of
# slivers (the children of one hull triangle).


def test_moves_limited_across_the_rays_never_turn_a_face_over(bench_clouds):
    """star_guard.across_ray_limited, against independent orientation determinants: on a subdivided hull
    full of slivers, random large moves cut to the limit leave every face positively oriented
    seen from c, and keep each move's part along the vertex's ray from c whole."""
    pts = bench_clouds.star(300, 2)
    st, work = _state_and_work(pts, PaperParams(subdivision_level=3))
    x, f, c = st.vertices, st.faces, work.guard.c
    a, b, e = x[f[:, 0]] - c, x[f[:, 1]] - c, x[f[:, 2]] - c
    angles = np.degrees(
        np.arccos(
            np.clip(
                np.einsum("ij,ij->i", b - a, e - a) / np.linalg.norm(b - a, axis=1) / np.linalg.norm(e - a, axis=1),
                -1,
                1,
            )
        )
    )
    assert angles.min() < 2.0  # the test is about slivers: there are some
    rng = np.random.default_rng(0)
    u = (x - c) / np.linalg.norm(x - c, axis=1, keepdims=True)
    for scale in (0.01, 0.05, 0.2):
        d = rng.normal(scale=scale, size=x.shape)
        limited = star_guard.across_ray_limited(st, work, d)
        y = x + limited
        a, b, e = y[f[:, 0]] - c, y[f[:, 1]] - c, y[f[:, 2]] - c
        assert (np.einsum("ij,ij->i", a, np.cross(b, e)) > 0).all()
        along = np.einsum("ij,ij->i", d, u)
        assert np.allclose(np.einsum("ij,ij->i", limited, u), along, atol=1e-15)
        # the raw moves would have turned faces over
        y = x + d
        a, b, e = y[f[:, 0]] - c, y[f[:, 1]] - c, y[f[:, 2]] - c
        assert (np.einsum("ij,ij->i", a, np.cross(b, e)) <= 0).any()


def test_a_finely_subdivided_foil_over_slivers_keeps_moving(bench_clouds):
    """Holding a vertex can tip over the next sliver of a strip (the children of one thin hull
    triangle), one face per round. When the rounds ran out, the whole move was dropped, for every
    vertex. That froze this foil, level 6 over the 300-point star's hull (65k vertices), from its
    11th iteration on, and a level-6 foil of the bench's star stopped 'converged' at the hull. Now
    the move is retried cut across the rays: the foil must move every iteration and keep its
    promises (checked independently: orientation from c at every iteration, winding numbers
    where it froze and at the end)."""
    pts = bench_clouds.star(300, 2)
    params = PaperParams(subdivision_level=6, deformation_max_iterations=14)
    st = start(pts, params)
    c = run.work_for(st, pts, params).com
    v0 = volume(st.to_cloud(), st.faces)
    moved = []

    def check(k, v, stats):
        moved.append(stats["max_displacement"])
        if k in (11, 14):  # (winding numbers of a 130k-face foil take a while)
            assert enclosed(v, st.faces, pts, on_surface_tol=1e-9).all()
        x, f = st.vertices, st.faces
        a, b, e = x[f[:, 0]] - c, x[f[:, 1]] - c, x[f[:, 2]] - c
        assert (np.einsum("ij,ij->i", a, np.cross(b, e)) > 0).all()

    step(st, pts, params, on_iteration=check)
    assert len(moved) == 14 and min(moved) > 0.0
    assert volume(st.to_cloud(), st.faces) < 0.98 * v0


def test_the_stochastic_walk_locates_every_point_in_its_cone(monkeypatch, bench_clouds):
    """Point location by walking, against brute force: on a subdivided hull full of slivers
    (far from Delaunay, where a walk by the most negative cone coordinate can go round in a
    cycle), walks started at random faces end in the face whose cone holds the point."""
    monkeypatch.setattr(star, "STOCHASTIC_STEPS", 5000)
    pts = bench_clouds.star(1500, 1)
    st, work = _state_and_work(pts, PaperParams(subdivision_level=2))
    guard, frame = work.guard, work.guard.frame
    pf = np.random.default_rng(3).integers(0, len(st.faces), len(guard.P))
    left = guard._walk(frame, pf, np.arange(len(guard.P)))
    assert len(left) == 0
    # brute force: every point against every face's cone (coordinates all ≥ 0 up to rounding)
    x, f = st.vertices - guard.c, st.faces
    a, b, e = x[f[:, 0]], x[f[:, 1]], x[f[:, 2]]
    cones = np.stack([np.cross(b, e), np.cross(e, a), np.cross(a, b)])  # (3, F, 3)
    beta = np.einsum("kfj,pj->pfk", cones, guard.P)
    scale = np.linalg.norm(guard.P, axis=1)[:, None, None] * np.linalg.norm(cones, axis=2).T[None]
    holds = (beta >= -1e-9 * scale).all(axis=2)
    assert holds[np.arange(len(pf)), pf].all()
    # away from cone boundaries exactly one face holds a point, and it is the walk's
    strict = (beta > 1e-9 * scale).all(axis=2)
    one = strict.sum(axis=1) == 1
    assert one.mean() > 0.95
    assert (np.argmax(strict[one], axis=1) == pf[one]).all()


def test_a_refused_snap_waits_before_it_tries_again(monkeypatch, bench_clouds):
    """Snapping under the star guard: a vertex whose snap the guard refused does not try again in
    the same iteration, and the more often in a row it has been refused, the longer it waits
    before trying again (on average). Most snaps are refused (the foil would uncover the points
    next to the target), and retrying them all every round had made snapping most of an
    iteration's checks."""
    tries = []  # (iteration, vertices tried, vertices refused)
    move = star_guard.move

    def recording(state, work, d, halve, start=None):
        tried = np.flatnonzero(d.any(axis=1))  # before the move: it zeroes the refused in place
        out = move(state, work, d, halve, start)
        if not halve:
            tries.append((state.iteration, tried, tried[~out[tried].any(axis=1)]))
        return out

    monkeypatch.setattr(star_guard, "move", recording)
    res = wrap(bench_clouds.star(1500, 1), PaperParams(subdivision_level=2, deformation_max_iterations=60))
    assert res.state.fixed.sum() > 0 and len(tries) > 60
    streak = {}  # vertex -> iterations of its tries, all refused so far
    waits = {}  # refusals in a row -> the waits that followed them
    for iteration, tried, refused in tries:
        refused_set = set(refused.tolist())
        for v in tried.tolist():
            history = streak.get(v)
            if history:
                assert iteration > history[-1], "a refused vertex tried again in the same iteration"
                waits.setdefault(min(len(history), 4), []).append(iteration - history[-1])
            if v in refused_set:
                streak.setdefault(v, []).append(iteration)
            else:
                streak.pop(v, None)  # snapped (or moved on): its streak ends
    assert len(waits.get(1, [])) > 100 and len(waits.get(4, [])) > 10  # refused vertices did come back
    mean = {k: float(np.mean(w)) for k, w in waits.items()}
    assert mean[4] > mean[1] and mean[4] >= 2.0, mean
