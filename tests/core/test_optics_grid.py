"""Density grid: cells worked out by hand, one count per ray per cell, memory refusal, focal body."""

import time

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.grid import convergence_bounds, density_grid, focal_body, make_grid
from ffmg_addon.optics.records import RayRecords
from ffmg_addon.optics.sources import Source, aperture_for_surface, make_rays
from ffmg_addon.optics.trace import trace_surface
from ffmg_addon.optics.traversal import GridSpec, traverse

G = GridSpec(np.zeros(3), 1.0, (4, 4, 4))  # unit cells, box [0, 4]³


def visits(o, d, t1=np.inf):
    o = np.atleast_2d(np.asarray(o, float))
    d = np.atleast_2d(np.asarray(d, float))
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    out = {}
    for r, c, L in traverse(o, d, 0.0, t1, G):
        for ri, ci, li in zip(r, c, L):
            key = (int(ri), tuple(int(x) for x in np.unravel_index(ci, G.shape)))
            assert key not in out  # each ray once per cell
            out[key] = li
    return out


def test_axis_aligned_ray_from_outside():
    v = visits([-1, 0.5, 2.5], [1, 0, 0])
    assert v == pytest.approx({(0, (i, 0, 2)): 1.0 for i in range(4)})


def test_diagonal_through_cell_corners_skips_the_cells_it_only_touches():
    # From the corner (0, 0, ·) along (1, 1, 0): through (i, i) only; (1, 0), (0, 1), … are
    # touched at a single point and must not count.
    v = visits([0, 0, 0.5], [1, 1, 0])
    assert v == pytest.approx({(0, (i, i, 0)): np.sqrt(2) for i in range(4)})
    # The space diagonal through every cell corner (i, i, i), entering from outside.
    v = visits([-1, -1, -1], [1, 1, 1])
    assert v == pytest.approx({(0, (i, i, i)): np.sqrt(3) for i in range(4)})
    # Along a line y = z = 2: on the walls of four cells at once; a consistent choice, once.
    v = visits([0.25, 2, 2], [1, 0, 0])
    assert sum(v.values()) == pytest.approx(3.75)
    assert len(v) == 4


def test_half_line_from_inside_and_finite_segment():
    v = visits([1.5, 1.5, 1.5], [0, 0, 1])
    assert v == pytest.approx({(0, (1, 1, 1)): 0.5, (0, (1, 1, 2)): 1.0, (0, (1, 1, 3)): 1.0})
    v = visits([1.5, 1.5, 1.5], [0, 0, -1], t1=1.0)
    assert v == pytest.approx({(0, (1, 1, 1)): 0.5, (0, (1, 1, 0)): 0.5})
    # A slanted ray (x, y) = (0.5, 0.25) + s (2, 1): x walls at s = 0.25, 0.75, 1.25, 1.75 (exit),
    # y walls at s = 0.75 and 1.75: it crosses the corner (2, 1) at s = 0.75, so it goes
    # (0,0) [0, .25], (1,0) [.25, .75], (2,1) [.75, 1.25], (3,1) [1.25, 1.75]; |d| = √5.
    v = visits([0.5, 0.25, 0.5], [2, 1, 0])
    r5 = np.sqrt(5)
    assert v == pytest.approx(
        {(0, (0, 0, 0)): 0.25 * r5, (0, (1, 0, 0)): 0.5 * r5, (0, (2, 1, 0)): 0.5 * r5, (0, (3, 1, 0)): 0.5 * r5}
    )
    # Misses: beside the box, and pointing away.
    assert visits([-1, 5, 0.5], [1, 0, 0]) == {}
    assert visits([-1, 0.5, 0.5], [-1, 0, 0]) == {}


def test_random_rays_lengths_sum_to_the_chord():
    rng = np.random.default_rng(0)
    o = rng.random((3000, 3)) * 6 - 1
    d = rng.normal(size=(3000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    total = np.zeros(3000)
    seen = set()
    for r, c, L in traverse(o, d, 0.0, np.inf, G, chunk=700):
        np.add.at(total, r, L)
        pairs = r.astype(np.int64) * 64 + c
        assert len(np.unique(pairs)) == len(pairs)
        seen.update(pairs.tolist())
    # Chord of each half-line inside [0, 4]³, by slabs.
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (0 - o) / d, (4 - o) / d
    near = np.maximum(np.minimum(t1, t2).max(axis=1), 0)
    far = np.maximum(t1, t2).min(axis=1)
    chord = np.maximum(far - near, 0)
    np.testing.assert_allclose(total, chord, atol=1e-9)


def test_density_counts_each_ray_once_even_when_it_returns():
    # One ray: hit₁ → hit₂ along +x, then back along −x through the same cells.
    rec = RayRecords(
        origin=np.array([[0.2, 0.5, 9.0]]),
        hit=np.array([[3.8, 0.5, 0.5]]),
        direction=np.array([[-1.0, 0, 0]]),
        valid=np.array([True]),
        source=np.array([0]),
        segment=np.array([0]),
        bounces=np.array([2]),
        path=np.array([[[0.2, 0.5, 0.5], [3.8, 0.5, 0.5]]]),
    )
    dg = density_grid(rec, G)
    assert dg.counts[:, 0, 0].tolist() == [1, 1, 1, 1]
    assert dg.counts.sum() == 4
    np.testing.assert_allclose(dg.path_length[:, 0, 0], [0.8 + 1, 2, 2, 0.8 + 0.8])
    # The incoming piece, when asked for, adds the column above (0, 0, ·).
    dg2 = density_grid(rec, G, include_incoming=True)
    assert dg2.counts[0, 0].tolist() == [1, 1, 1, 1]


def test_sphere_focal_body_and_bounds():
    s = MirrorSurface("SPHERICAL", 2.0, 1.0)
    rays = make_rays(aperture_for_surface(s), [Source(20000)], "HEXAPOLAR")
    rec = RayRecords.from_trace(rays.origins, rays.source, trace_surface(s, rays.origins, rays.directions))
    lo, hi = convergence_bounds(rec, padding=0.1)
    # The box holds the axial crossings from the marginal one (R − R/(2cos θ)) to R/2.
    cos_m = np.sqrt(1 - (0.5 / 2.0) ** 2)
    assert lo[2] < 2.0 - 1.0 / cos_m and hi[2] > 1.0 - 1e-3
    grid = make_grid(lo, hi, 32)
    assert max(grid.shape) == 32
    dg = density_grid(rec, grid)
    n = len(rec)
    assert dg.counts.max() <= n
    fb = focal_body(dg.counts, grid, n, min_density=0.01, layer_count=4)
    assert fb.floor == int(np.ceil(0.01 * n))
    assert (fb.density >= fb.floor).all() and len(fb.density) == int((dg.counts >= fb.floor).sum())
    assert fb.layer.min() == 0 and fb.layer.max() == 3
    # Layers are nested density bands: denser layer, higher densities.
    for j in range(3):
        assert fb.density[fb.layer == j].min() >= fb.density[fb.layer == j + 1].max()
    # The densest cell is on the axis, between the marginal crossing and the paraxial focus.
    top = fb.centers[np.argmax(fb.density)]
    assert np.hypot(top[0], top[1]) < 2 * grid.cell
    assert 2.0 - 1.0 / cos_m - grid.cell < top[2] < 1.0 + grid.cell


def test_focal_body_by_hand():
    counts = np.zeros((2, 2, 2), int)
    counts[0, 0, 0], counts[1, 1, 1], counts[0, 1, 0], counts[1, 0, 0] = 100, 55, 10, 9
    g = GridSpec(np.zeros(3), 1.0, (2, 2, 2))
    fb = focal_body(counts, g, ray_count=1000, min_density=0.01, layer_count=2)  # floor 10
    order = np.argsort(-fb.density)
    assert fb.density[order].tolist() == [100, 55, 10]
    assert fb.layer[order].tolist() == [0, 1, 1]  # bands [55, 100] and [10, 55)
    np.testing.assert_allclose(fb.centers[order][0], [0.5, 0.5, 0.5])
    empty = focal_body(counts, g, ray_count=1000, min_density=0.5)
    assert len(empty.density) == 0


def test_memory_refusal_before_allocating():
    t = time.perf_counter()
    with pytest.raises(OpticsError, match="MiB"):
        make_grid([0, 0, 0], [1, 1, 1], 2048, max_memory_mb=1024)
    assert time.perf_counter() - t < 0.5
    g = make_grid([0, 0, 0], [2, 1, 0.5], 8)
    assert g.shape == (8, 4, 2)
    with pytest.raises(OpticsError):
        make_grid([0, 0, 0], [0, 0, 0], 8)


def test_an_entry_rounded_across_a_wall_does_not_walk_backwards():
    # The ray starts on the wall x = 4 and drifts off it (d_x ≈ −1e-16); its entry point
    # rounds back onto that wall, so the walk's first wall time lies before the entry.
    # The walk must cross it at the entry, not restart from t = 0 (which doubled the length).
    g = GridSpec(np.array([2.0, -2.0, 0.0]), 1.0, (9, 5, 1))
    d = np.array([[-9.19934398e-17, 8.94427191e-01, 4.47213595e-01]])
    d /= np.linalg.norm(d)
    o = np.array([[4.0, -3.0, -1.0]])
    _, c, L = next(traverse(o, d, 0.0, np.inf, g))
    assert [np.unravel_index(x, g.shape)[:2] for x in c] == [(1, 1), (1, 2), (1, 3)][: len(c)]
    assert L.sum() == pytest.approx(2 / d[0, 2] - 1 / d[0, 2], abs=1e-9)


def reference_bounds(rec, padding):
    """convergence_bounds written out ray by ray (its docstring, independently)."""
    lo, hi, scales = np.full(3, np.inf), np.full(3, -np.inf), []
    for s in sorted(set(rec.source[rec.valid].tolist())):
        sel = [i for i in range(len(rec)) if rec.valid[i] and rec.source[i] == s]
        H, D = rec.hit[sel], rec.direction[sel]
        M = sum(np.eye(3) - np.outer(d, d) for d in D)
        P = np.linalg.solve(M, sum((np.eye(3) - np.outer(d, d)) @ h for h, d in zip(H, D)))
        a = D.mean(axis=0)
        a /= np.linalg.norm(a)
        pts = [h + max(0.0, -(h - P) @ d) * d for h, d in zip(H, D)]
        sin2 = [1 - (d @ a) ** 2 for d in D]
        for h, d, s2 in zip(H, D, sin2):
            if s2 > max(1e-12, 0.01 * max(sin2)):  # the closest approach to the line P + u·a
                w = h - P
                pts.append(h + max(0.0, ((d @ a) * (w @ a) - d @ w) / s2) * d)
        lo, hi = np.minimum(lo, np.min(pts, axis=0)), np.maximum(hi, np.max(pts, axis=0))
        scales.append(np.median([np.linalg.norm(h - P) for h in H]))
    c, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 0.01 * np.median(scales))
    return c - half * (1 + 2 * padding), c + half * (1 + 2 * padding)


@pytest.mark.parametrize("chunk", [None, 97])
def test_convergence_bounds_match_a_ray_by_ray_reference(chunk, monkeypatch):
    from ffmg_addon.optics import grid as grid_mod

    if chunk:
        monkeypatch.setattr(grid_mod, "BOUNDS_CHUNK", chunk)
    s = MirrorSurface("SPHERICAL", 2.0, 1.0)
    one = make_rays(aperture_for_surface(s), [Source(400)], "RANDOM", 1)
    many = make_rays(aperture_for_surface(s), [Source(300), Source(150, 4.0, 30.0), Source(120, 9.0, 200.0)], "RANDOM")
    for rays, drop in ((one, False), (many, False), (many, True)):
        rec = RayRecords.from_trace(rays.origins, rays.source, trace_surface(s, rays.origins, rays.directions))
        if drop:
            rec.valid[::5] = False
        lo, hi = convergence_bounds(rec, 0.1)
        want_lo, want_hi = reference_bounds(rec, 0.1)
        np.testing.assert_allclose(lo, want_lo, rtol=0, atol=1e-12)
        np.testing.assert_allclose(hi, want_hi, rtol=0, atol=1e-12)


def test_clip_to_box_matches_the_slab_method_ray_by_ray():
    """[ta, tb] against the slab method written out per ray: rays parallel to faces (inside
    and outside the slab), origins on the box's planes, finite and infinite ends."""
    from ffmg_addon.optics.traversal import clip_to_box

    rng = np.random.default_rng(7)
    lo, hi = np.array([0.0, -1.0, 2.0]), np.array([1.0, 3.0, 2.5])
    n = 600
    o = rng.normal(size=(n, 3)) * 2
    o[::7, 0] = 0.0
    o[::11, 2] = 2.5
    d = rng.normal(size=(n, 3))
    d[::5, 0] = 0.0
    d[::9, 2] = -0.0
    t0 = np.where(rng.random(n) < 0.5, 0.0, rng.random(n))
    t1 = np.where(rng.random(n) < 0.5, np.inf, 3 * rng.random(n))
    ta, tb = clip_to_box(o, d, t0, t1, lo, hi)
    for i in range(n):
        a, b = t0[i], t1[i]
        for k in range(3):
            if d[i, k] == 0:
                if not lo[k] <= o[i, k] <= hi[k]:
                    a, b = np.inf, -np.inf
                continue
            u, v = (lo[k] - o[i, k]) / d[i, k], (hi[k] - o[i, k]) / d[i, k]
            a, b = max(a, min(u, v)), min(b, max(u, v))
        assert (ta[i] > tb[i]) if a > b else (ta[i] == a and tb[i] == b), i


@pytest.mark.parametrize("threads, chunk", [(2, 1 << 18), (2, 777), (1, 777)])
def test_binning_on_two_threads_matches_the_walk(threads, chunk):
    """The density grid binned on two threads (each into its own arrays, added at the end) or
    in small chunks: every ray once per cell it passes, as the reference cell walk says, and
    the path lengths to rounding."""
    from ffmg_addon.optics import grid as grid_mod

    s = MirrorSurface("SPHERICAL", 2.0, 1.0)
    rays = make_rays(aperture_for_surface(s), [Source(6000)], "RANDOM", 3)
    rec = RayRecords.from_trace(rays.origins, rays.source, trace_surface(s, rays.origins, rays.directions))
    lo, hi = convergence_bounds(rec, padding=0.1)
    grid = make_grid(lo, hi, 24)
    want_c = np.zeros(grid.size, dtype=np.int64)
    want_l = np.zeros(grid.size)
    v = rec.valid
    for _, c, L in traverse(rec.hit[v], rec.direction[v], 0.0, np.inf, grid):
        want_c += np.bincount(c.astype(np.intp), minlength=grid.size)
        want_l += np.bincount(c.astype(np.intp), weights=L, minlength=grid.size)
    counts = np.zeros(grid.size, dtype=np.int64)
    plen = np.zeros(grid.size)
    grid_mod._bin_single(rec, grid, np.flatnonzero(v), counts, plen, chunk=chunk, threads=threads)
    assert want_c.sum() > 10 * len(rec)
    assert np.array_equal(counts, want_c)
    assert np.allclose(plen, want_l, rtol=0, atol=1e-9 * grid.cell)


@pytest.mark.parametrize("shape", ["SPHERICAL", "PARABOLIC"])
def test_convergence_bounds_on_two_threads_are_the_one_piece_bounds(shape, monkeypatch):
    """From BOUNDS_THREAD_MIN rays the closest approaches are taken in two halves on two
    threads: minima, maxima and the median of the distances do not depend on the order, so
    the box is the one-piece box to rounding (1e-12 of the mirror's size). Not bit for bit: numpy's
    SIMD loops (AVX-512 or not) may round an element differently in a half than in one piece;
    a CPU without AVX-512 differed by 6.7e-16."""
    from ffmg_addon.optics import grid as grid_mod

    s = MirrorSurface(shape, 2.0, 1.0)
    for n in (3, 1001):
        rays = make_rays(aperture_for_surface(s), [Source(n)], "RANDOM", 7)
        rec = RayRecords.from_trace(rays.origins, rays.source, trace_surface(s, rays.origins, rays.directions))
        monkeypatch.setattr(grid_mod, "BOUNDS_THREAD_MIN", 10**9)
        one = convergence_bounds(rec, 0.1)
        monkeypatch.setattr(grid_mod, "BOUNDS_THREAD_MIN", 2)
        two = convergence_bounds(rec, 0.1)
        for x, y in zip(one, two):
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
        want_lo, want_hi = reference_bounds(rec, 0.1)
        np.testing.assert_allclose(two[0], want_lo, rtol=0, atol=1e-12)
        np.testing.assert_allclose(two[1], want_hi, rtol=0, atol=1e-12)
